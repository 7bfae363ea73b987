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
from .base import ActionBatchData, ActionDataAbstract, ActionModelAbstract, IntegratedActionModelRK4
from .multibody_actuation import Thrusters
from .multibody_dynamics import MultibodyDynamics, _Work
from .multibody_frames import FrameKinematics
from .multibody_state import StateMultibody
from .visual import Visual

__all__ = ["MultibodyDynamics", "MultibodyModel", "StateMultibody", "Thrusters"]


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
        #: the constant part of a Euclidean step's ``Fx``: [[I, dt I], [0, I]]
        self._identity_part = np.eye(2 * self.nv)
        self._identity_part[:self.nv, self.nv:] = self.dt * self._eye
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
        if D._full:  # τ = u: the knot loop is ABA derivatives (and regressors) alone
            pm, pd, aba = w.pin_model, w.pin_data, pin.computeABADerivatives
            Aq, Av, Mi, a, Y = w.Aq, w.Av, w.Minv, w.a, w.Y
            q, v = xs[:, :nq], xs[:, nq:]
            cols, reg = D._ycols, pin.computeJointTorqueRegressor
            for k in range(n):
                Aq[k], Av[k], Mi[k] = aba(pm, pd, q[k], v[k], us[k])
                a[k] = pd.ddq
                if kin is not None:  # the knot's kinematics are there: the frames' for free
                    kin.fill(pm, pd, k)
                if cols is not None:  # (after the frames: it runs its own kinematics)
                    Y[k] = reg(pm, pd, q[k], v[k], a[k])[:, cols]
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
        np.multiply(w.Ax[:n], dt, out=Fx[:, nv:])  # [dt ∂q̈/∂δq, dt ∂q̈/∂v]
        np.multiply(w.Minv[:n] if self.dynamics._full else w.Au[:n], dt, out=Fu[:, nv:])
        Fs = (Fx, Fu)
        if self.npar:
            np.multiply(w.Ap[:n], dt, out=Fp[:, nv:])
            Fs = (Fx, Fu, Fp)
        symplectic = self.integrator == "symplectic"
        step = vn if symplectic else v
        if self.state.euclidean:  # δq⁺ = δq + dt δv⁺ (symplectic) or δq + dt δv
            np.multiply(step, dt, out=xnext[:, :nq])
            xnext[:, :nq] += xs[:, :nq]
            for F in Fs:
                if symplectic:
                    np.multiply(F[:, nv:], dt, out=F[:, :nv])
                else:
                    F[:, :nv] = 0.0
            Fx += self._identity_part  # [[I, dt I], [0, I]]
            return
        Fx[:, nv:, nv:] += self._eye
        Jq, Jv = np.empty((n, nv, nv)), np.empty((n, nv, nv))
        for k in range(n):
            qk, dq = xs[k, :nq], dt * step[k]
            xnext[k, :nq] = pin.integrate(self.pin_model, qk, dq)
            Jq[k], Jv[k] = self.state.Jintegrate_q(qk, dq)
        if symplectic:  # δq⁺ = Jq δq + dt Jv δv⁺
            for F in Fs:
                F[:, :nv] = dt * (Jv @ F[:, nv:])
            Fx[:, :nv, :nv] += Jq
        else:  # δq⁺ = Jq δq + dt Jv δv
            Fx[:, :nv, :nv], Fx[:, :nv, nv:] = Jq, dt * Jv
            for F in Fs[1:]:
                F[:, :nv] = 0.0
