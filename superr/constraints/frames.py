"""Constraints on the frames and joints of a Pinocchio robot (a :class:`MultibodyModel`).

- :class:`FrameHalfSpace`: ``aᵀ p_f(x) ≤ b`` for a frame's world position (a table, a wall).
- :class:`FrameSphereObstacle`: spheres carried by frames (link collision spheres) kept clear
  of a keep-out sphere, ``g_i = r + r_i − âᵢᵀ (p_fᵢ(x) − c) ≤ 0``; it is a
  :class:`~superr.constraints.SphereObstacle` (``ne = 3``), so
  :class:`~superr.uncertainty.ObstacleEstimate`, predictions and a constant velocity work
  as for the quadrotor.
- :class:`JointLimits`: joint position and velocity limits, by default the URDF's.

Gradients are in the tangent space: the frame's position Jacobian
``∂p_f/∂δq = J_f`` (``LOCAL_WORLD_ALIGNED``, translation rows) on the ``δq`` columns.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from ..actions.multibody_frames import FrameKinematics
from ..exceptions import InputError
from ..validation import as_vector
from .base import ConstraintAbstract, ConstraintValues
from .sphere import SphereObstacle

__all__ = ["FrameHalfSpace", "FrameSphereObstacle", "JointLimits", "frame_kinematics"]


def _pin(model, frames, arg):
    pm = getattr(model, "pin_model", None)
    if not isinstance(pm, pin.Model):
        raise InputError("model", "a model with a pin_model (MultibodyModel)",
                         type(model).__name__)
    for f in frames:
        if not isinstance(f, str) or not pm.existFrame(f):
            raise InputError(arg, "frames of the model", repr(f))
    return pm, [pm.getFrameId(f) for f in frames]


def frame_kinematics(model, fids):
    """``(kinematics, indices)``: the model's shared
    :class:`~superr.actions.multibody_frames.FrameKinematics` (its batch derivative fills
    the registered frames) or a private one, and the frames' indices in it."""
    kin = getattr(model, "kinematics", None)
    if not isinstance(kin, FrameKinematics):
        kin = FrameKinematics(model.pin_model)
    return kin, kin.register(fids)


class FrameHalfSpace(ConstraintAbstract):
    """``aᵀ p_f(x) ≤ b`` on the world position of ``frame`` (one row).

    >>> FrameHalfSpace("panda_hand", (0, 0, -1), -0.30)   # hand z >= 0.30 m
    """

    def __init__(self, frame, a, b, **kw):
        super().__init__(1, **kw)
        self.frame, self.a = frame, as_vector("a", a, 3)
        self.b = float(as_vector("b", np.atleast_1d(b), 1)[0])

    def create_data(self, model, N):
        """The frame's id and Pinocchio buffers for ``model``."""
        data = super().create_data(model, N)
        pm, fids = _pin(model, [self.frame], "frame")
        data.kin, data.idx = frame_kinematics(model, fids)
        data.support = np.arange(pm.nv)
        return data

    def evaluate(self, data, xs, us):
        """``g = aᵀ p_f − b`` and ``Gx = [aᵀ J_f, 0]``."""
        P, J = data.kin.get(xs, data.idx)
        Gx = np.zeros((len(xs), 1, data.ndx))
        Gx[:, 0, :J.shape[-1]] = self.a @ J[:, 0]
        return ConstraintValues(P[:, 0] @ self.a[:, None] - self.b, Gx)


class FrameSphereObstacle(SphereObstacle):
    """Spheres of ``radii`` [m] at ``frames`` kept out of a sphere of ``radius`` at ``center``.

    One row per frame; ``velocity`` [m/s] moves the centre. The obstacle's centre is the
    uncertain exogenous variable (``ne = 3``) of an
    :class:`~superr.uncertainty.ObstacleEstimate`.
    """

    def __init__(self, center, radius, frames, radii=0.0, *, velocity=None, **kw):
        frames = (frames,) if isinstance(frames, str) else tuple(frames)
        if not frames:
            raise InputError("frames", "at least one frame name", repr(frames))
        r = np.broadcast_to(np.asarray(radii, float), (len(frames),)).copy()
        if not np.all(r >= 0):
            raise InputError("radii", "radii >= 0 [m]", repr(radii))
        super().__init__(as_vector("center", center, 3), radius, position=(0, 1, 2),
                         velocity=velocity, **kw)
        self.frames, self.radii = frames, r
        self.nrows = len(frames)

    def rows(self, model):
        """One row per frame."""
        return len(self.frames)

    def create_data(self, model, N):
        """The frames' ids and Pinocchio buffers for ``model``."""
        data = ConstraintAbstract.create_data(self, model, N)
        pm, fids = _pin(model, self.frames, "frames")
        data.kin, data.idx = frame_kinematics(model, fids)
        data.support = np.arange(pm.nv)
        return data

    def evaluate(self, data, xs, us):
        """``g_i = r + r_i − âᵢᵀ(p_i − c)`` with ``Gx = −âᵢᵀ J_i`` and ``Ge = âᵢᵀ``."""
        c = self.centers(data, data.knots)
        P, J = data.kin.get(xs, data.idx)
        d = P - c[:, None, :]
        dist = np.linalg.norm(d, axis=2)
        a = d / np.maximum(dist, 1e-12)[..., None]
        g = self.radius + self.radii - dist
        Gx = np.zeros((len(xs), len(self.frames), data.ndx))
        Gx[:, :, :J.shape[-1]] = -np.einsum("kfi,kfij->kfj", a, J)
        return ConstraintValues(g, Gx, None, a)

    def signed_distance(self, positions, t=0.0, centers=None):
        """Free distance (> 0 safe) of frame positions (K, 3) (radius of the first frame)."""
        return super().signed_distance(positions, t, centers) - self.radii[0]


class JointLimits(ConstraintAbstract):
    """Joint position limits ``lower ≤ q ≤ upper`` and velocity limits ``|v| ≤ v_max``.

    Parameters
    ----------
    lower, upper : (nq,) position limits; default the URDF's (``pin_model`` limits).
        Only finite limits of one-coordinate joints (revolute, prismatic) become rows.
    velocity : (nv,) velocity limits, None (default) the URDF's, or False for none.
    """

    def __init__(self, lower=None, upper=None, velocity=None, **kw):
        super().__init__(1, **kw)
        self.lower, self.upper, self.velocity = lower, upper, velocity

    def _rows(self, model):
        pm, _ = _pin(model, [], "model")
        lo = pm.lowerPositionLimit if self.lower is None else as_vector("lower", self.lower,
                                                                        pm.nq)
        up = pm.upperPositionLimit if self.upper is None else as_vector("upper", self.upper,
                                                                        pm.nq)
        qi, ti, sign, bound = [], [], [], []
        for j in range(1, pm.njoints):
            if pm.nqs[j] == 1 and pm.nvs[j] == 1:
                i, t = pm.idx_qs[j], pm.idx_vs[j]
                for s, b in ((1.0, up[i]), (-1.0, lo[i])):
                    if abs(b) < 1e100:
                        qi.append(i), ti.append(t), sign.append(s), bound.append(s * b)
        if self.velocity is not False:
            vm = pm.velocityLimit if self.velocity is None else as_vector("velocity",
                                                                          self.velocity, pm.nv)
            for t in range(pm.nv):
                if abs(vm[t]) < 1e100:
                    for s in (1.0, -1.0):
                        qi.append(pm.nq + t), ti.append(pm.nv + t), sign.append(s)
                        bound.append(abs(vm[t]))
        return np.array(qi, int), np.array(ti, int), np.array(sign), np.array(bound)

    def rows(self, model):
        """One row per finite limit."""
        n = len(self._rows(model)[0])
        if n == 0:
            raise InputError("JointLimits", "a model with finite joint limits", "none")
        return n

    def create_data(self, model, N):
        """The rows' state and tangent indices and the constant ``Gx``."""
        data = super().create_data(model, N)
        data.qi, ti, data.sign, data.bound = self._rows(model)
        Gx = np.zeros((len(ti), model.ndx))
        Gx[np.arange(len(ti)), ti] = data.sign
        data.Gx_knots, data.support = data.constant("Gx", Gx), np.unique(ti)
        return data

    def evaluate(self, data, xs, us):
        """``g = sign · x[i] − bound`` with a constant ``Gx``."""
        g = np.take(xs, data.qi, axis=1)  # C order (``xs[:, qi]`` is Fortran's: the
        g *= data.sign                    # staged QP fill takes C arrays only)
        g -= data.bound
        return ConstraintValues(g, data.Gx_knots)
