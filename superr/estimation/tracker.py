"""Constant-velocity Kalman tracker of an obstacle's position (the paper's §VII-B2 and Fig. 1).

State ``s = [position (d), velocity (d)]`` [m, m/s], ``d`` = 2 or 3. The motion model is the
continuous white-noise acceleration model with intensity (power spectral density) ``q``
[m²/s³]: over an interval ``τ``

.. math::
    F(τ) = \\begin{bmatrix} I & τI \\\\ 0 & I \\end{bmatrix},\\qquad
    Q(τ) = \\begin{bmatrix} τ^3/3\\,Q_a & τ^2/2\\,Q_a \\\\ τ^2/2\\,Q_a & τ\\,Q_a \\end{bmatrix},

with ``Q_a = q I`` (or a per-axis diagonal / matrix). Its exact discretisation composes, so
``k`` steps of ``dt`` accumulate exactly ``F(kdt) P F(kdt)ᵀ + Q(kdt)``; :meth:`predict_horizon`
uses that closed form. Only the position is measured, with covariance ``meas_cov`` (paper:
5e-3 I). A static obstacle is the same filter with zero acceleration noise and a velocity known
to be zero (:meth:`ObstacleTracker.static`).
"""

from __future__ import annotations

import numpy as np

from ..exceptions import InputError
from ..validation import as_covariance, as_vector

__all__ = ["ObstacleTracker", "constant_velocity_model"]


def constant_velocity_model(dim: int, tau: float, accel_psd) -> tuple[np.ndarray, np.ndarray]:
    """Transition ``F`` (2d, 2d) and process noise ``Q`` (2d, 2d) over ``tau`` [s].

    ``accel_psd`` is the white-acceleration intensity [m²/s³]: a scalar, (d,) or (d, d).
    """
    Qa = as_covariance("accel_psd", accel_psd, dim)
    eye = np.eye(dim)
    F = np.block([[eye, tau * eye], [np.zeros((dim, dim)), eye]])
    Q = np.kron(np.array([[tau**3 / 3.0, tau**2 / 2.0], [tau**2 / 2.0, tau]]), Qa)
    return F, Q


def _check_dt(name, dt):
    try:
        dt = float(dt)
    except (TypeError, ValueError):
        raise InputError(name, "a non-negative time [s]", repr(dt)) from None
    if not (dt >= 0 and np.isfinite(dt)):
        raise InputError(name, "a non-negative time [s]", repr(dt))
    return dt


class ObstacleTracker:
    """Linear Kalman filter of one obstacle's position and velocity.

    Parameters
    ----------
    dim : 2 or 3, the dimension of the position.
    meas_cov : (d, d) position-measurement covariance [m²] (scalar or diagonal accepted).
    accel_psd : white-acceleration intensity [m²/s³] (scalar, (d,) or (d, d)); 0 = no motion
        noise.
    x0_pos : (d,) initial position [m] (default the origin).
    P0 : (2d, 2d) initial covariance of ``[position, velocity]`` (scalar / diagonal accepted);
        default ``blockdiag(meas_cov, v0_var I)``.
    v0 : (d,) initial velocity [m/s] (default zero).
    v0_var : initial velocity variance [m²/s²] used by the default ``P0``.
    t0 : initial time [s].
    """

    def __init__(self, dim: int = 3, meas_cov=5e-3, accel_psd=1.0, x0_pos=None, P0=None,
                 v0=None, v0_var: float = 1.0, t0: float = 0.0):
        if dim not in (2, 3):
            raise InputError("dim", "2 or 3", repr(dim))
        self.dim = d = int(dim)
        self.R = as_covariance("meas_cov", meas_cov, d)
        self.accel_psd = as_covariance("accel_psd", accel_psd, d)
        pos = np.zeros(d) if x0_pos is None else as_vector("x0_pos", x0_pos, d)
        vel = np.zeros(d) if v0 is None else as_vector("v0", v0, d)
        self._m = np.concatenate([pos, vel])
        if P0 is None:
            v0_var = float(v0_var)
            if not (v0_var >= 0 and np.isfinite(v0_var)):
                raise InputError("v0_var", "a non-negative variance [m²/s²]", repr(v0_var))
            P0 = np.block([[self.R, np.zeros((d, d))], [np.zeros((d, d)), v0_var * np.eye(d)]])
        self._P = as_covariance("P0", P0, 2 * d)
        self._H = np.hstack([np.eye(d), np.zeros((d, d))])
        self.t = float(t0)
        self.innovation = None  # (d,) last z - H m
        self.innovation_cov = None  # (d, d) its covariance

    @classmethod
    def static(cls, x0_pos, meas_cov=5e-3, P0_pos=None, dim: int | None = None,
               t0: float = 0.0) -> ObstacleTracker:
        """A tracker of a static obstacle: zero acceleration noise and zero, known velocity.

        ``P0_pos`` (d, d) is the initial position covariance (default ``meas_cov``).
        """
        x0 = np.asarray(x0_pos, dtype=float)
        d = int(x0.size) if dim is None else dim
        tr = cls(d, meas_cov, 0.0, x0_pos=x0_pos, v0_var=0.0, t0=t0)
        if P0_pos is not None:
            tr._P[:d, :d] = as_covariance("P0_pos", P0_pos, d)
        return tr

    # -- estimate --------------------------------------------------------------------------
    @property
    def mean(self) -> np.ndarray:
        """(2d,) ``[position, velocity]`` mean [m, m/s] (a copy)."""
        return self._m.copy()

    @property
    def cov(self) -> np.ndarray:
        """(2d, 2d) covariance of :attr:`mean` (a copy)."""
        return self._P.copy()

    @property
    def position(self) -> np.ndarray:
        """(d,) position mean [m]."""
        return self._m[:self.dim].copy()

    @property
    def position_cov(self) -> np.ndarray:
        """(d, d) position covariance [m²]."""
        return self._P[:self.dim, :self.dim].copy()

    # -- filter ----------------------------------------------------------------------------
    def predict(self, dt: float) -> None:
        """Propagate the estimate ``dt`` [s] ahead with the constant-velocity model."""
        dt = _check_dt("dt", dt)
        F, Q = constant_velocity_model(self.dim, dt, self.accel_psd)
        self._m = F @ self._m
        P = F @ self._P @ F.T + Q
        self._P = 0.5 * (P + P.T)
        self.t += dt

    def update(self, z) -> None:
        """Correct with a position measurement ``z`` (d,) [m] (Joseph form)."""
        z = as_vector("z", z, self.dim)
        d, H = self.dim, self._H
        nu = z - self._m[:d]
        S = self._P[:d, :d] + self.R
        PHt = self._P[:, :d]
        try:
            K = np.linalg.solve(S, PHt.T).T
        except np.linalg.LinAlgError:
            K = PHt @ np.linalg.pinv(S)
        self._m = self._m + K @ nu
        A = np.eye(2 * d) - K @ H
        P = A @ self._P @ A.T + K @ self.R @ K.T
        self._P = 0.5 * (P + P.T)
        self.innovation, self.innovation_cov = nu, S

    def step(self, dt: float, z=None) -> None:
        """:meth:`predict` by ``dt`` [s], then :meth:`update` with ``z`` (d,) if given."""
        self.predict(dt)
        if z is not None:
            self.update(z)

    def predict_horizon(self, N: int, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """Predicted position means and covariances at the knots ``t + k dt``, k = 0..N.

        Parameters
        ----------
        N : number of horizon steps.
        dt : knot spacing [s].

        Returns
        -------
        centres : (N+1, d) predicted positions [m] (row 0 is the current estimate).
        covs : (N+1, d, d) position covariances [m²]:
            ``[F(τ) P F(τ)ᵀ + Q(τ)]_pos`` with ``τ = k dt``.
        """
        if isinstance(N, bool) or not isinstance(N, (int, np.integer)) or N < 0:
            raise InputError("N", "a non-negative integer", repr(N))
        dt = _check_dt("dt", dt)
        d, P = self.dim, self._P
        tau = dt * np.arange(N + 1)
        centres = self._m[:d] + tau[:, None] * self._m[d:]
        Ppp, Ppv, Pvv = P[:d, :d], P[:d, d:], P[d:, d:]
        t = tau[:, None, None]
        covs = (Ppp + t * (Ppv + Ppv.T) + t**2 * Pvv + (t**3 / 3.0) * self.accel_psd)
        return centres, 0.5 * (covs + covs.transpose(0, 2, 1))

    def __repr__(self):
        return (f"ObstacleTracker(dim={self.dim}, position={np.round(self.position, 4)}, "
                f"t={self.t:.3f})")
