"""Keep-out spheres and vertical cylinders, static or moving, with uncertain centres (eq. 26-27).

.. math::  g = r - \\hat a^T (c_i - c_j) \\le 0,\\qquad
           \\hat a = (\\hat c_i - \\hat c_j) / \\|\\hat c_i - \\hat c_j\\|

with ``r = r_obstacle + r_robot``. ``∂g/∂c_i = -âᵀ`` and ``∂g/∂c_j = +âᵀ``, so the back-off
is ``erf⁻¹(1-2δ) √(2 âᵀ(Σ_i + Σ_j) â)``: Σ_i from the robot's Σ^x, Σ_j (``ne`` = dim) from an
:class:`superr.uncertainty.ObstacleEstimate` attached to this constraint.

The centre along the horizon is, in order of precedence: the prediction a source set for
the current solve, the prediction set on the problem
(:meth:`superr.ShootingProblem.set_prediction`), else ``center + t · velocity`` from the
horizon's start time. All three live in the problem's :class:`ConstraintData`.
"""

from __future__ import annotations

import math

import numpy as np

from ..exceptions import InputError
from ..kernels import as_c, fast
from ..validation import as_matrix, as_vector
from .base import ConstraintAbstract, ConstraintData, ConstraintValues, check_position_indices


class _Radial(ConstraintAbstract):
    """Distance from a (moving) centre in ``dim`` coordinates of the robot's position."""

    sign = 1.0  # +1: stay outside (keep-out); -1: stay inside (containing wall)

    def __init__(self, center, radius, *, position, robot_radius=0.0, velocity=None, **kw):
        super().__init__(1, **kw)
        self.position = position
        self.center = as_vector("center", center)
        self.dim = self.ne = self.center.size
        try:
            self.radius, self.robot_radius = float(radius), float(robot_radius)
        except (TypeError, ValueError):
            raise InputError("radius", "numbers", f"{radius!r}, {robot_radius!r}") from None
        if not (self.radius > 0 and self.robot_radius >= 0 and np.isfinite(self.radius)
                and np.isfinite(self.robot_radius)):
            raise InputError("radius", "radius > 0 and robot_radius >= 0",
                             f"{radius}, {robot_radius}")
        self.velocity = (np.zeros(self.dim) if velocity is None
                         else as_vector("velocity", velocity, self.dim))
        self.center.flags.writeable = self.velocity.flags.writeable = False
        self._moving = bool(np.any(self.velocity != 0.0))

    def create_data(self, model, N):
        """Checks the position indices against the model."""
        data = super().create_data(model, N)
        idx = check_position_indices("position", self.position, model)
        if idx.size != self.dim:
            raise InputError("position", f"{self.dim} indices (the centre's dimension)",
                             str(idx.size))
        data.indices = data.support = idx
        # a slice when the indices are consecutive (a view instead of a gather, same values)
        data.position_index = (slice(int(idx[0]), int(idx[-1]) + 1)
                               if np.array_equal(idx, np.arange(idx[0], idx[-1] + 1)) else idx)
        return data

    def centers(self, data: ConstraintData, ks: np.ndarray) -> np.ndarray:
        """Centre (K, dim) [m] at knots ``ks`` for the problem whose data this is."""
        pred = data.solve_prediction if data.solve_prediction is not None else data.prediction
        if pred is not None:
            if ks.max() >= len(pred):
                raise InputError("prediction", f"at least {ks.max() + 1} knots", str(len(pred)))
            return pred[ks]
        if ks is data.knots:  # the evaluation's knots: kept while the horizon's start stays
            # (a centre at rest, a finite start: c + t · 0 is c whatever the start)
            t0 = data.t0
            key = t0 if self._moving or not math.isfinite(t0) else None
            kept = data.cache.get("centers")
            if kept is None or kept[0] != key:
                kept = data.cache["centers"] = (key, self.center_at(t0 + ks * data.dt))
            return kept[1]
        return self.center_at(data.t0 + ks * data.dt)

    def center_at(self, t) -> np.ndarray:
        """The description's own centre at times ``t`` (K,) [s]: constant velocity."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        return self.center[None, :] + t[:, None] * self.velocity[None, :]

    @property
    def clearance(self) -> float:
        """Radius of the kept-out (or kept-in) disc: obstacle ± robot radius [m]."""
        return self.radius + self.sign * self.robot_radius

    def evaluate(self, data, xs, us):
        """``g = sign (clearance − ‖c_i − c_j‖)`` with its state and centre Jacobians."""
        ks = data.knots
        c = self.centers(data, ks)
        nb = fast()
        if nb is not None:
            K = len(ks)
            g, Gx, Ge = np.empty((K, 1)), np.empty((K, 1, data.ndx)), np.empty((K, 1, self.dim))
            nb.radial(as_c(xs), data.indices, as_c(c), self.sign, self.clearance, g, Gx, Ge)
            return ConstraintValues(g, Gx, None, Ge)  # (g, Gx, Gu, Ge): positional, cheaper
        sl = data.position_index
        d = xs[:, sl] - c
        dist = np.sqrt(np.add.reduce(d * d, axis=1))  # np.linalg.norm(d, axis=1), inlined
        a = d / np.maximum(dist, 1e-12)[:, None]
        sa = a if self.sign == 1.0 else self.sign * a  # sign · a
        g = self.sign * (self.clearance - dist)
        Gx = np.zeros((len(ks), 1, data.ndx))
        Gx[:, 0, sl] = -sa
        return ConstraintValues(g=g[:, None], Gx=Gx, Ge=sa[:, None, :])

    def signed_distance(self, positions: np.ndarray, t=0.0, centers=None) -> np.ndarray:
        """Free distance (> 0 safe) of robot positions (K, dim), for collision checks,
        against ``centers`` (K, dim) or the description's centre at time(s) ``t`` [s]."""
        positions = np.atleast_2d(np.asarray(positions, dtype=float))
        c = self.center_at(np.broadcast_to(t, (len(positions),))) if centers is None \
            else np.atleast_2d(centers)
        dist = np.linalg.norm(positions - c, axis=1)
        return -self.sign * (self.clearance - dist)


class SphereObstacle(_Radial):
    """A keep-out sphere (a circle in 2-D) of ``radius`` [m] around ``center``.

    ``position`` are the state indices of the robot's position (default: the first
    ``len(center)``); ``robot_radius`` inflates the obstacle by the robot's bounding sphere;
    ``velocity`` [m/s] moves the centre at constant speed from time 0.
    """

    def __init__(self, center, radius, *, position=None, robot_radius=0.0, velocity=None, **kw):
        c = as_vector("center", np.atleast_1d(center))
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
