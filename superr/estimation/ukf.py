"""Unscented Kalman filter on a state manifold (Wan & van der Merwe, the paper's ref. [25]).

Sigma points live in the tangent space at the mean, ``X_i = x ⊕ ±sqrt((n+λ)P)_i``; propagated
points are averaged on the manifold (Gauss-Newton iterations of the weighted mean of tangent
differences, needed for quaternions) and the covariance is built from tangent differences.
Process noise ``Q`` is additive in the tangent space at the predicted mean. Measurement models
(:mod:`superr.estimation.measurements`) supply ``h``, ``residual`` (z ⊖ ẑ) and ``R``.

The filter evaluates all ``2n+1`` sigma points with one ``model.calc_batch`` call, so a model
with a vectorised batch path (the quadrotor) runs a 12-dim step in well under a millisecond.
"""

from __future__ import annotations

import numpy as np

from ..actions.base import ActionModelAbstract
from ..actions.state import StateVector
from ..estimate import Estimate
from ..exceptions import InputError, SuperrError
from ..validation import as_covariance, as_vector
from .measurements import MeasurementModel

__all__ = ["UnscentedKalmanFilter", "robust_sqrt"]


def robust_sqrt(A: np.ndarray) -> tuple[np.ndarray, bool]:
    """A square root ``L`` with ``L Lᵀ ≈ A`` for a symmetric PSD ``A`` (n, n).

    Tries a Cholesky factor, then Cholesky with growing diagonal jitter (1e-12 … 1e-6 times
    the mean diagonal), then an eigen-decomposition with negative eigenvalues clipped.

    Returns
    -------
    L : (n, n) square root.
    jittered : whether the plain Cholesky failed.
    """
    try:
        return np.linalg.cholesky(A), False
    except np.linalg.LinAlgError:
        pass
    A = 0.5 * (A + A.T)
    n = A.shape[0]
    scale = max(float(np.trace(A)) / max(n, 1), 1e-300)
    for e in (1e-12, 1e-10, 1e-8, 1e-6):
        try:
            return np.linalg.cholesky(A + e * scale * np.eye(n)), True
        except np.linalg.LinAlgError:
            continue
    w, V = np.linalg.eigh(A)
    return V * np.sqrt(np.clip(w, 0.0, None)), True


class UnscentedKalmanFilter:
    """UKF for any :class:`~superr.actions.ActionModelAbstract` (states on a manifold).

    Parameters
    ----------
    model : the discrete dynamics ``x⁺ = f(x, u, p)``; its ``state`` gives ⊕ / ⊖.
    Q : (ndx, ndx) process-noise covariance per step, tangent space (scalar / diagonal accepted).
    x0 : (nx,) initial mean.
    P0 : (ndx, ndx) initial covariance, tangent space at ``x0``.
    measurement : default :class:`~superr.estimation.measurements.MeasurementModel` for
        :meth:`update` (may be None if every ``update`` passes one).
    alpha, beta, kappa : unscented-transform spread and weights, ``λ = α²(n+κ) − n``. The
        default ``α = 1, κ = 0`` gives ``W_m0 = 0``, ``W_c0 = β`` and all other weights
        ``1/(2n)``: no negative weight, so the covariance stays PSD (robust on manifolds).
        Small ``α`` (1e-3, filterpy's habit) gives weights of size 1e6 and cancellation.
    max_mean_iter : Gauss-Newton iterations of the manifold mean (Euclidean spaces use one).
    mean_tol : stop the mean iterations when the tangent step is below this norm (Gauss-Newton
        converges quadratically: on the quadrotor the second step is ~1e-12).
    """

    def __init__(self, model, Q, x0, P0, measurement: MeasurementModel | None = None,
                 alpha: float = 1.0, beta: float = 2.0, kappa: float = 0.0,
                 max_mean_iter: int = 5, mean_tol: float = 1e-9):
        if not isinstance(model, ActionModelAbstract):
            raise InputError("model", "an ActionModelAbstract", type(model).__name__)
        if measurement is not None and not isinstance(measurement, MeasurementModel):
            raise InputError("measurement", "a MeasurementModel", type(measurement).__name__)
        self.model, self.state = model, model.state
        n = self.n = model.ndx
        self.Q = as_covariance("Q", Q, n)
        self._x = as_vector("x0", x0, model.nx).copy()
        self._P = as_covariance("P0", P0, n)
        if measurement is not None:
            measurement.check_state(self.state)
        self.measurement = measurement
        alpha, beta, kappa = float(alpha), float(beta), float(kappa)
        if not (alpha > 0 and np.isfinite(alpha)):
            raise InputError("alpha", "a positive float", repr(alpha))
        if not (beta >= 0 and np.isfinite(beta)):
            raise InputError("beta", "a non-negative float", repr(beta))
        lam = alpha**2 * (n + kappa) - n
        if not (n + lam > 0 and np.isfinite(kappa)):
            raise InputError("kappa", f"a float with alpha²(n+kappa) > 0 (n={n})", repr(kappa))
        self._c = n + lam
        self.Wm = np.full(2 * n + 1, 0.5 / self._c)
        self.Wm[0] = lam / self._c
        self.Wc = self.Wm.copy()
        self.Wc[0] += 1.0 - alpha**2 + beta
        self.max_mean_iter, self.mean_tol = max(1, int(max_mean_iter)), float(mean_tol)
        self._euclid = isinstance(self.state, StateVector)
        self._bdata = model.create_batch_data(2 * n + 1)
        self._us = np.zeros((2 * n + 1, model.nu))
        self._p = model.p_nominal.copy()
        self.t = 0.0
        self.jitter_events = 0
        self.innovation = None  # (dim,) last innovation z ⊖ ẑ
        self.innovation_cov = None  # (dim, dim) its predicted covariance

    # -- state -----------------------------------------------------------------------------
    @property
    def x(self) -> np.ndarray:
        """(nx,) current mean (a copy)."""
        return self._x.copy()

    @property
    def P(self) -> np.ndarray:
        """(ndx, ndx) current covariance in the tangent space at :attr:`x` (a copy)."""
        return self._P.copy()

    def reset(self, x0, P0, t: float = 0.0) -> None:
        """Restart from mean ``x0`` (nx,) and covariance ``P0`` (ndx, ndx) at time ``t`` [s]."""
        self._x = as_vector("x0", x0, self.model.nx).copy()
        self._P = as_covariance("P0", P0, self.n)
        self.t = float(t)

    def estimate(self, p=None, Sp=None, t: float | None = None) -> Estimate:
        """The current :class:`superr.Estimate` for the planner.

        ``p`` (npar,) defaults to the last parameters given to :meth:`predict` (else nominal),
        ``Sp`` (npar, npar) to None (parameters are not estimated), ``t`` [s] to the filter
        clock (``dt`` per :meth:`predict`).
        """
        m = self.model
        p = self._p.copy() if p is None else as_vector("p", p, m.npar)
        Sp = None if Sp is None else as_covariance("Sp", Sp, m.npar)
        return Estimate(x=self.x, Sx=self.P, p=p, Sp=Sp, t=self.t if t is None else float(t))

    # -- unscented transform ---------------------------------------------------------------
    def _sigma(self, x, P):
        L, jit = robust_sqrt(self._c * P)
        self.jitter_events += jit
        d = np.empty((2 * self.n + 1, self.n))
        d[0] = 0.0
        d[1:self.n + 1] = L.T
        d[self.n + 1:] = -L.T
        return self.state.integrate_batch(np.repeat(x[None], len(d), 0), d), d

    def _mean(self, Y, diff, integ, euclid):
        """Weighted manifold mean of the rows of ``Y`` and the tangent deviations from it."""
        r = Y[0]
        for _ in range(self.max_mean_iter):
            D = diff(r, Y)
            m = self.Wm @ D
            if euclid:
                return integ(r, m), D - m
            if float(m @ m) < self.mean_tol**2:  # converged: r is the mean to within tol
                return r, D - m
            r = integ(r, m)
        D = diff(r, Y)
        return r, D - self.Wm @ D

    # -- filter ----------------------------------------------------------------------------
    def predict(self, u, p=None) -> None:
        """Propagate through ``f(·, u, p)`` for one step ``model.dt``.

        ``u`` (nu,) input; ``p`` (npar,) parameters (default: the model's nominal ones).
        """
        m = self.model
        u = as_vector("u", u, m.nu)
        p = m.p_nominal if p is None else as_vector("p", p, m.npar)
        X, _ = self._sigma(self._x, self._P)
        self._us[:] = u
        m.calc_batch(self._bdata, X, self._us, p)
        S = self.state
        x, D = self._mean(
            self._bdata.xnext,
            lambda r, Y: S.difference_batch(np.broadcast_to(r, Y.shape), Y),
            S.integrate, self._euclid)
        P = D.T @ (self.Wc[:, None] * D) + self.Q
        P = 0.5 * (P + P.T)
        if not (np.isfinite(x).all() and np.isfinite(P).all()):
            raise SuperrError(f"UKF predict produced a non-finite state (u={u}, p={p})")
        self._x, self._P, self._p = np.array(x, dtype=float), P, p.copy()
        self.t += m.dt

    def update(self, z, measurement: MeasurementModel | None = None) -> None:
        """Correct with measurement ``z`` (``measurement.nz``,) of the default or given model."""
        meas = self.measurement if measurement is None else measurement
        if meas is None:
            raise InputError("measurement", "a MeasurementModel (none given at construction)")
        if measurement is not None:
            if not isinstance(meas, MeasurementModel):
                raise InputError("measurement", "a MeasurementModel", type(meas).__name__)
            meas.check_state(self.state)
        z = as_vector("z", z, meas.nz)
        X, dX = self._sigma(self._x, self._P)
        zm, dZ = self._mean(meas.h_batch(X), lambda r, Z: meas.residual_batch(Z, r),
                            meas.integrate, meas.euclidean)
        WdZ = self.Wc[:, None] * dZ
        Pzz = dZ.T @ WdZ + meas.R
        Pxz = dX.T @ WdZ
        nu = meas.residual(z, zm)
        try:
            K = np.linalg.solve(Pzz, Pxz.T).T
        except np.linalg.LinAlgError:
            K = Pxz @ np.linalg.pinv(Pzz)
        P = self._P - K @ Pzz @ K.T
        self._x = self.state.integrate(self._x, K @ nu)
        self._P = 0.5 * (P + P.T)
        self.innovation, self.innovation_cov = nu, Pzz

    def step(self, u, p=None, z=None) -> Estimate:
        """:meth:`predict` with ``(u, p)``, then :meth:`update` with ``z`` if given.

        Returns the resulting :meth:`estimate` (with ``p`` as used, ``Sp`` None).
        """
        self.predict(u, p)
        if z is not None:
            self.update(z)
        return Estimate(x=self._x.copy(), Sx=self._P.copy(), p=self._p.copy(), t=self.t)

    def __repr__(self):
        return (f"UnscentedKalmanFilter(model={type(self.model).__name__}, n={self.n}, "
                f"measurement={type(self.measurement).__name__})")
