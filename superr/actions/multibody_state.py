"""The state manifold of a Pinocchio model: ``x = (q, v)``, tangent ``dx = (δq, δv)``.

``q`` (nq,) lives on the model's configuration manifold (free-flyer and spherical joints
store a quaternion ``(x, y, z, w)``, continuous joints ``(cos, sin)``), ``v`` (nv,) is a
vector (free-flyer velocities in the body frame, Pinocchio's convention). ⊕ and ⊖ are
``pin.integrate`` / ``pin.difference`` on ``q`` and ``+`` / ``−`` on ``v``; their Jacobians
come from ``pin.dIntegrate`` / ``pin.dDifference``. A model whose joints are all revolute or
prismatic (a fixed-base arm) is Euclidean: then ⊕ is ``+`` and every Jacobian is ±I, which
:attr:`StateMultibody.euclidean` tells the integrators so they can skip the calls.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from .state import StateAbstract

__all__ = ["StateMultibody", "is_euclidean"]

_EUCLIDEAN_JOINTS = ("JointModelR", "JointModelP", "JointModelTranslation", "JointModelHelical")


def is_euclidean(model: pin.Model) -> bool:
    """Whether every joint of ``model`` has ``q ⊕ dq = q + dq`` (revolute, prismatic, ...)."""
    for j in list(model.joints)[1:]:
        name = j.shortname()
        if j.nq != j.nv or not name.startswith(_EUCLIDEAN_JOINTS) or "Spherical" in name:
            return False
    return True


class StateMultibody(StateAbstract):
    """``x = (q, v)`` of a ``pinocchio.Model`` (``nx = nq + nv``, ``ndx = 2 nv``).

    Parameters
    ----------
    model : the Pinocchio model (not copied; never changed).
    """

    def __init__(self, model: pin.Model):
        super().__init__(model.nq + model.nv, 2 * model.nv)
        self.pin_model = model
        self.nq, self.nv = model.nq, model.nv
        self.euclidean = is_euclidean(model)
        self._eye = np.eye(model.nv)

    def zero(self) -> np.ndarray:
        """``(pin.neutral(model), 0)``."""
        return np.concatenate([pin.neutral(self.pin_model), np.zeros(self.nv)])

    def integrate(self, x, dx):
        """``x ⊕ dx = (q ⊕ δq, v + δv)``."""
        nq, nv = self.nq, self.nv
        x, dx = np.asarray(x, float), np.asarray(dx, float)
        q = x[:nq] + dx[:nv] if self.euclidean else pin.integrate(self.pin_model, x[:nq], dx[:nv])
        return np.concatenate([q, x[nq:] + dx[nv:]])

    def difference(self, x0, x1):
        """``x1 ⊖ x0 = (q1 ⊖ q0, v1 − v0)``."""
        nq = self.nq
        x0, x1 = np.asarray(x0, float), np.asarray(x1, float)
        dq = (x1[:nq] - x0[:nq] if self.euclidean
              else pin.difference(self.pin_model, x0[:nq], x1[:nq]))
        return np.concatenate([dq, x1[nq:] - x0[nq:]])

    def Jintegrate_q(self, q, dq):
        """``(∂(q⊕δq)/∂q, ∂(q⊕δq)/∂δq)``, (nv, nv) each."""
        if self.euclidean:
            return self._eye, self._eye
        m = self.pin_model
        return (pin.dIntegrate(m, q, dq, pin.ArgumentPosition.ARG0),
                pin.dIntegrate(m, q, dq, pin.ArgumentPosition.ARG1))

    def Jintegrate(self, x, dx):
        """Jacobians ``(∂(x⊕dx)/∂x, ∂(x⊕dx)/∂dx)``, block diagonal (ndx, ndx) each."""
        nq, nv = self.nq, self.nv
        Jq, Jd = self.Jintegrate_q(np.asarray(x, float)[:nq], np.asarray(dx, float)[:nv])
        Jx, Jdx = np.eye(self.ndx), np.eye(self.ndx)
        Jx[:nv, :nv], Jdx[:nv, :nv] = Jq, Jd
        return Jx, Jdx

    def Jdifference(self, x0, x1):
        """Jacobians ``(∂(x1⊖x0)/∂x0, ∂(x1⊖x0)/∂x1)``, block diagonal (ndx, ndx) each."""
        nq, nv, m = self.nq, self.nv, self.pin_model
        J0, J1 = -np.eye(self.ndx), np.eye(self.ndx)
        if not self.euclidean:
            q0, q1 = np.asarray(x0, float)[:nq], np.asarray(x1, float)[:nq]
            J0[:nv, :nv] = pin.dDifference(m, q0, q1, pin.ArgumentPosition.ARG0)
            J1[:nv, :nv] = pin.dDifference(m, q0, q1, pin.ArgumentPosition.ARG1)
        return J0, J1

    def integrate_batch(self, xs, dxs):
        """Row-wise ⊕ (one ``pin.integrate`` per row unless Euclidean)."""
        xs, dxs = np.asarray(xs, float), np.asarray(dxs, float)
        if self.euclidean:
            return np.concatenate([xs[..., :self.nq] + dxs[..., :self.nv],
                                   xs[..., self.nq:] + dxs[..., self.nv:]], axis=-1)
        return super().integrate_batch(xs, dxs)

    def difference_batch(self, x0s, x1s):
        """Row-wise ⊖ (one ``pin.difference`` per row unless Euclidean)."""
        x0s, x1s = np.asarray(x0s, float), np.asarray(x1s, float)
        if self.euclidean:
            return x1s - x0s
        return super().difference_batch(x0s, x1s)

    def __repr__(self):
        return f"StateMultibody(nq={self.nq}, nv={self.nv}, euclidean={self.euclidean})"
