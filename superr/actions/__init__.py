"""Action models: the abstract interface, integrators, and the robots shipped with superr."""

from .base import (
    ActionBatchData,
    ActionDataAbstract,
    ActionModelAbstract,
    DifferentialActionBatchData,
    DifferentialActionDataAbstract,
    DifferentialActionModelAbstract,
    IntegratedActionModelEuler,
    IntegratedActionModelRK4,
)
from .linear import LinearToyDynamics, LinearToyModel
from .numdiff import ActionModelNumDiff
from .state import StateAbstract, StateVector
from .visual import PoseNotImplementedError, Visual

__all__ = [
    "ActionBatchData",
    "ActionDataAbstract",
    "ActionModelAbstract",
    "ActionModelNumDiff",
    "DifferentialActionBatchData",
    "DifferentialActionDataAbstract",
    "DifferentialActionModelAbstract",
    "IntegratedActionModelEuler",
    "IntegratedActionModelRK4",
    "LinearToyDynamics",
    "LinearToyModel",
    "MultibodyDynamics",
    "MultibodyModel",
    "PoseNotImplementedError",
    "QuadrotorModel",
    "StateAbstract",
    "StateMultibody",
    "StateVector",
    "Thrusters",
    "Visual",
]


def __getattr__(name):  # the quadrotor and multibody models pull in Pinocchio: on first use
    if name in ("QuadrotorModel", "QuadrotorDynamics", "StateQuadrotor"):
        from . import quadrotor

        return getattr(quadrotor, name)
    if name in ("MultibodyDynamics", "MultibodyModel", "StateMultibody", "Thrusters"):
        from . import multibody

        return getattr(multibody, name)
    raise AttributeError(f"module 'superr.actions' has no attribute {name!r}")
