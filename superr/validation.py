"""Validation helpers for the public boundary.

Shapes are checked once, where user data enters superr (Crocoddyl's habit), with messages
like ``x0: expected shape (13,), got (12,)``. Hot loops inside superr trust their inputs.
"""

from __future__ import annotations

import numpy as np

from .exceptions import CovarianceError, InputError, ShapeError

__all__ = [
    "as_vector",
    "as_matrix",
    "as_covariance",
    "check_delta",
]


_all = np.logical_and.reduce


def _finite(name: str, a: np.ndarray) -> np.ndarray:
    if not _all(np.isfinite(a), axis=None):  # np.all's dispatch costs twice the test
        raise InputError(name, "finite values", "NaN or inf")
    return a


def as_vector(name: str, value, size: int | None = None) -> np.ndarray:
    """Return ``value`` as a finite float vector, optionally of length ``size``."""
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise InputError(name, "a numeric vector", type(value).__name__) from None
    if a.ndim == 0 and size == 1:
        a = a.reshape(1)
    if a.ndim != 1 or (size is not None and a.shape[0] != size):
        exp = f"shape ({size},)" if size is not None else "a 1-D array"
        raise ShapeError(name, exp, str(a.shape))
    return _finite(name, a)


def as_matrix(name: str, value, shape: tuple[int, ...]) -> np.ndarray:
    """Return ``value`` as a finite float array of exactly ``shape``."""
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise InputError(name, "a numeric array", type(value).__name__) from None
    if a.shape != tuple(shape):
        raise ShapeError(name, f"shape {tuple(shape)}", str(a.shape))
    return _finite(name, a)


def as_covariance(name: str, value, n: int, *, tol: float = 1e-10) -> np.ndarray:
    """Return a symmetric PSD ``n x n`` covariance.

    A scalar ``s`` means ``s * I`` and a vector means ``diag(v)``, as robotics configs often
    write them. The matrix must be symmetric (to 1e-9 relative) and PSD (eigenvalues above
    ``-tol * max(1, ||S||)``); it is returned exactly symmetrised.
    """
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise InputError(name, f"a covariance: ({n}, {n}), ({n},) or a scalar",
                         type(value).__name__) from None
    if a.ndim == 0:
        a = float(a) * np.eye(n)
    elif a.ndim == 1:
        if a.shape[0] != n:
            raise ShapeError(name, f"shape ({n}, {n}) or ({n},) or a scalar", str(a.shape))
        a = np.diag(a)
    if a.shape != (n, n):
        raise ShapeError(name, f"shape ({n}, {n}) or ({n},) or a scalar", str(a.shape))
    _finite(name, a)
    if not n:
        return a
    absa = np.abs(a)
    scale = max(1.0, float(absa.max()))
    if np.any(np.abs(a - a.T) > 1e-12 * scale + 1e-9 * absa.T):  # np.allclose, without overhead
        raise CovarianceError(name, "a symmetric matrix", "an asymmetric one")
    a = 0.5 * (a + a.T)
    try:  # λ_min(a) > -tol·scale  ⇔  a + tol·scale·I is positive definite (a cheap test)
        np.linalg.cholesky(a + (tol * scale) * np.eye(n))
    except np.linalg.LinAlgError:
        lam = float(np.linalg.eigvalsh(a)[0])  # decide exactly, and say by how much
        if lam < -tol * scale:
            raise CovarianceError(
                name, "a positive semi-definite matrix", f"smallest eigenvalue {lam:.3g}"
            ) from None
    return a


def check_delta(name: str, delta) -> float:
    """Risk level: a float in (0, 0.5]; 0.5 means no back-off (the deterministic problem)."""
    try:
        d = float(delta)
    except (TypeError, ValueError):
        raise InputError(name, "a float in (0, 0.5]", repr(delta)) from None
    if not (0.0 < d <= 0.5) or not np.isfinite(d):
        raise InputError(name, "a float in (0, 0.5]", repr(delta))
    return d
