"""Chance-constraint back-offs (eq. 25 and 27) as free functions.

A row ``g(x) ≤ 0`` with ``x ~ N(x̄, Σ)`` holds with probability ``≥ 1 − δ`` when

.. math::  g(\\bar x) + \\mathrm{erf}^{-1}(1 - 2\\delta)\\sqrt{2\\, G \\Sigma G^T} \\le 0

i.e. the back-off is ``Φ⁻¹(1 − δ) · σ_g``. ``δ = 0.5`` gives back-off 0 (deterministic).

With the compiled kernels active (:mod:`superr.kernels`), :func:`constraint_back_offs`
accumulates each constraint's row variances in one numba call per covariance, reading the
knots' covariances in place; :func:`row_variance` is the reference.

δ is one float for every row (the paper's per-row risk), a constraint's own ``delta``, or
a risk allocation (:mod:`superr.risk`): one entry per constraint, a float or an array of
δ per knot and row. Since the back-off is closed-form in δ, an allocation changes only
the factors: :func:`row_deviations` gives every row's σ, :func:`allocated_back_offs`
multiplies it by ``Φ⁻¹(1 − δ)`` row by row.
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


def chance_factors(delta) -> np.ndarray:
    """:func:`chance_factor` of an array of δ in [0, 0.5] (δ = 0 gives ``inf``), unchecked."""
    d = np.asarray(delta, dtype=float)
    return erfinv(1.0 - 2.0 * d) * np.sqrt(2.0)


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
    overrides the default ``delta``. ``delta`` may also be a per-row allocation (a sequence
    with one entry per constraint, see :func:`allocated_back_offs`).
    """
    if type(delta) is not float and not np.isscalar(delta):  # an allocation (superr.risk)
        return allocated_back_offs(cons_values, knots, constraints, Sx, Su, Se, delta)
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


def row_deviations(cons_values, knots, constraints, Sx, Su, Se) -> list:
    """Standard deviation σ of every constraint row (K_c, m_c) under the summed covariances
    (the back-off at factor 1, whatever the δ), one array per constraint."""
    nb = fast()
    if nb is not None:
        out = _compiled_back_offs(nb, cons_values, knots, constraints, Sx, Su, Se, 0.5,
                                  unit=True)
        if out is not None:
            return out
    out = []
    for cv, ks, c in zip(cons_values, knots, constraints, strict=False):
        var = row_variance(cv.Gx, Sx[ks]) if Sx is not None else np.zeros_like(cv.g)
        if cv.Gu is not None and Su is not None:
            var = var + row_variance(cv.Gu, Su[ks])
        if cv.Ge is not None and c in Se:
            var = var + row_variance(cv.Ge, Se[c][ks])
        out.append(np.sqrt(np.maximum(var, 0.0)))
    return out


def allocated_back_offs(cons_values, knots, constraints, Sx, Su, Se, deltas) -> list:
    """Back-offs ``Φ⁻¹(1 − δ) σ`` with a δ per constraint (``deltas``: one float or
    (K_c, m_c) array per constraint, values in [0, 0.5]; δ = 0 on a row without variance
    gives back-off 0, on a row with variance an infinite back-off)."""
    deltas = getattr(deltas, "deltas", deltas)
    if len(deltas) != len(constraints):
        raise ValueError(f"delta: one entry per constraint ({len(constraints)}), "
                         f"got {len(deltas)}")
    sigmas = row_deviations(cons_values, knots, constraints, Sx, Su, Se)
    out = []
    for s, d in zip(sigmas, deltas, strict=True):
        f = chance_factors(d)
        out.append(np.where(s > 0.0, f * s, 0.0) if np.any(f == np.inf) else f * s)
    return out


_NONE3 = np.zeros((0, 0, 0))
_I8 = np.dtype(np.int64)

#: id -> (array, all zero): constant Jacobians a constraint broadcasts from read-only data
_ZERO: dict = {}


def _fits(G, S, ks, gs) -> bool:
    """``G`` (K, m, n) over ``g``'s (K, m) and ``S`` (·, n, n), ``ks`` K knots."""
    if not (type(G) is np.ndarray and type(S) is np.ndarray):
        return False
    s = G.shape
    return (len(s) == 3 and s[0] == gs[0] and s[1] == gs[1] and S.shape[1:] == (s[2], s[2])
            and len(ks) == s[0] and S.ndim == 3)


def _zero_rows(G) -> bool:
    """A constant all-zero Jacobian broadcast over the knots (no variance to add). A
    broadcast view of a read-only block is checked once (its values cannot change)."""
    if not len(G):
        return True
    if G.strides[0] != 0:
        return False
    kept = _ZERO.get(id(G))
    if kept is not None and kept[0] is G:
        return kept[1]
    zero = not G[0].any()
    base = G.base
    if type(base) is np.ndarray and not base.flags.writeable and not G.flags.writeable:
        if len(_ZERO) > 256:
            _ZERO.clear()
        _ZERO[id(G)] = (G, zero)  # the reference keeps the id from being reused
    return zero


def _square_stack(S) -> int:
    """``n`` of a stack of square matrices (K, n, n), or -1 (then NumPy runs, and raises)."""
    if type(S) is not np.ndarray or S.ndim != 3 or S.shape[1] != S.shape[2]:
        return -1
    return S.shape[1]


def _compiled_back_offs(nb, cons_values, knots, constraints, Sx, Su, Se, delta, unit=False):
    """:func:`constraint_back_offs` through its compiled twin (one call per constraint:
    :func:`superr.kernels.tightening.constraint_back_offs`), or None when a shape does not
    fit (then NumPy runs, and raises); ``unit``: factor 1 on every constraint (the rows' σ,
    :func:`row_deviations`)."""
    out = []
    nx = nu = 0
    if Sx is not None:
        nx = _square_stack(Sx)
        if nx < 0:
            return None
        Sx_c = _c(Sx)
    if Su is not None:
        nu = _square_stack(Su)
        if nu < 0:
            return None
        Su_c = _c(Su)
    factor = None  # the solve's δ, checked on first use
    for cv, ks, c in zip(cons_values, knots, constraints, strict=False):
        g = cv.g
        if type(g) is not np.ndarray or g.ndim != 2 or len(ks) != g.shape[0]:
            return None
        K, m = g.shape
        Gx, Gu, Ge = cv.Gx, cv.Gu, cv.Ge
        use_x = Sx is not None
        if use_x and not (type(Gx) is np.ndarray and Gx.shape == (K, m, nx)):
            return None
        use_u = Gu is not None and Su is not None
        if use_u and not (type(Gu) is np.ndarray and Gu.shape == (K, m, nu)):
            return None
        use_e = Ge is not None and c in Se
        if use_e and not _fits(Ge, Se[c], ks, g.shape):
            return None
        d = c.delta
        if unit:
            f = 1.0
        elif d is not None:
            if d >= 0.5:
                out.append(np.zeros((K, m)))
                continue
            f = _known_factor(d)
        else:
            if factor is None:
                factor = _known_factor(delta)
            if factor == 0.0:  # δ = 0.5
                out.append(np.zeros((K, m)))
                continue
            f = factor
        if use_x and Gx.strides[0] == 0 and _zero_rows(Gx):  # (a broadcast: maybe zeros)
            use_x = False
        beta = np.empty((K, m))
        nb.constraint_back_offs(_c(Gx) if use_x else _NONE3, Sx_c if use_x else _NONE3,
                    _c(Gu) if use_u else _NONE3, Su_c if use_u else _NONE3,
                    _c(Ge) if use_e else _NONE3, _c(Se[c]) if use_e else _NONE3,
                    ks if type(ks) is np.ndarray and ks.dtype is _I8 else
                    np.asarray(ks, dtype=np.int64), f, beta)
        out.append(beta)
    return out
