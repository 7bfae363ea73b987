"""A reach task: a frame's world position pulled to a target, on top of a quadratic cost.

.. math::  J = J_{\\text{quadratic}} + \\sum_{k=0}^{N-1} w \\|p_f(x_k) - t\\|^2
           + w_T \\|p_f(x_N) - t\\|^2

(superr's costs carry no factor ½). The SQP's Gauss-Newton model uses the frame's position
Jacobian ``∂p_f/∂δq`` (``pin.getFrameJacobian``, ``LOCAL_WORLD_ALIGNED``, translation rows):
``gx += 2 w J_pᵀ r``, ``Hxx += 2 w J_pᵀ J_p``. It needs a model with a ``pin_model`` (a
:class:`~superr.actions.multibody.MultibodyModel`).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from ..costs import QuadraticCost
from ..exceptions import InputError
from ..validation import as_vector

__all__ = ["FramePositionCost"]


class FramePositionCost(QuadraticCost):
    """:class:`~superr.costs.QuadraticCost` plus ``w ‖p_f(x) − target‖²`` on a frame.

    Parameters
    ----------
    frame : the frame's name (e.g. ``"panda_hand"``).
    target : (3,) world position [m].
    weight : ``w`` of the running knots 0..N-1 [1/m²].
    terminal_weight : ``w_T`` of knot N [1/m²].
    **quadratic : ``Q``, ``R``, ``QT``, ``x_ref``, ``u_ref`` of the quadratic part
        (:class:`~superr.costs.QuadraticCost`).
    """

    def __init__(self, frame, target, weight=0.0, terminal_weight=0.0, **quadratic):
        super().__init__(**quadratic)
        if not isinstance(frame, str):
            raise InputError("frame", "a frame name", repr(frame))
        self.frame, self.target = frame, as_vector("target", target, 3)
        self.weight, self.terminal_weight = float(weight), float(terminal_weight)
        if not (self.weight >= 0 and self.terminal_weight >= 0):
            raise InputError("weight", "weights >= 0", f"{weight}, {terminal_weight}")

    def create_data(self, model, N):
        """The quadratic part's data and the frame's Pinocchio buffers for ``model``."""
        data = super().create_data(model, N)
        pm = getattr(model, "pin_model", None)
        if not isinstance(pm, pin.Model):
            raise InputError("model", "a model with a pin_model (MultibodyModel)",
                             type(model).__name__)
        if not pm.existFrame(self.frame):
            raise InputError("frame", "a frame of the model", repr(self.frame))
        from ..constraints.frames import frame_kinematics

        data.frame_id, data.pin_model, data.pin_data = pm.getFrameId(self.frame), pm, \
            pm.createData()
        data.kin, data.idx = frame_kinematics(model, [data.frame_id])
        data.w = np.full(N + 1, self.weight)
        data.w[N] = self.terminal_weight
        return data

    def residuals(self, data, xs, jac=True):
        """``p_f(x_k) − target`` (K, 3) and, if ``jac``, ``∂p_f/∂δq`` (K, 3, nv) (from the
        model's shared frame kinematics when the batch derivative saw these states)."""
        if jac:
            P, J = data.kin.get(xs, data.idx)
            return P[:, 0] - self.target, J[:, 0]
        m, d, f, nq = data.pin_model, data.pin_data, data.frame_id, data.pin_model.nq
        r = np.empty((len(xs), 3))
        for k, x in enumerate(xs):
            pin.forwardKinematics(m, d, x[:nq])
            r[k] = pin.updateFramePlacement(m, d, f).translation
        return r - self.target, None

    def value(self, data, xs, us) -> float:
        """The quadratic part plus the frame terms."""
        r = self.residuals(data, xs, jac=False)[0]
        return super().value(data, xs, us) + float(data.w[:len(xs)] @ np.sum(r * r, axis=1))

    def quadratic(self, data, xs, us):
        """The quadratic part's Gauss-Newton model plus the frame terms' (state rows)."""
        gx, gu, Hxx, Huu = super().quadratic(data, xs, us)
        r, J = self.residuals(data, xs)
        w = 2.0 * data.w[:len(xs), None, None]
        nv = J.shape[2]
        if not (gx.flags.writeable and Hxx.flags.writeable):  # (the quadratic part's
            gx, Hxx = np.array(gx), np.array(Hxx)             # are new arrays: no copy)
        Jt = np.swapaxes(J, 1, 2)
        gx[:, :nv] += (w * (Jt @ r[:, :, None]))[:, :, 0]
        Hxx[:, :nv, :nv] += w * (Jt @ J)
        return gx, gu, Hxx, Huu
