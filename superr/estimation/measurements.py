"""Measurement models for :class:`~superr.estimation.UnscentedKalmanFilter`.

A measurement is ``z = h(x) ⊕ v`` with ``v ~ N(0, R)`` in the measurement's tangent space of
dimension ``dim``; ``z`` itself has ``nz`` entries (``nz > dim`` when it holds a quaternion).
Each model supplies ``h`` / ``h_batch``, ``residual(z, ẑ) = z ⊖ ẑ`` (tangent at ``ẑ``) and
``integrate(z, dz) = z ⊕ dz``. Quaternions are ``(w, x, y, z)`` and rotation tangents are
body-frame (right) perturbations, ``q ⊕ δθ = q ⊗ exp(δθ)``, as in the quadrotor state.
"""

from __future__ import annotations

import numpy as np

from ..actions.state import StateAbstract, StateVector
from ..exceptions import InputError
from ..validation import as_covariance, as_vector

__all__ = [
    "MeasurementModel",
    "FullStateMeasurement",
    "PoseMeasurement",
    "PositionMeasurement",
    "sample_measurement",
    "quat_mul",
    "quat_exp",
    "quat_log",
]


# quaternion helpers shared with the rigid-body state (w, x, y, z), batch axes first
from ..actions.rigid import quat_exp, quat_log, quat_mul  # noqa: E402


def _conj(q):
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def _psd_sqrt(R):
    w, V = np.linalg.eigh(R)
    return V * np.sqrt(np.clip(w, 0.0, None))


class MeasurementModel:
    """Base class: ``nz`` raw entries, ``dim``-dimensional tangent, noise covariance ``R``.

    Subclasses implement :meth:`h_batch`; the Euclidean defaults of :meth:`residual_batch`
    and :meth:`integrate` are ``z - ẑ`` and ``z + dz``. Set ``euclidean = False`` when ⊕ is
    not ``+`` (the UKF then iterates the measurement mean).
    """

    euclidean = True

    def __init__(self, nz: int, dim: int, R):
        self.nz, self.dim = int(nz), int(dim)
        self.R = as_covariance("R", R, self.dim)
        self._L = _psd_sqrt(self.R)

    def check_state(self, state: StateAbstract) -> None:
        """Raise :class:`~superr.InputError` if this model cannot measure ``state``."""

    def h(self, x: np.ndarray) -> np.ndarray:
        """Noise-free measurement (nz,) of the state ``x`` (nx,)."""
        return self.h_batch(np.asarray(x, dtype=float)[None])[0]

    def h_batch(self, xs: np.ndarray) -> np.ndarray:
        """Rows ``h(x)`` (n, nz) of the states ``xs`` (n, nx)."""
        raise NotImplementedError

    def residual(self, z: np.ndarray, zhat: np.ndarray) -> np.ndarray:
        """``z ⊖ ẑ`` (dim,): the tangent vector at ``ẑ`` that reaches ``z``."""
        return self.residual_batch(np.asarray(z)[None], np.asarray(zhat)[None])[0]

    def residual_batch(self, zs: np.ndarray, zhats: np.ndarray) -> np.ndarray:
        """Row-wise ``z ⊖ ẑ`` (n, dim); either argument may be a single (nz,) row."""
        return zs - zhats

    def integrate(self, z: np.ndarray, dz: np.ndarray) -> np.ndarray:
        """``z ⊕ dz`` (nz,)."""
        return z + dz

    def __repr__(self):
        return f"{type(self).__name__}(nz={self.nz}, dim={self.dim})"


class FullStateMeasurement(MeasurementModel):
    """The whole state is measured: ``z = x ⊕ v`` (nx,), ``v ~ N(0, R)``, R (ndx, ndx)."""

    def __init__(self, state: StateAbstract, R):
        if not isinstance(state, StateAbstract):
            raise InputError("state", "a StateAbstract", type(state).__name__)
        self.state = state
        self.euclidean = isinstance(state, StateVector)
        super().__init__(state.nx, state.ndx, R)

    def check_state(self, state):
        """Raise :class:`~superr.InputError` unless ``state`` has the measured nx and ndx."""
        if state.nx != self.state.nx or state.ndx != self.state.ndx:
            raise InputError("measurement", f"a model of a state with nx={self.state.nx}",
                             f"nx={state.nx}")

    def h_batch(self, xs):
        """The states themselves: ``xs`` (n, nx)."""
        return xs

    def residual_batch(self, zs, zhats):
        """Row-wise ``z ⊖ ẑ`` (n, ndx) on the state manifold; either may be one (nx,) row."""
        zs, zhats = np.atleast_2d(zs), np.atleast_2d(zhats)
        n = max(len(zs), len(zhats))
        return self.state.difference_batch(np.broadcast_to(zhats, (n, self.nz)),
                                           np.broadcast_to(zs, (n, self.nz)))

    def integrate(self, z, dz):
        """``z ⊕ dz`` (nx,) on the state manifold."""
        return self.state.integrate(z, dz)


class PositionMeasurement(MeasurementModel):
    """A Euclidean subset of the state: ``z = x[indices] + v``, R (len(indices),)²."""

    def __init__(self, indices, R):
        self.indices = np.asarray(indices, dtype=int).ravel()
        if self.indices.size == 0 or np.any(self.indices < 0):
            raise InputError("indices", "non-empty, non-negative state indices",
                             repr(indices))
        super().__init__(len(self.indices), len(self.indices), R)

    def check_state(self, state):
        """Raise :class:`~superr.InputError` if an index is not below ``state.nx``."""
        if self.indices.max() >= state.nx:
            raise InputError("measurement", f"indices below nx={state.nx}",
                             repr(self.indices.tolist()))

    def h_batch(self, xs):
        """The measured entries ``xs[:, indices]`` (n, len(indices))."""
        return xs[:, self.indices]


class PoseMeasurement(MeasurementModel):
    """Position and attitude of a ``[c, v, q, ω]`` state (the quadrotor's, nx = 13).

    ``z = [c (3) m, q (4) (w, x, y, z)]``; residual ``[Δc (3) m, log(q̂⁻¹ ⊗ q) (3) rad]``;
    ``R`` is 6 x 6 (position block first). ``c_index`` / ``q_index`` locate ``c`` and ``q``.
    """

    euclidean = False

    def __init__(self, R, c_index: int = 0, q_index: int = 6):
        self.c_index, self.q_index = int(c_index), int(q_index)
        self._cols = np.r_[self.c_index:self.c_index + 3, self.q_index:self.q_index + 4]
        super().__init__(7, 6, R)

    def check_state(self, state):
        """Raise :class:`~superr.InputError` if ``state`` is too short to hold ``c`` and ``q``."""
        if state.nx < max(self.c_index + 3, self.q_index + 4):
            raise InputError("measurement", "a state holding c and q (nx >= 10)",
                             f"nx={state.nx}")

    def h_batch(self, xs):
        """Rows ``[c (3) m, q (4)]`` (n, 7) of the states ``xs`` (n, nx)."""
        return xs[:, self._cols]

    def residual_batch(self, zs, zhats):
        """Rows ``[Δc (3) m, log(q̂⁻¹ ⊗ q) (3) rad]`` (n, 6); either may be one (7,) row."""
        zs, zhats = np.atleast_2d(zs), np.atleast_2d(zhats)
        dq = quat_mul(_conj(zhats[:, 3:]), zs[:, 3:])
        dc = zs[:, :3] - zhats[:, :3]
        return np.concatenate([np.broadcast_to(dc, dq.shape[:-1] + (3,)), quat_log(dq)], -1)

    def integrate(self, z, dz):
        """``z ⊕ dz`` (7,): ``c + Δc`` and ``q ⊗ exp(δθ)``, renormalised."""
        q = quat_mul(z[3:], quat_exp(dz[3:]))
        return np.concatenate([z[:3] + dz[:3], q / np.linalg.norm(q)])


def sample_measurement(meas: MeasurementModel, x, rng: np.random.Generator) -> np.ndarray:
    """A noisy measurement ``h(x) ⊕ v``, ``v ~ N(0, meas.R)`` drawn from ``rng``.

    Parameters
    ----------
    meas : the measurement model.
    x : (nx,) true state.
    rng : the random generator (``np.random.default_rng(seed)``).

    Returns
    -------
    z : (meas.nz,) measurement.
    """
    if not isinstance(meas, MeasurementModel):
        raise InputError("meas", "a MeasurementModel", type(meas).__name__)
    if not isinstance(rng, np.random.Generator):
        raise InputError("rng", "a numpy.random.Generator", type(rng).__name__)
    x = as_vector("x", x)
    return meas.integrate(meas.h(x), meas._L @ rng.standard_normal(meas.dim))
