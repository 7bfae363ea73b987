"""State estimation: a manifold UKF for the robot and constant-velocity obstacle trackers.

>>> from superr.estimation import UnscentedKalmanFilter, FullStateMeasurement, ObstacleTracker
"""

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
    "MeasurementModel",
    "ObstacleTracker",
    "PoseMeasurement",
    "PositionMeasurement",
    "UnscentedKalmanFilter",
    "constant_velocity_model",
    "robust_sqrt",
    "sample_measurement",
]
