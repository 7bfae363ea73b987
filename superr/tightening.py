"""Chance-constraint back-offs (eq. 25 and 27) as free functions.

A row ``g(x) ≤ 0`` with ``x ~ N(x̄, Σ)`` holds with probability ``≥ 1 − δ`` when

.. math::  g(\\bar x) + \\mathrm{erf}^{-1}(1 - 2\\delta)\\sqrt{2\\, G \\Sigma G^T} \\le 0

i.e. the back-off is ``Φ⁻¹(1 − δ) · σ_g``. ``δ = 0.5`` gives back-off 0 (deterministic).

With the compiled kernels active (:mod:`superr.kernels`), :func:`constraint_back_offs`
accumulates each constraint's row variances in one numba call per covariance, reading the
knots' covariances in place; :func:`row_variance` is the reference.
"""

from __future__ import annotations

import functools

import numpy as np
from scipy.special import erfinv

from .kernels import as_c as _c
from .kernels import fast
from .validation import check_delta


def chance_factor(delta: float) -> float:
    """``erf⁻¹(1 − 2δ) √2`` (= Φ⁻¹(1 − δ)); 0 at δ = 0.5, increasing as δ → 0."""
    d = check_delta("delta", delta)
    return _factor(d)


@functools.lru_cache(maxsize=64)
def _factor(d: float) -> float:
    return float(erfinv(1.0 - 2.0 * d) * np.sqrt(2.0))


_FACTORS: dict = {}  # δ (a float already checked) -> chance_factor(δ), the hot path's table


def _known_factor(delta) -> float:
    """:func:`chance_factor` through a plain dict for the δs seen before (checked once)."""
    f = _FACTORS.get(delta) if type(delta) is float else None
    if f is None:
        f = chance_factor(delta)
        if type(delta) is float:
            if len(_FACTORS) > 256:
                _FACTORS.clear()
            _FACTORS[delta] = f
    return f


def row_variance(G: np.ndarray, S: np.ndarray) -> np.ndarray:
    """Variance of each row of ``G δ`` for stacked ``G`` (K, m, n) and ``S`` (K, n, n): (K, m)."""
    return np.sum(np.matmul(G, S) * G, axis=-1)


def back_off(G: np.ndarray, S: np.ndarray, delta: float) -> np.ndarray:
    """Back-off of one row ``a`` (n,) or rows ``A`` (m, n) under covariance ``S`` (eq. 25)."""
    A = np.atleast_2d(G)
    var = np.einsum("mi,ij,mj->m", A, S, A)
    return chance_factor(delta) * np.sqrt(np.maximum(var, 0.0))


def constraint_back_offs(cons_values, knots, constraints, Sx, Su, Se, delta: float):
    """Back-off arrays (K_c, m_c), one per constraint, from the summed covariances.

    ``cons_values`` are the :class:`~superr.constraints.ConstraintValues` at each
    constraint's ``knots``; ``Sx`` (N+1, ndx, ndx), ``Su`` (N, nu, nu), ``Se`` maps a
    constraint to its exogenous covariance (N+1, ne, ne). A constraint's own ``delta``
    overrides the default ``delta``.
    """
    nb = fast()
    if nb is not None:
        out = _compiled_back_offs(nb, cons_values, knots, constraints, Sx, Su, Se, delta)
        if out is not None:
            return out
    out = []
    for cv, ks, c in zip(cons_values, knots, constraints, strict=False):
        d = c.delta if c.delta is not None else delta
        if d >= 0.5:
            out.append(np.zeros_like(cv.g))
            continue
        var = row_variance(cv.Gx, Sx[ks]) if Sx is not None else np.zeros_like(cv.g)
        if cv.Gu is not None and Su is not None:
            var = var + row_variance(cv.Gu, Su[ks])
        if cv.Ge is not None and c in Se:
            var = var + row_variance(cv.Ge, Se[c][ks])
        out.append(chance_factor(d) * np.sqrt(np.maximum(var, 0.0)))
    return out


_NONE3 = np.zeros((0, 0, 0))


def _fits(G, S, ks, g) -> bool:
    if not (type(G) is np.ndarray and type(S) is np.ndarray):
        return False
    gs, ss = G.shape, S.shape
    return (len(gs) == 3 and gs[:2] == g.shape and len(ss) == 3 and ss[1] == ss[2] == gs[2]
            and len(ks) == gs[0])


def _zero_rows(G) -> bool:
    """A constant all-zero Jacobian broadcast over the knots (no variance to add)."""
    return G.strides[0] == 0 and not G[0].any() if len(G) else True


def _int_knots(ks) -> np.ndarray:
    """``ks`` as an int64 array (the problem's knots already are: no conversion)."""
    if type(ks) is np.ndarray and ks.dtype == np.int64:
        return ks
    return np.asarray(ks, dtype=np.int64)


def _compiled_back_offs(nb, cons_values, knots, constraints, Sx, Su, Se, delta):
    """:func:`constraint_back_offs` through :func:`superr.kernels.linalg.back_off`, or None
    when a shape does not fit (then NumPy runs, and raises)."""
    out = []
    Sx_c = _NONE3 if Sx is None else _c(Sx)
    Su_c = _NONE3 if Su is None else _c(Su)
    factor = None  # the solve's δ, checked on first use
    for cv, ks, c in zip(cons_values, knots, constraints, strict=False):
        g = cv.g
        if type(g) is not np.ndarray:
            return None
        use_x = Sx is not None
        if use_x and not _fits(cv.Gx, Sx, ks, g):
            return None
        use_u = cv.Gu is not None and Su is not None
        if use_u and not _fits(cv.Gu, Su, ks, g):
            return None
        use_e = cv.Ge is not None and c in Se
        if use_e and not _fits(cv.Ge, Se[c], ks, g):
            return None
        if c.delta is not None:
            if c.delta >= 0.5:
                out.append(np.zeros_like(g))
                continue
            f = _known_factor(c.delta)
        else:
            if factor is None:
                factor = _known_factor(delta)
            if factor == 0.0:  # δ = 0.5
                out.append(np.zeros_like(g))
                continue
            f = factor
        use_x = use_x and not _zero_rows(cv.Gx)
        beta = np.empty(g.shape)
        nb.back_off(_c(cv.Gx) if use_x else _NONE3, Sx_c if use_x else _NONE3,
                    _c(cv.Gu) if use_u else _NONE3, Su_c if use_u else _NONE3,
                    _c(cv.Ge) if use_e else _NONE3, _c(Se[c]) if use_e else _NONE3,
                    _int_knots(ks), f, beta)
        out.append(beta)
    return out
