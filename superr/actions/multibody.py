"""Any Pinocchio robot as a superr action model: ABA dynamics on the configuration manifold.

- State ``x = (q, v)`` (:class:`~superr.actions.multibody_state.StateMultibody`), tangent
  ``(δq, δv)``, inputs ``u = [thrusts or rotor speeds (if any), joint torques u_j]`` with
  ``τ = B u_j`` (:mod:`superr.actions.multibody_actuation`), parameters ``p`` the
  concatenation of inertial-parameter descriptions
  (:mod:`superr.actions.multibody_params`).
- :class:`MultibodyDynamics`: ``q̈ = ABA(q, v, τ, fext)`` with its derivatives from
  ``pin.computeABADerivatives`` (which also gives ``M⁻¹``, reused for ``∂q̈/∂u`` and
  ``∂q̈/∂π = −M⁻¹ Y(q, v, q̈)``, ``Y`` = ``pin.computeJointTorqueRegressor``).
- :class:`MultibodyModel`: the discrete step, by symplectic Euler (default, Crocoddyl's:
  ``v⁺ = v + dt q̈``, ``q⁺ = q ⊕ dt v⁺``), explicit Euler (``q⁺ = q ⊕ dt v``) or RK4
  (:class:`~superr.actions.IntegratedActionModelRK4` of the dynamics). Its batch derivative
  runs one loop of Pinocchio calls over the knots and does the integrator's algebra for all
  knots at once.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from ..exceptions import InputError
from .base import (
    ActionBatchData,
    ActionDataAbstract,
    ActionModelAbstract,
    DifferentialActionDataAbstract,
    DifferentialActionModelAbstract,
    IntegratedActionModelRK4,
)
from .multibody_actuation import Thrusters, default_torque_matrix
from .multibody_frames import FrameKinematics
from .multibody_params import InertialParameters, check_consistent
from .multibody_state import StateMultibody
from .visual import Visual

__all__ = ["MultibodyDynamics", "MultibodyModel", "StateMultibody", "Thrusters"]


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
        self.a, self.Aq, self.Av = np.zeros((n, nv)), np.zeros((n, nv, nv)), np.zeros((n, nv, nv))
        self.Minv, self.Au = np.zeros((n, nv, nv)), np.zeros((n, nv, nu))
        self.Y = np.zeros((n, nv, 10 * len(dyn.bound)))
        self.Ap = np.zeros((n, nv, npar))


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
        :class:`~superr.robots.BodyParameters`); ``p`` is their slices in order.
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
        if isinstance(parameters, InertialParameters):
            parameters = (parameters,)
        self.bound = []
        for i, d in enumerate(parameters):
            if not isinstance(d, InertialParameters):
                raise InputError(f"parameters[{i}]", "a Payload or BodyParameters",
                                 type(d).__name__)
            self.bound.append(d.bind(self.pin_model))
        joints = [b.joint for b in self.bound]
        if len(set(joints)) != len(joints):
            raise InputError("parameters", "descriptions of distinct bodies", f"joints {joints}")
        self.slices, k = [], 0
        for b in self.bound:
            self.slices.append(slice(k, k + b.npar))
            k += b.npar
        p0 = np.concatenate([b.p_nominal for b in self.bound]) if self.bound else None
        self.parameter_names = tuple(n for b in self.bound for n in b.names)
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
        if work.p is not None and np.array_equal(work.p, p):
            return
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
        work.p = np.array(p, dtype=float)

    # -- one knot ----------------------------------------------------------------------------
    def _forces(self, work, u):
        """Joint torques ``τ`` and, with thrusters, the external forces (or None)."""
        tau = u if self._full else self.B @ u[self.nt:]
        if not self.nt:
            return tau, None
        T = self.thrusters.thrust(u[:self.nt])[0]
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
            dT = self.thrusters.thrust(u[:self.nt])[1]
            for j, idx, W in self.rotor_groups:
                J = pin.getJointJacobian(m, d, j, pin.ReferenceFrame.LOCAL)
                work.Au[k][:, idx] = Minv @ (J.T @ W) * dT[idx]
        if self.bound:
            Y = pin.computeJointTorqueRegressor(m, d, q, v, work.a[k])
            work.Y[k] = Y[:, self._ycols]

    def finish(self, work, n) -> None:
        """``∂q̈/∂u_j = M⁻¹ B`` and ``∂q̈/∂p = −M⁻¹ Y ∂π/∂p`` for the first ``n`` rows."""
        if self._full:
            work.Au[:n] = work.Minv[:n]
        elif self.B.shape[1]:
            work.Au[:n, :, self.nt:] = work.Minv[:n] @ self.B
        if self.bound:
            work.Ap[:n] = -(work.Minv[:n] @ (work.Y[:n] @ work.dpi))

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
        data.fu[:nv], data.fu[nv:] = 0.0, w.Au[0]
        data.fp[:nv], data.fp[nv:] = 0.0, w.Ap[0]


class _MultibodyData(ActionDataAbstract):
    """One knot's buffers; its Pinocchio workspace is made on first use (a batch's knots
    share the batch's)."""

    def __init__(self, model, **buffers):
        super().__init__(model, **buffers)
        self._model, self._work, self._inner = model, None, None

    @property
    def work(self):
        if self._work is None:
            self._work = _Work(self._model.dynamics, 1)
        return self._work

    @property
    def inner(self):
        if self._inner is None:
            self._inner = self._model._inner.create_data()
        return self._inner


class MultibodyModel(ActionModelAbstract):
    """A Pinocchio robot stepped over ``dt``: :class:`MultibodyDynamics` and an integrator.

    Parameters
    ----------
    dynamics : a :class:`MultibodyDynamics`, or a ``pinocchio.Model`` (then ``actuation``,
        ``thrusters`` and ``parameters`` are passed to :class:`MultibodyDynamics`).
    dt : time step [s].
    integrator : ``"symplectic"`` (default), ``"euler"`` or ``"rk4"``.
    """

    INTEGRATORS = ("symplectic", "euler", "rk4")

    def __init__(self, dynamics, dt, *, integrator="symplectic", **kw):
        if isinstance(dynamics, pin.Model):
            dynamics = MultibodyDynamics(dynamics, **kw)
        elif kw:
            raise InputError(next(iter(kw)), "no keyword with a MultibodyDynamics", repr(kw))
        if not isinstance(dynamics, MultibodyDynamics):
            raise InputError("dynamics", "a MultibodyDynamics or a pinocchio.Model",
                             type(dynamics).__name__)
        if integrator not in self.INTEGRATORS:
            raise InputError("integrator", f"one of {self.INTEGRATORS}", repr(integrator))
        self.dynamics, self.integrator = dynamics, integrator
        self.parameter_names = dynamics.parameter_names
        super().__init__(dynamics.state, dynamics.nu, dynamics.npar, dt,
                         p_nominal=dynamics.p_nominal)
        self._inner = (IntegratedActionModelRK4(dynamics, self.dt) if integrator == "rk4"
                       else None)
        self.pin_model = dynamics.pin_model
        self.nq, self.nv = dynamics.nq, dynamics.nv
        self._eye = np.eye(self.nv)
        #: frames that costs and constraints asked for, filled by the batch derivative
        self.kinematics = FrameKinematics(self.pin_model)

    #: the frame a viewer draws (None: the root body of a floating base), and its look
    pose_frame: str | None = None
    pose_visual: Visual | None = None

    def pose(self, x):
        """World position (3,) [m] and attitude (w, x, y, z) of :attr:`pose_frame` (default
        the floating base's root body) at state ``x``."""
        pm = self.pin_model
        x = np.asarray(x, dtype=float)
        if x.shape != (self.nx,):
            raise InputError("x", f"shape ({self.nx},)", str(x.shape))
        name = self.pose_frame
        if name is None:
            if self.state.euclidean:  # a fixed base: no body to follow without a frame
                return super().pose(x)
            fid = next(i for i, f in enumerate(pm.frames) if f.parentJoint == 1
                       and f.type == pin.FrameType.BODY)
        else:
            fid = pm.getFrameId(name)
        d = self.kinematics.pin_data
        pin.framesForwardKinematics(pm, d, x[:self.nq])
        M = d.oMf[fid]
        c = pin.Quaternion(M.rotation).coeffs()  # (x, y, z, w)
        return M.translation.copy(), np.array([c[3], c[0], c[1], c[2]])

    def visual(self):
        """:attr:`pose_visual` (the loader's mesh) or the default sphere."""
        return self.pose_visual if self.pose_visual is not None else Visual()

    def create_data(self, **buffers):
        """One knot's buffers and Pinocchio workspace."""
        return _MultibodyData(self, **buffers)

    def create_batch_data(self, n):
        """Stacked buffers of ``n`` knots and their Pinocchio workspace."""
        b = ActionBatchData(self, n)
        b.work = _Work(self.dynamics, n)
        return b

    def calc(self, data, x, u, p):
        """``data.xnext``: one step of the integrator."""
        if self._inner is not None:
            self._inner.calc(data.inner, x, u, p)
            data.xnext[:] = data.inner.xnext
            return
        nq, dt, S = self.nq, self.dt, self.state
        q, v = x[:nq], x[nq:]
        a = self.dynamics.acceleration(data.work, q, v, u, p)
        vn = v + dt * a
        step = vn if self.integrator == "symplectic" else v
        data.xnext[:nq] = (q + dt * step if S.euclidean
                           else pin.integrate(self.pin_model, q, dt * step))
        data.xnext[nq:] = vn

    def calc_diff(self, data, x, u, p):
        """``data.xnext``, ``Fx``, ``Fu``, ``Fp`` at one knot."""
        if self._inner is not None:
            self._inner.calc_diff(data.inner, x, u, p)
            for k in ("xnext", "Fx", "Fu", "Fp"):
                getattr(data, k)[:] = getattr(data.inner, k)
            return
        self._step_batch(data.work, x[None], u[None], p, data.xnext[None], data.Fx[None],
                         data.Fu[None], data.Fp[None])

    def calc_diff_batch(self, bdata, xs, us, p):
        """All knots: one loop of Pinocchio calls, then the integrator's algebra at once."""
        if self._inner is not None:
            return super().calc_diff_batch(bdata, xs, us, p)
        n = len(xs)
        self._step_batch(bdata.work, xs, us, p, bdata.xnext[:n], bdata.Fx[:n], bdata.Fu[:n],
                         bdata.Fp[:n], self.kinematics if self.kinematics.fids else None)

    def _step_batch(self, w, xs, us, p, xnext, Fx, Fu, Fp, kin=None):
        D, nq, n = self.dynamics, self.nq, len(xs)
        D.set_parameters(w, p)
        if kin is not None:
            kin.begin(n)
        if D._full and not D.bound:  # τ = u: the knot loop is ABA derivatives alone
            pm, pd, aba = w.pin_model, w.pin_data, pin.computeABADerivatives
            Aq, Av, Mi, a = w.Aq, w.Av, w.Minv, w.a
            q, v = xs[:, :nq], xs[:, nq:]
            for k in range(n):
                Aq[k], Av[k], Mi[k] = aba(pm, pd, q[k], v[k], us[k])
                a[k] = pd.ddq
                if kin is not None:  # the knot's kinematics are there: the frames' for free
                    kin.fill(pm, pd, k)
        else:
            for k in range(n):
                D.derivatives(w, k, xs[k, :nq], xs[k, nq:], us[k], p)
                if kin is not None:
                    kin.fill(w.pin_model, w.pin_data, k)
        if kin is not None:
            kin.store(xs)
        D.finish(w, n)
        self._integrate_batch(w, xs, xnext, Fx, Fu, Fp)

    def _integrate_batch(self, w, xs, xnext, Fx, Fu, Fp):
        """The integrator's step and Jacobians from the stacked ``q̈`` and its derivatives."""
        nq, nv, dt, n = self.nq, self.nv, self.dt, len(xs)
        v, vn = xs[:, nq:], xnext[:, nq:]
        np.multiply(w.a[:n], dt, out=vn)
        vn += v
        np.multiply(w.Aq[:n], dt, out=Fx[:, nv:, :nv])
        np.multiply(w.Av[:n], dt, out=Fx[:, nv:, nv:])
        Fx[:, nv:, nv:] += self._eye
        np.multiply(w.Au[:n], dt, out=Fu[:, nv:])
        np.multiply(w.Ap[:n], dt, out=Fp[:, nv:])
        symplectic = self.integrator == "symplectic"
        step = vn if symplectic else v
        if self.state.euclidean:
            np.multiply(step, dt, out=xnext[:, :nq])
            xnext[:, :nq] += xs[:, :nq]
            Jq = Jv = None
        else:
            Jq, Jv = np.empty((n, nv, nv)), np.empty((n, nv, nv))
            for k in range(n):
                qk, dq = xs[k, :nq], dt * step[k]
                xnext[k, :nq] = pin.integrate(self.pin_model, qk, dq)
                Jq[k], Jv[k] = self.state.Jintegrate_q(qk, dq)
        _position_rows(Fx, Fu, Fp, Jq, Jv, dt, nv, symplectic)


def _position_rows(Fx, Fu, Fp, Jq, Jv, dt, nv, symplectic):
    """Rows of ``δq⁺`` from the velocity rows: symplectic ``δq⁺ = Jq δq + dt Jv δv⁺``,
    explicit ``δq⁺ = Jq δq + dt Jv δv`` (``Jq = Jv = I`` when both are None)."""
    if symplectic:
        rows = (Fx[:, nv:], Fu[:, nv:], Fp[:, nv:])
        if Jv is None:
            for F, r in zip((Fx, Fu, Fp), rows, strict=True):
                np.multiply(r, dt, out=F[:, :nv])
        else:
            Fx[:, :nv], Fu[:, :nv], Fp[:, :nv] = (dt * (Jv @ r) for r in rows)
        if Jq is None:
            Fx[:, :nv, :nv] += np.eye(nv)
        else:
            Fx[:, :nv, :nv] += Jq
        return
    Fx[:, :nv, :nv] = np.eye(nv) if Jq is None else Jq
    Fx[:, :nv, nv:] = dt * (np.eye(nv) if Jv is None else Jv)
    Fu[:, :nv], Fp[:, :nv] = 0.0, 0.0
