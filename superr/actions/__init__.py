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
    "PoseNotImplementedError",
    "QuadrotorModel",
    "StateAbstract",
    "StateVector",
    "Visual",
]


def __getattr__(name):  # the quadrotor pulls in Pinocchio: import it on first use only
    if name in ("QuadrotorModel", "QuadrotorDynamics", "StateQuadrotor"):
        from . import quadrotor

        return getattr(quadrotor, name)
    raise AttributeError(f"module 'superr.actions' has no attribute {name!r}")
