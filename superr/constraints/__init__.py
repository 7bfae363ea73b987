"""Constraint classes: half-spaces, input bounds, spheres and cylinders (static or moving)."""

from .base import ConstraintAbstract, ConstraintValues
from .bounds import InputBounds
from .linear import HalfSpace
from .sphere import CylinderWall, SphereObstacle

__all__ = ["ConstraintAbstract", "ConstraintValues", "CylinderWall", "HalfSpace",
           "InputBounds", "SphereObstacle"]
