"""Action models: one discrete step ``x⁺ = f(x, u, p)`` with its Jacobians (Crocoddyl's shape).

A *model* holds constants and is never changed by ``calc``; it creates a *data* object whose
preallocated buffers ``calc`` / ``calc_diff`` fill in place:

- ``data.xnext`` (nx,): the next state,
- ``data.Fx`` (ndx, ndx), ``data.Fu`` (ndx, nu), ``data.Fp`` (ndx, npar): Jacobians of
  ``f`` in the tangent space, ``δx⁺ = Fx δx + Fu δu + Fp δp``.

``calc_diff`` also fills ``xnext``, so one call gives everything a QP needs. A horizon of
knots shares stacked buffers (:class:`ActionBatchData`): each knot's data holds views into
them, so a subclass may override ``calc_diff_batch`` with a vectorised version.

Continuous dynamics are written as a :class:`DifferentialActionModelAbstract`
(``xdot = f_c(x, u, p)`` as a tangent vector) and wrapped by
:class:`IntegratedActionModelEuler` or :class:`IntegratedActionModelRK4`, which chain the
Jacobians through the manifold's ``Jintegrate``.
"""

from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np

from ..exceptions import InputError
from ..validation import as_vector
from .state import StateAbstract, StateVector
from .visual import PoseNotImplementedError, Visual, stack_poses


class ActionDataAbstract:
    """Buffers of one knot. Built by :meth:`ActionModelAbstract.create_data`."""

    def __init__(self, model: ActionModelAbstract, xnext=None, Fx=None, Fu=None, Fp=None):
        self.xnext = np.zeros(model.nx) if xnext is None else xnext
        self.Fx = np.zeros((model.ndx, model.ndx)) if Fx is None else Fx
        self.Fu = np.zeros((model.ndx, model.nu)) if Fu is None else Fu
        self.Fp = np.zeros((model.ndx, model.npar)) if Fp is None else Fp


class ActionBatchData:
    """Stacked buffers of ``n`` knots; ``knots[k]`` is a data object of views into them."""

    def __init__(self, model: ActionModelAbstract, n: int):
        self.n = n
        self.xnext = np.zeros((n, model.nx))
        self.Fx = np.zeros((n, model.ndx, model.ndx))
        self.Fu = np.zeros((n, model.ndx, model.nu))
        self.Fp = np.zeros((n, model.ndx, model.npar))
        self.knots = [
            model.create_data(xnext=self.xnext[k], Fx=self.Fx[k], Fu=self.Fu[k], Fp=self.Fp[k])
            for k in range(n)
        ]


class ActionModelAbstract(ABC):
    """A discrete-time action model ``x⁺ = f(x, u, p)``.

    Parameters
    ----------
    state : the state manifold (``nx``, ``ndx``, ⊕, ⊖).
    nu : number of inputs.
    npar : number of uncertain model parameters ``p``.
    dt : time step [s].
    p_nominal : nominal parameter vector (npar,), used when ``p`` is not given.
    """

    #: names of the parameters, for reports (subclasses override)
    parameter_names: tuple[str, ...] = ()

    def __init__(self, state: StateAbstract | int, nu: int, npar: int, dt: float,
                 p_nominal=None):
        self.state = StateVector(state) if isinstance(state, int) else state
        self.nx = self.state.nx
        self.ndx = self.state.ndx
        self.nu = int(nu)
        self.npar = int(npar)
        try:
            dt = float(dt)
        except (TypeError, ValueError):
            raise InputError("dt", "a positive time step [s]", repr(dt)) from None
        if not (dt > 0 and np.isfinite(dt)):
            raise InputError("dt", "a positive time step [s]", repr(dt))
        self.dt = dt
        self.p_nominal = (np.zeros(self.npar) if p_nominal is None
                          else as_vector("p_nominal", p_nominal, self.npar))

    # -- the two methods every model implements ------------------------------------------
    @abstractmethod
    def calc(self, data: ActionDataAbstract, x: np.ndarray, u: np.ndarray, p: np.ndarray):
        """Fill ``data.xnext`` with ``f(x, u, p)``."""

    @abstractmethod
    def calc_diff(self, data: ActionDataAbstract, x: np.ndarray, u: np.ndarray, p: np.ndarray):
        """Fill ``data.xnext``, ``data.Fx``, ``data.Fu`` and ``data.Fp``."""

    # -- data ------------------------------------------------------------------------------
    def create_data(self, **buffers) -> ActionDataAbstract:
        """A data object; keyword buffers (views) replace the freshly allocated ones."""
        return ActionDataAbstract(self, **buffers)

    def create_batch_data(self, n: int) -> ActionBatchData:
        """Stacked buffers of ``n`` knots (:class:`ActionBatchData`)."""
        return ActionBatchData(self, n)

    def calc_batch(self, bdata: ActionBatchData, xs, us, p) -> None:
        """``calc`` at every knot: rows of ``xs`` (n, nx), ``us`` (n, nu)."""
        for d, x, u in zip(bdata.knots, xs, us, strict=False):
            self.calc(d, x, u, p)

    def calc_diff_batch(self, bdata: ActionBatchData, xs, us, p) -> None:
        """``calc_diff`` at every knot. Override with a vectorised version for speed."""
        for d, x, u in zip(bdata.knots, xs, us, strict=False):
            self.calc_diff(d, x, u, p)

    # -- manifold shortcuts ------------------------------------------------------------------
    def integrate(self, x, dx):
        """``x ⊕ dx`` (nx,) on the model's state manifold."""
        return self.state.integrate(x, dx)

    def difference(self, x0, x1):
        """``x1 ⊖ x0`` (ndx,), the tangent vector at ``x0`` that reaches ``x1``."""
        return self.state.difference(x0, x1)

    # -- public, checked evaluation ------------------------------------------------------------
    def check_args(self, x, u, p=None):
        """Validate ``(x, u, p)`` at the public boundary; ``p=None`` means ``p_nominal``."""
        x = as_vector("x", x, self.nx)
        u = as_vector("u", u, self.nu)
        p = self.p_nominal if p is None else as_vector("p", p, self.npar)
        return x, u, p

    def step(self, x, u, p=None) -> np.ndarray:
        """Checked convenience: return ``f(x, u, p)`` as a new array."""
        x, u, p = self.check_args(x, u, p)
        d = self.create_data()
        self.calc(d, x, u, p)
        return d.xnext.copy()

    def rollout(self, x0, us, p=None) -> np.ndarray:
        """States (len(us)+1, nx) from applying ``us`` open loop from ``x0``."""
        x0 = as_vector("x0", x0, self.nx)
        us = np.asarray(us, dtype=float)
        p = self.p_nominal if p is None else as_vector("p", p, self.npar)
        xs = np.empty((len(us) + 1, self.nx))
        xs[0] = x0
        d = self.create_data()
        for k, u in enumerate(us):
            self.calc(d, xs[k], u, p)
            xs[k + 1] = d.xnext
        return xs

    # -- what a viewer draws (superr.viz reads these; no viewer is imported here) ----------
    def pose(self, x) -> tuple[np.ndarray, np.ndarray]:
        """Where the robot is at state ``x`` (nx,): ``position`` (3,) [m] (world) and
        ``quaternion`` (4,) (w, x, y, z), body → world.

        There is no default (see :mod:`superr.actions.visual`): a model that a viewer shows
        implements it; without it this raises :class:`PoseNotImplementedError`.
        """
        raise PoseNotImplementedError(type(self).__name__)

    def poses(self, xs) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`pose` of every row of ``xs`` (K, nx): positions (K, 3) [m] and quaternions
        (K, 4) (w, x, y, z). Loops over :meth:`pose`; override with a vectorised version."""
        return stack_poses(self, xs)

    def visual(self) -> Visual:
        """How the robot looks (body frame); default a 5 cm sphere."""
        return Visual()

    def __repr__(self):
        return (f"{type(self).__name__}(nx={self.nx}, ndx={self.ndx}, nu={self.nu}, "
                f"npar={self.npar}, dt={self.dt})")


# ---------------------------------------------------------------------------------------------
# continuous dynamics and integrators
# ---------------------------------------------------------------------------------------------
class DifferentialActionDataAbstract:
    """Buffers of a differential model: ``xdot`` (ndx,) and its Jacobians ``fx, fu, fp``."""

    def __init__(self, model: DifferentialActionModelAbstract):
        self.xdot = np.zeros(model.ndx)
        self.fx = np.zeros((model.ndx, model.ndx))
        self.fu = np.zeros((model.ndx, model.nu))
        self.fp = np.zeros((model.ndx, model.npar))


class DifferentialActionModelAbstract(ABC):
    """Continuous dynamics ``ẋ = f_c(x, u, p)``, ``ẋ`` a tangent vector at ``x``."""

    parameter_names: tuple[str, ...] = ()

    def __init__(self, state: StateAbstract | int, nu: int, npar: int, p_nominal=None):
        self.state = StateVector(state) if isinstance(state, int) else state
        self.nx, self.ndx = self.state.nx, self.state.ndx
        self.nu, self.npar = int(nu), int(npar)
        self.p_nominal = (np.zeros(self.npar) if p_nominal is None
                          else as_vector("p_nominal", p_nominal, self.npar))

    @abstractmethod
    def calc(self, data, x, u, p):
        """Fill ``data.xdot``."""

    @abstractmethod
    def calc_diff(self, data, x, u, p):
        """Fill ``data.xdot``, ``data.fx``, ``data.fu``, ``data.fp``."""

    def create_data(self):
        """Fresh buffers ``xdot``, ``fx``, ``fu``, ``fp`` of this model."""
        return DifferentialActionDataAbstract(self)

    # the integrated model asks its differential model for these (same state, same pose)
    pose = ActionModelAbstract.pose
    poses = ActionModelAbstract.poses
    visual = ActionModelAbstract.visual


class _IntegratedData(ActionDataAbstract):
    def __init__(self, model, n_stages, **buffers):
        super().__init__(model, **buffers)
        self.stages = [model.differential.create_data() for _ in range(n_stages)]


class _IntegratedActionModel(ActionModelAbstract):
    """A differential model integrated over ``dt`` with ``n_stages`` evaluations per step."""

    n_stages = 1

    def __init__(self, differential: DifferentialActionModelAbstract, dt: float):
        self.differential = differential
        self.parameter_names = differential.parameter_names
        super().__init__(differential.state, differential.nu, differential.npar, dt,
                         p_nominal=differential.p_nominal)

    def create_data(self, **buffers):
        return _IntegratedData(self, self.n_stages, **buffers)

    def pose(self, x):
        """The differential model's :meth:`~ActionModelAbstract.pose` (same state)."""
        return self.differential.pose(x)

    def poses(self, xs):
        """The differential model's :meth:`~ActionModelAbstract.poses` (same state)."""
        return self.differential.poses(xs)

    def visual(self):
        """The differential model's :meth:`~ActionModelAbstract.visual`."""
        return self.differential.visual()


class IntegratedActionModelEuler(_IntegratedActionModel):
    """Explicit Euler on the manifold: ``x⁺ = x ⊕ dt f_c(x, u, p)``."""

    def calc(self, data, x, u, p):
        """Fill ``data.xnext`` with ``x ⊕ dt f_c(x, u, p)``."""
        s = data.stages[0]
        self.differential.calc(s, x, u, p)
        data.xnext[:] = self.state.integrate(x, self.dt * s.xdot)

    def calc_diff(self, data, x, u, p):
        """Fill ``data.xnext`` and the Jacobians ``Fx``, ``Fu``, ``Fp`` of the Euler step."""
        s = data.stages[0]
        self.differential.calc_diff(s, x, u, p)
        dx = self.dt * s.xdot
        data.xnext[:] = self.state.integrate(x, dx)
        Jx, Jd = self.state.Jintegrate(x, dx)
        data.Fx[:] = Jx + self.dt * (Jd @ s.fx)
        data.Fu[:] = self.dt * (Jd @ s.fu)
        data.Fp[:] = self.dt * (Jd @ s.fp)


class IntegratedActionModelRK4(_IntegratedActionModel):
    """Classical 4th-order Runge-Kutta on the manifold (stage states by ⊕ from ``x``)."""

    _c = (0.5, 0.5, 1.0)
    n_stages = 4

    def calc(self, data, x, u, p):
        """Fill ``data.xnext`` with the RK4 step from ``x``."""
        st, dt, S = data.stages, self.dt, self.state
        self.differential.calc(st[0], x, u, p)
        for i, c in enumerate(self._c):
            xi = S.integrate(x, c * dt * st[i].xdot)
            self.differential.calc(st[i + 1], xi, u, p)
        k = [s.xdot for s in st]
        data.xnext[:] = S.integrate(x, dt / 6.0 * (k[0] + 2 * k[1] + 2 * k[2] + k[3]))

    def calc_diff(self, data, x, u, p):
        """Fill ``data.xnext`` and ``Fx``, ``Fu``, ``Fp``, chained through the four stages."""
        st, dt, S, D = data.stages, self.dt, self.state, self.differential
        D.calc_diff(st[0], x, u, p)
        dk_dx, dk_du, dk_dp = [st[0].fx], [st[0].fu], [st[0].fp]
        for i, c in enumerate(self._c):
            d = c * dt * st[i].xdot
            xi = S.integrate(x, d)
            Jx, Jd = S.Jintegrate(x, d)
            dxi_dx = Jx + c * dt * (Jd @ dk_dx[i])
            dxi_du = c * dt * (Jd @ dk_du[i])
            dxi_dp = c * dt * (Jd @ dk_dp[i])
            s = st[i + 1]
            D.calc_diff(s, xi, u, p)
            dk_dx.append(s.fx @ dxi_dx)
            dk_du.append(s.fx @ dxi_du + s.fu)
            dk_dp.append(s.fx @ dxi_dp + s.fp)
        w = (dt / 6.0, dt / 3.0, dt / 3.0, dt / 6.0)
        d = sum(wi * s.xdot for wi, s in zip(w, st, strict=True))
        data.xnext[:] = S.integrate(x, d)
        Jx, Jd = S.Jintegrate(x, d)
        data.Fx[:] = Jx + Jd @ sum(wi * a for wi, a in zip(w, dk_dx, strict=True))
        data.Fu[:] = Jd @ sum(wi * a for wi, a in zip(w, dk_du, strict=True))
        data.Fp[:] = Jd @ sum(wi * a for wi, a in zip(w, dk_dp, strict=True))
