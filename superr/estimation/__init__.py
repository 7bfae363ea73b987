"""State estimation: a manifold UKF for the robot (optionally joint state–parameter,
:class:`JointUKF`) and constant-velocity obstacle trackers.

>>> from superr.estimation import UnscentedKalmanFilter, FullStateMeasurement, ObstacleTracker
"""

from .joint import PARAM_RW, JointUKF
from .measurements import (
    FullStateMeasurement,
    MeasurementModel,
    PoseMeasurement,
    PositionMeasurement,
    sample_measurement,
)
from .tracker import ObstacleTracker, constant_velocity_model
from .ukf import UnscentedKalmanFilter, robust_sqrt

__all__ = [
    "FullStateMeasurement",
    "JointUKF",
    "MeasurementModel",
    "ObstacleTracker",
    "PARAM_RW",
    "PoseMeasurement",
    "PositionMeasurement",
    "UnscentedKalmanFilter",
    "constant_velocity_model",
    "robust_sqrt",
    "sample_measurement",
]
