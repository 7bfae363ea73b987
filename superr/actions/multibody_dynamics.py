"""The continuous dynamics of a Pinocchio robot: ``ẋ = (v, q̈)``, ``q̈`` by ABA.

:class:`MultibodyDynamics` holds the robot (a ``pinocchio.Model``, copied), its actuation
(:mod:`superr.actions.multibody_actuation`) and its inertial-parameter descriptions
(:mod:`superr.actions.multibody_params`). One knot's derivatives come from
``pin.computeABADerivatives`` (``∂q̈/∂q``, ``∂q̈/∂v`` and ``M⁻¹``, reused for ``∂q̈/∂u``) and,
with parameters, ``pin.computeJointTorqueRegressor`` (``∂q̈/∂π = −M⁻¹ Y(q, v, q̈)``); the
stacks of a horizon live in a :class:`_Work` that the model's data own, so an integrator
(:class:`~superr.actions.multibody.MultibodyModel`) can finish all knots at once.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from ..exceptions import InputError
from .base import DifferentialActionDataAbstract, DifferentialActionModelAbstract
from .multibody_actuation import ThrustCoefficients, Thrusters, default_torque_matrix
from .multibody_params import InertialParameters, check_consistent
from .multibody_state import StateMultibody

__all__ = ["MultibodyDynamics"]


class _Work:
    """Pinocchio buffers and stacked derivatives of ``n`` knots (one model's)."""

    def __init__(self, dyn: MultibodyDynamics, n: int):
        nv, nu, npar = dyn.nv, dyn.nu, dyn.npar
        self.pin_model = dyn.pin_model.copy()  # its inertias follow p; the model's never do
        self.pin_data = self.pin_model.createData()
        self.fext = pin.StdVec_Force()
        for _ in range(self.pin_model.njoints):
            self.fext.append(pin.Force.Zero())
        self.p, self.dpi = None, None
        # [∂q̈/∂δq, ∂q̈/∂v] side by side: the integrator scales both with one operation
        self.a, self.Ax = np.zeros((n, nv)), np.zeros((n, nv, 2 * nv))
        self.Aq, self.Av = self.Ax[:, :, :nv], self.Ax[:, :, nv:]
        self.Minv, self.Au = np.zeros((n, nv, nv)), np.zeros((n, nv, nu))
        self.Y = np.zeros((n, nv, 10 * len(dyn.bound)))
        self.Ap = np.zeros((n, nv, npar))
        self.scale = np.ones(dyn.nt)  # thrust scales of p (ThrustCoefficients), nominal 1
        self.Apt = np.zeros((n, nv, len(dyn.thrust_rotors)))


class MultibodyDynamics(DifferentialActionModelAbstract):
    """Continuous dynamics ``ẋ = (v, q̈)`` of a ``pinocchio.Model``.

    Parameters
    ----------
    pin_model : the robot (copied; fixed or floating base, any joints).
    actuation : ``B`` (nv, nu_j) of the joint torques ``τ = B u_j``; default a torque on
        every joint (fixed base) or on every joint but the floating root; ``B`` with zero
        columns for a robot moved by thrusters only.
    thrusters : a :class:`~superr.actions.multibody_actuation.Thrusters` or None; its inputs
        come first in ``u``.
    parameters : inertial-parameter descriptions (:class:`~superr.robots.Payload`,
        :class:`~superr.robots.BodyParameters`) and at most one
        :class:`~superr.actions.multibody_actuation.ThrustCoefficients`; ``p`` is the
        inertial slices in order, then the thrust scales.
    """

    def __init__(self, pin_model: pin.Model, *, actuation=None, thrusters=None, parameters=()):
        if not isinstance(pin_model, pin.Model):
            raise InputError("pin_model", "a pinocchio.Model", type(pin_model).__name__)
        self.pin_model = pin_model.copy()
        nv = pin_model.nv
        if actuation is None:
            B = np.zeros((nv, 0)) if thrusters is not None else default_torque_matrix(pin_model)
        else:
            B = np.asarray(actuation, dtype=float)
            if B.ndim != 2 or B.shape[0] != nv or not np.all(np.isfinite(B)):
                raise InputError("actuation", f"a finite ({nv}, nu) matrix", str(B.shape))
        self.B = B
        self._full = thrusters is None and B.shape == (nv, nv) and np.array_equal(B, np.eye(nv))
        if thrusters is not None and not isinstance(thrusters, Thrusters):
            raise InputError("thrusters", "a Thrusters or None", type(thrusters).__name__)
        self.thrusters = thrusters
        self.rotor_groups = thrusters.bind(self.pin_model) if thrusters else []
        self.nt = thrusters.n if thrusters else 0
        if isinstance(parameters, (InertialParameters, ThrustCoefficients)):
            parameters = (parameters,)
        self.bound, thrust = [], [d for d in parameters if isinstance(d, ThrustCoefficients)]
        for i, d in enumerate(parameters):
            if isinstance(d, ThrustCoefficients):
                continue
            if not isinstance(d, InertialParameters):
                raise InputError(f"parameters[{i}]", "a Payload, BodyParameters or "
                                 "ThrustCoefficients", type(d).__name__)
            self.bound.append(d.bind(self.pin_model))
        if len(thrust) > 1 or (thrust and not self.nt):
            raise InputError("parameters", "at most one ThrustCoefficients, with thrusters",
                             f"{len(thrust)} with {self.nt} thrusters")
        self.thrust_rotors = thrust[0].rotors_of(self.nt) if thrust else np.zeros(0, int)
        joints = [b.joint for b in self.bound]
        if len(set(joints)) != len(joints):
            raise InputError("parameters", "descriptions of distinct bodies", f"joints {joints}")
        self.slices, k = [], 0
        for b in self.bound:
            self.slices.append(slice(k, k + b.npar))
            k += b.npar
        nt = len(self.thrust_rotors)
        self.thrust_slice, k = slice(k, k + nt), k + nt
        p0 = np.concatenate([b.p_nominal for b in self.bound] + [np.ones(nt)])
        self.parameter_names = tuple(n for b in self.bound for n in b.names) + tuple(
            f"thrust_scale_{i}" for i in self.thrust_rotors)
        # per rotor group: its rotors that are scaled (positions in the group, columns)
        self._scaled = [(np.flatnonzero(np.isin(idx, self.thrust_rotors)),
                         np.searchsorted(self.thrust_rotors, idx[np.isin(idx, self.thrust_rotors)]))
                        for _, idx, _ in self.rotor_groups]
        self.nq, self.nv = pin_model.nq, nv
        super().__init__(StateMultibody(self.pin_model), nu=self.nt + B.shape[1], npar=k,
                         p_nominal=p0)
        # columns of the joint torque regressor (nv, 10 (njoints-1)) of each bound joint
        self._ycols = np.concatenate([np.arange(10 * (b.joint - 1), 10 * b.joint)
                                      for b in self.bound]).astype(int) if self.bound else None

    # -- data ------------------------------------------------------------------------------
    def create_data(self):
        """``xdot`` (ndx,), ``fx``, ``fu``, ``fp`` and one knot's Pinocchio buffers."""
        d = DifferentialActionDataAbstract(self)
        d.work = _Work(self, 1)
        return d

    def set_parameters(self, work: _Work, p) -> None:
        """Give ``work``'s Pinocchio model the inertias of ``p`` (once per new ``p``)."""
        if not self.npar or (work.p is not None and np.array_equal(work.p, p)):
            return  # (no parameters: nothing to set)
        dpi = []
        for b, sl in zip(self.bound, self.slices, strict=True):
            pi, D = b.pi(p[sl])
            check_consistent("p", pi, f"{', '.join(b.names)} of joint "
                             f"{self.pin_model.names[b.joint]!r}")
            if type(b.description).__name__ == "Payload" and not p[sl][0] >= 0:
                raise InputError("p", "a payload mass >= 0 [kg]", repr(p[sl][0]))
            work.pin_model.inertias[b.joint] = pin.Inertia.FromDynamicParameters(pi)
            dpi.append(D)
        if dpi:  # block rows per bound joint, columns per slice of p
            D = np.zeros((10 * len(dpi), self.npar))
            for i, (Di, sl) in enumerate(zip(dpi, self.slices, strict=True)):
                D[10 * i:10 * i + 10, sl] = Di
            work.dpi = D
        if len(self.thrust_rotors):
            s = p[self.thrust_slice]
            if not np.all(s >= 0):
                raise InputError("p", "thrust scales >= 0", repr(s))
            work.scale[self.thrust_rotors] = s
        work.p = np.array(p, dtype=float)

    # -- one knot ----------------------------------------------------------------------------
    def _forces(self, work, u):
        """Joint torques ``τ`` and, with thrusters, the external forces (or None)."""
        tau = u if self._full else self.B @ u[self.nt:]
        if not self.nt:
            return tau, None
        T = self.thrusters.thrust(u[:self.nt])[0] * work.scale
        for j, idx, W in self.rotor_groups:
            work.fext[j] = pin.Force(W @ T[idx])
        return tau, work.fext

    def acceleration(self, work, q, v, u, p):
        """``q̈`` (nv,) by ABA at one knot."""
        self.set_parameters(work, p)
        tau, fext = self._forces(work, u)
        m, d = work.pin_model, work.pin_data
        return pin.aba(m, d, q, v, tau) if fext is None else pin.aba(m, d, q, v, tau, fext)

    def derivatives(self, work, k, q, v, u, p) -> None:
        """Row ``k`` of ``work``'s stacks: ``q̈``, ``∂q̈/∂δq``, ``∂q̈/∂v``, ``M⁻¹``, ``∂q̈/∂u``
        and, with parameters, the regressor columns ``Y`` (``∂q̈/∂p`` is
        :meth:`finish`'s, for all rows at once)."""
        m, d = work.pin_model, work.pin_data
        tau, fext = self._forces(work, u)
        if fext is None:
            dq, dv, Minv = pin.computeABADerivatives(m, d, q, v, tau)
        else:
            dq, dv, Minv = pin.computeABADerivatives(m, d, q, v, tau, fext)
        work.Aq[k], work.Av[k], work.Minv[k], work.a[k] = dq, dv, Minv, d.ddq
        if self.nt:
            g, dg = self.thrusters.thrust(u[:self.nt])
            dT = dg * work.scale
            for (j, idx, W), (sel, cols) in zip(self.rotor_groups, self._scaled, strict=True):
                G = Minv @ (pin.getJointJacobian(m, d, j, pin.ReferenceFrame.LOCAL).T @ W)
                work.Au[k][:, idx] = G * dT[idx]
                if sel.size:  # ∂q̈/∂s_i = M⁻¹ J_jᵀ W_i g(u_i)
                    work.Apt[k][:, cols] = G[:, sel] * g[idx[sel]]
        if self.bound:
            Y = pin.computeJointTorqueRegressor(m, d, q, v, work.a[k])
            work.Y[k] = Y[:, self._ycols]

    def finish(self, work, n) -> None:
        """``∂q̈/∂u_j = M⁻¹ B`` and ``∂q̈/∂p = −M⁻¹ Y ∂π/∂p`` for the first ``n`` rows."""
        if self._full:  # ∂q̈/∂u = M⁻¹: the integrator reads work.Minv itself
            pass
        elif self.B.shape[1]:
            work.Au[:n, :, self.nt:] = work.Minv[:n] @ self.B
        if self.bound:
            work.Ap[:n] = -(work.Minv[:n] @ (work.Y[:n] @ work.dpi))
        if len(self.thrust_rotors):
            work.Ap[:n, :, self.thrust_slice] = work.Apt[:n]

    # -- the differential model's interface (RK4 / explicit Euler of base.py) -----------------
    def calc(self, data, x, u, p):
        """``data.xdot = (v, q̈)``."""
        nq = self.nq
        data.xdot[:self.nv] = x[nq:]
        data.xdot[self.nv:] = self.acceleration(data.work, x[:nq], x[nq:], u, p)

    def calc_diff(self, data, x, u, p):
        """``xdot`` and ``fx = [[0, I], [∂q̈/∂δq, ∂q̈/∂v]]``, ``fu``, ``fp``."""
        nq, nv, w = self.nq, self.nv, data.work
        self.set_parameters(w, p)
        self.derivatives(w, 0, x[:nq], x[nq:], u, p)
        self.finish(w, 1)
        data.xdot[:nv], data.xdot[nv:] = x[nq:], w.a[0]
        data.fx[:nv] = 0.0
        data.fx[:nv, nv:] = np.eye(nv)
        data.fx[nv:, :nv], data.fx[nv:, nv:] = w.Aq[0], w.Av[0]
        data.fu[:nv], data.fu[nv:] = 0.0, w.Minv[0] if self._full else w.Au[0]
        data.fp[:nv], data.fp[nv:] = 0.0, w.Ap[0]
