"""Joint state–parameter estimation: the manifold UKF over the augmented ``[x, p]``.

The parameters ``p`` (npar,) are appended to the state, Euclidean, and follow a random walk

.. math::
    x_{k+1} = f(x_k, u_k, p_k) \\oplus w_k,\\quad w_k \\sim N(0, Q),\\qquad
    p_{k+1} = p_k + w^p_k,\\quad w^p_k \\sim N(0, q_p\\,\\Delta t\\, I)

where ``q_p`` [parameter units² / s] is the random-walk *intensity* (:data:`PARAM_RW`,
setting ``param_rw``). The filter is :class:`~superr.estimation.UnscentedKalmanFilter`
unchanged, run on an augmented model (:class:`AugmentedModel`: tangent ``[δx, δp]``, the
dynamics evaluated with each sigma point's own parameters) and an augmented measurement
(:class:`AugmentedMeasurement`: the robot's measurement of the ``x`` part). The parameters
are learnt through the cross-covariance between ``p`` and the predicted state, e.g. a CoM
offset through the angular acceleration its gravity torque causes.

:meth:`JointUKF.estimate` hands the planner ``x̂, Σx`` (the state block) and ``p̂, Σp``
(the parameter block) every step, so an MPC plans with the current parameter estimate and
its :class:`~superr.uncertainty.Parameters` source takes the current ``Σp``.

Why a random walk on constant parameters: without it ``Σp`` only shrinks (like 1/t under
steady excitation), the filter ends up certain of a value it learnt under one linearisation,
and a parameter that changes is never followed; with an intensity ``q_p`` the posterior
settles at a floor that grows with ``q_p`` (for one parameter measured directly,
``σ² ≈ sqrt(q_p · r)`` at an information rate ``1/r``) and the estimate follows a change.
``tests/test_adaptive.py`` checks both on the linear toy, and that with ``q_p = 0`` neither
happens.

Why so small: the default ``q_p = 1e-9`` per second must not swamp what a flight teaches.
Measured in the racetrack (Adaptive-SuperR-MPC, ``racetrack.run(trials=4,
methods=["Adaptive-SuperR-MPC"])``, seed 0, 5 s runs), the posterior standard deviations
at the end are ≈ 1.0 g on the mass, ≈ 0.054 mm on the CoM offset in x and y (variance
≈ 2.9e-9 m²) and ≈ 2.7 mm in z, from a prior of 22 g and 22 mm. Over a 5 s run the walk
adds ``q_p · T = 5e-9`` per parameter: negligible for the mass and z, of the order of the
x-y posterior variance, which it holds up. It is a floor, not a tracker: σ grows by only
0.03 mm/√s, far too slow to follow a payload that changes in flight (give ``param_rw``
for that). The hover test's parameter NEES is inside the 95 % band with the default
(``tests/test_adaptive.py``).
"""

from __future__ import annotations

import numpy as np

from ..actions.base import ActionModelAbstract
from ..actions.rigid import _ROT, _rodrigues, quat_to_rot
from ..actions.state import StateAbstract
from ..estimate import Estimate
from ..exceptions import InputError
from ..validation import as_covariance, as_vector
from .measurements import MeasurementModel
from .ukf import UnscentedKalmanFilter

__all__ = ["AugmentedMeasurement", "AugmentedModel", "AugmentedState", "JointUKF",
           "PARAM_RW"]

#: default random-walk intensity of the parameters [units² / s], per parameter
PARAM_RW = 1e-9


class AugmentedState(StateAbstract):
    """``state × R^npar``: coordinates ``[x, p]``, tangent ``[δx, δp]`` (``p`` Euclidean)."""

    def __init__(self, state: StateAbstract, npar: int):
        self.base, self.npar = state, int(npar)
        super().__init__(state.nx + self.npar, state.ndx + self.npar)

    def integrate_batch(self, xs, dxs):
        """``[x ⊕ δx, p + δp]`` row-wise (also single vectors)."""
        xs, dxs = np.asarray(xs, float), np.asarray(dxs, float)
        nx, ndx = self.base.nx, self.base.ndx
        shape = np.broadcast_shapes(xs.shape[:-1], dxs.shape[:-1])
        out = np.empty(shape + (self.nx,))
        xb = np.broadcast_to(xs[..., :nx], shape + (nx,))
        db = np.broadcast_to(dxs[..., :ndx], shape + (ndx,))
        out[..., :nx] = (self.base.integrate_batch(xb, db) if shape else
                         self.base.integrate(xb, db))
        out[..., nx:] = xs[..., nx:] + dxs[..., ndx:]
        return out

    def difference_batch(self, x0s, x1s):
        """``[x1 ⊖ x0, p1 − p0]`` row-wise (also single vectors)."""
        x0s, x1s = np.asarray(x0s, float), np.asarray(x1s, float)
        nx, ndx = self.base.nx, self.base.ndx
        shape = np.broadcast_shapes(x0s.shape[:-1], x1s.shape[:-1])
        out = np.empty(shape + (self.ndx,))
        a = np.broadcast_to(x0s[..., :nx], shape + (nx,))
        b = np.broadcast_to(x1s[..., :nx], shape + (nx,))
        out[..., :ndx] = self.base.difference_batch(a, b) if shape else self.base.difference(a, b)
        out[..., ndx:] = x1s[..., nx:] - x0s[..., nx:]
        return out

    def integrate(self, x, dx):
        """``x ⊕ dx`` of one augmented state."""
        return self.integrate_batch(x, dx)

    def difference(self, x0, x1):
        """``x1 ⊖ x0`` of two augmented states."""
        return self.difference_batch(x0, x1)

    def Jintegrate(self, x, dx):
        """Not provided (the UKF needs no Jacobians)."""
        raise NotImplementedError("AugmentedState is for filtering only")

    def Jdifference(self, x0, x1):
        """Not provided (the UKF needs no Jacobians)."""
        raise NotImplementedError("AugmentedState is for filtering only")


def quadrotor_step_rows(model, xs, us, P):
    """The quadrotor's RK4 step ``f(x_i, u_i, p_i)`` (n, 13) with parameters per row ``P``
    (n, 4): :meth:`QuadrotorModel.calc_batch` (one ``p`` for all rows) with ``m`` and ``r``
    stacked (the same Newton–Euler equations, checked against it by the tests)."""
    D, dt = model.differential, model.dt
    m, r = P[:, 0], P[:, 1:4]
    rz = np.stack([r[:, 1], -r[:, 0], np.zeros(len(r))], axis=1)  # r × e_z

    def xdot(R, v, w):
        W = (us * us) @ (D.mix.T / 3600.0)
        T = W[:, 0]
        Jw = w @ D.J.T
        wd = (W[:, 1:] - T[:, None] * rz - np.cross(w, Jw)) @ D.J_inv.T
        wr = np.cross(w, r)
        b = np.cross(r, wd) - np.cross(w, wr)
        b[:, 2] += T / m
        out = np.empty((len(v), 12))
        out[:, :3], out[:, 6:9], out[:, 9:] = v, w, wd
        out[:, 3:6] = D.gravity + (R @ b[:, :, None])[..., 0]
        return out

    xs = np.asarray(xs, float)
    R0 = quat_to_rot(xs[:, 6:10])
    k = xdot(R0, xs[:, 3:6], xs[:, 10:13])
    ksum = k.copy()
    for c, wgt in ((0.5, 2.0), (0.5, 2.0), (1.0, 1.0)):
        d = c * dt * k
        E = _rodrigues(d[:, _ROT], jac=False)[0]
        k = xdot(R0 @ E, xs[:, 3:6] + d[:, 3:6], xs[:, 10:13] + d[:, 9:])
        ksum += wgt * k
    return model.state.integrate_batch(xs, dt / 6.0 * ksum)


class AugmentedModel(ActionModelAbstract):
    """``[x, p]⁺ = [f(x, u, p), p]`` for a model's filter (no parameters of its own).

    ``calc_batch`` evaluates each row with its own ``p``: vectorised for the quadrotor
    (:func:`quadrotor_step_rows`), row by row (``model.calc``) for any other model.
    Jacobians are not provided (the UKF does not need them).
    """

    def __init__(self, model: ActionModelAbstract):
        if not isinstance(model, ActionModelAbstract):
            raise InputError("model", "an ActionModelAbstract", type(model).__name__)
        self.base = model
        super().__init__(AugmentedState(model.state, model.npar), model.nu, 0, model.dt)
        from ..actions.quadrotor import QuadrotorModel

        self._rows = quadrotor_step_rows if isinstance(model, QuadrotorModel) else None
        self._d = model.create_data()

    def calc(self, data, x, u, p=None):
        """``data.xnext = [f(x, u, p), p]`` for one augmented state (``p`` is ignored)."""
        data.xnext[:] = self._step(np.asarray(x, float)[None], np.asarray(u, float)[None])[0]

    def calc_diff(self, data, x, u, p=None):
        """Not provided (the UKF needs no Jacobians)."""
        raise NotImplementedError("AugmentedModel is for filtering only")

    def calc_batch(self, bdata, xs, us, p=None):
        """Every row with its own parameters (``p`` is ignored)."""
        bdata.xnext[:] = self._step(np.asarray(xs, float), np.asarray(us, float))

    def _step(self, xs, us):
        b, nx = self.base, self.base.nx
        out = np.empty_like(xs)
        out[:, nx:] = xs[:, nx:]
        if self._rows is not None:
            out[:, :nx] = self._rows(b, xs[:, :nx], us, xs[:, nx:])
        else:
            for i in range(len(xs)):
                b.calc(self._d, xs[i, :nx], us[i], xs[i, nx:])
                out[i, :nx] = self._d.xnext
        return out


class AugmentedMeasurement(MeasurementModel):
    """A measurement of the ``x`` part of ``[x, p]`` (the parameters are not measured)."""

    def __init__(self, measurement: MeasurementModel, nx: int):
        if not isinstance(measurement, MeasurementModel):
            raise InputError("measurement", "a MeasurementModel", type(measurement).__name__)
        self.base, self._nx = measurement, int(nx)
        self.euclidean = measurement.euclidean
        super().__init__(measurement.nz, measurement.dim, measurement.R)

    def check_state(self, state):
        """The base measurement's check, on the ``x`` part of an augmented state."""
        self.base.check_state(state.base if isinstance(state, AugmentedState) else state)

    def h_batch(self, xs):
        """The base measurement of the ``x`` columns."""
        return self.base.h_batch(np.asarray(xs)[:, :self._nx])

    def residual_batch(self, zs, zhats):
        """The base measurement's ``z ⊖ ẑ``."""
        return self.base.residual_batch(zs, zhats)

    def integrate(self, z, dz):
        """The base measurement's ``z ⊕ dz``."""
        return self.base.integrate(z, dz)


class JointUKF(UnscentedKalmanFilter):
    """The manifold UKF over ``[x, p]`` with random-walk parameters (see the module docstring).

    The augmented mean and covariance are :attr:`x_aug`, :attr:`P_aug`; :attr:`x`, :attr:`P`
    are the state parts, :attr:`p`, :attr:`Sp` the parameter parts.

    Parameters
    ----------
    model : the robot's discrete dynamics ``x⁺ = f(x, u, p)`` (e.g. the quadrotor).
    Q : (ndx, ndx) state process noise per step (tangent space).
    x0, P0 : (nx,) initial state mean and (ndx, ndx) its covariance.
    p0, Sp0 : (npar,) prior parameter mean and (npar, npar) its covariance.
    measurement : the robot's :class:`~superr.estimation.measurements.MeasurementModel`.
    param_rw : random-walk intensity ``q_p`` [units²/s]: a scalar, a diagonal (npar,) or a
        matrix; per step it adds ``q_p · dt``. Default :data:`PARAM_RW`.
    **ukf : ``alpha``, ``beta``, ``kappa``, ``max_mean_iter``, ``mean_tol`` of the UKF.
    """

    def __init__(self, model, Q, x0, P0, p0, Sp0, measurement: MeasurementModel, *,
                 param_rw=PARAM_RW, **ukf):
        if not isinstance(model, ActionModelAbstract):
            raise InputError("model", "an ActionModelAbstract", type(model).__name__)
        if model.npar < 1:
            raise InputError("model", "a model with parameters (npar >= 1)", "npar=0")
        self.base_model = model
        nx, n, npar = model.nx, model.ndx, model.npar
        self._nxb, self._ndxb = nx, n
        self.param_rw = as_covariance("param_rw", param_rw, npar)
        Q = as_covariance("Q", Q, n)
        Qa = np.zeros((n + npar, n + npar))
        Qa[:n, :n], Qa[n:, n:] = Q, self.param_rw * model.dt
        xa = np.r_[as_vector("x0", x0, nx), as_vector("p0", p0, npar)]
        Pa = np.zeros_like(Qa)
        Pa[:n, :n], Pa[n:, n:] = as_covariance("P0", P0, n), as_covariance("Sp0", Sp0, npar)
        super().__init__(AugmentedModel(model), Qa, xa, Pa,
                         AugmentedMeasurement(measurement, nx), **ukf)

    # -- the parts -------------------------------------------------------------------------
    @property
    def x_aug(self) -> np.ndarray:
        """(nx + npar,) augmented mean (a copy)."""
        return self._x.copy()

    @property
    def P_aug(self) -> np.ndarray:
        """(ndx + npar,)² augmented covariance (a copy)."""
        return self._P.copy()

    @property
    def x(self) -> np.ndarray:
        """(nx,) state mean (a copy)."""
        return self._x[:self._nxb].copy()

    @property
    def P(self) -> np.ndarray:
        """(ndx, ndx) state covariance (a copy)."""
        return self._P[:self._ndxb, :self._ndxb].copy()

    @property
    def p(self) -> np.ndarray:
        """(npar,) parameter mean p̂ (a copy)."""
        return self._x[self._nxb:].copy()

    @property
    def Sp(self) -> np.ndarray:
        """(npar, npar) parameter covariance Σp (a copy)."""
        return self._P[self._ndxb:, self._ndxb:].copy()

    @property
    def Sxp(self) -> np.ndarray:
        """(ndx, npar) cross-covariance of the state and parameter errors (a copy)."""
        return self._P[:self._ndxb, self._ndxb:].copy()

    def reset(self, x0, P0, t: float = 0.0, *, p0=None, Sp0=None) -> None:
        """Restart the state part from ``x0, P0``; the parameters from ``p0, Sp0`` if given
        (else they keep their mean and covariance; cross-covariances are dropped)."""
        m = self.base_model
        p0 = self.p if p0 is None else as_vector("p0", p0, m.npar)
        Sp0 = self.Sp if Sp0 is None else as_covariance("Sp0", Sp0, m.npar)
        n = self._ndxb
        Pa = np.zeros_like(self._P)
        Pa[:n, :n], Pa[n:, n:] = as_covariance("P0", P0, n), Sp0
        self._x = np.r_[as_vector("x0", x0, m.nx), p0]
        self._P = Pa
        self.t = float(t)

    def estimate(self, p=None, Sp=None, t: float | None = None) -> Estimate:
        """The planner's :class:`~superr.Estimate`: ``x̂, Σx``, the estimated ``p̂, Σp`` and
        their cross-covariance ``Σxp`` (for :class:`~superr.uncertainty.JointEstimate`).

        ``p``/``Sp`` (the plain UKF's overrides) must be None here: the parameters are the
        filter's."""
        if p is not None or Sp is not None:
            raise InputError("p", "None (a JointUKF estimates the parameters itself)",
                             "a value")
        return Estimate(x=self.x, Sx=self.P, p=self.p, Sp=self.Sp,
                        t=self.t if t is None else float(t), Sxp=self.Sxp)

    def predict(self, u, p=None) -> None:
        """One step with input ``u`` (nu,); ``p`` is ignored (the filter's own parameters)."""
        super().predict(u, None)

    def step(self, u, p=None, z=None) -> Estimate:
        """:meth:`predict` with ``u``, then :meth:`update` with ``z`` if given; returns
        :meth:`estimate`. ``p`` is ignored (the parameters are estimated)."""
        self.predict(u)
        if z is not None:
            self.update(z)
        return self.estimate()

    def __repr__(self):
        return (f"JointUKF(model={type(self.base_model).__name__}, n={self.n}, "
                f"param_rw diag={np.diag(self.param_rw).tolist()})")
