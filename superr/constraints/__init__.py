"""Constraint classes: half-spaces, input bounds, spheres and cylinders (static or moving), and
frame and joint constraints of Pinocchio robots (:mod:`superr.constraints.frames`)."""

from .base import ConstraintAbstract, ConstraintValues
from .bounds import InputBounds
from .linear import HalfSpace
from .sphere import CylinderWall, SphereObstacle

__all__ = ["ConstraintAbstract", "ConstraintValues", "CylinderWall", "FrameHalfSpace",
           "FrameSphereObstacle", "HalfSpace", "InputBounds", "JointLimits", "SphereObstacle"]


def __getattr__(name):  # the frame constraints pull in Pinocchio: import them on first use
    if name in ("FrameHalfSpace", "FrameSphereObstacle", "JointLimits"):
        from . import frames

        return getattr(frames, name)
    raise AttributeError(f"module 'superr.constraints' has no attribute {name!r}")
