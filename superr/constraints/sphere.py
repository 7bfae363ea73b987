"""Keep-out spheres and vertical cylinders, static or moving, with uncertain centres (eq. 26-27).

.. math::  g = r - \\hat a^T (c_i - c_j) \\le 0,\\qquad
           \\hat a = (\\hat c_i - \\hat c_j) / \\|\\hat c_i - \\hat c_j\\|

with ``r = r_obstacle + r_robot``. ``∂g/∂c_i = -âᵀ`` and ``∂g/∂c_j = +âᵀ``, so the back-off
is ``erf⁻¹(1-2δ) √(2 âᵀ(Σ_i + Σ_j) â)``: Σ_i from the robot's Σ^x, Σ_j (``ne`` = dim) from an
:class:`superr.uncertainty.ObstacleEstimate` attached to this constraint.
"""

from __future__ import annotations

import numpy as np

from ..exceptions import InputError
from ..types import as_matrix, as_vector
from .base import ConstraintAbstract, ConstraintValues, check_position_indices


class _Radial(ConstraintAbstract):
    """Distance from a (moving) centre in ``dim`` coordinates of the robot's position."""

    sign = 1.0  # +1: stay outside (keep-out); -1: stay inside (containing wall)

    def __init__(self, center, radius, *, position, robot_radius=0.0, velocity=None, **kw):
        super().__init__(1, **kw)
        self.position = position
        self.center = as_vector("center", center)
        self.dim = self.ne = self.center.size
        self.radius = float(radius)
        self.robot_radius = float(robot_radius)
        if not (self.radius > 0 and self.robot_radius >= 0):
            raise InputError("radius", "radius > 0 and robot_radius >= 0",
                             f"{radius}, {robot_radius}")
        self.velocity = (np.zeros(self.dim) if velocity is None
                         else as_vector("velocity", velocity, self.dim))
        self._pred = None
        self._t0, self._dt = 0.0, None

    def bind(self, model):
        idx = check_position_indices("position", self.position, model)
        if idx.size != self.dim:
            raise InputError("position", f"{self.dim} indices (the centre's dimension)",
                             str(idx.size))
        self.indices = idx
        self._dt = model.dt

    def set_time(self, t0, dt):
        self._t0, self._dt = float(t0), float(dt)

    def set_prediction(self, centers) -> None:
        """Predicted centres (N+1, dim) for the next solve (from a tracker); None clears it."""
        self._pred = None if centers is None else np.asarray(centers, dtype=float)

    def centers(self, ks: np.ndarray) -> np.ndarray:
        """Centre at each knot: the prediction if set, else constant velocity from ``center``."""
        if self._pred is not None:
            if ks.max() >= len(self._pred):
                raise InputError("prediction", f"at least {ks.max() + 1} knots",
                                 str(len(self._pred)))
            return self._pred[ks]
        t = self._t0 + ks * (self._dt or 0.0)
        return self.center[None, :] + t[:, None] * self.velocity[None, :]

    @property
    def clearance(self) -> float:
        return self.radius + self.sign * self.robot_radius

    def evaluate(self, xs, us, ks, ndx, nu):
        d = xs[:, self.indices] - self.centers(ks)
        dist = np.linalg.norm(d, axis=1)
        a = d / np.maximum(dist, 1e-12)[:, None]
        g = self.sign * (self.clearance - dist)
        Gx = np.zeros((len(ks), 1, ndx))
        Gx[:, 0, self.indices] = -self.sign * a
        Ge = (self.sign * a)[:, None, :]
        return ConstraintValues(g=g[:, None], Gx=Gx, Ge=Ge)

    def signed_distance(self, positions: np.ndarray, ks=None) -> np.ndarray:
        """Free distance (> 0 safe) of robot positions (K, dim), for collision checks."""
        ks = np.zeros(len(positions), dtype=int) if ks is None else np.asarray(ks)
        dist = np.linalg.norm(positions - self.centers(ks), axis=1)
        return -self.sign * (self.clearance - dist)


class SphereObstacle(_Radial):
    """A keep-out sphere (a circle in 2-D) of ``radius`` [m] around ``center``.

    ``position`` are the state indices of the robot's position (default: the first
    ``len(center)``); ``robot_radius`` inflates the obstacle by the robot's bounding sphere;
    ``velocity`` [m/s] moves the centre at constant speed from time 0.
    """

    def __init__(self, center, radius, *, position=None, robot_radius=0.0, velocity=None, **kw):
        c = np.atleast_1d(np.asarray(center, dtype=float))
        super().__init__(c, radius, position=range(c.size) if position is None else position,
                         robot_radius=robot_radius, velocity=velocity, **kw)


class CylinderWall(_Radial):
    """A vertical cylinder (axis along z) of ``radius`` around the 2-D ``center``.

    ``side="outside"`` keeps the robot out of it (an inner wall or a pillar);
    ``side="inside"`` keeps the robot within it (an outer wall). ``position`` are the state
    indices of the robot's horizontal position (default (0, 1)).
    """

    def __init__(self, center, radius, *, side="outside", position=(0, 1), robot_radius=0.0,
                 velocity=None, **kw):
        if side not in ("outside", "inside"):
            raise InputError("side", "'outside' or 'inside'", repr(side))
        self.side = side
        self.sign = 1.0 if side == "outside" else -1.0
        c = as_matrix("center", np.asarray(center, dtype=float).reshape(-1), (2,))
        super().__init__(c, radius, position=position, robot_radius=robot_radius,
                         velocity=velocity, **kw)
