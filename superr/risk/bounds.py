"""Union bounds for the joint risk of a plan: Boole's and Hunter's (Hunter–Worsley).

A plan's rows are events ``A_i = {z_i > t_i}`` of a jointly Gaussian vector of
standardised row errors ``z`` (correlation ``ρ_ij``) at thresholds ``t_i = Φ⁻¹(1 − δ_i)``
(a row tightened at δ_i holds its margin ``≥ t_i σ_i``, and a larger margin only makes the
event smaller, so a bound at the thresholds bounds the plan). Two bounds on
``P(∪ A_i)``:

- **Boole**: ``Σ P(A_i) = Σ δ_i``, exact for disjoint events, pessimistic by up to a factor
  of the number of rows when the events are nearly one (the violations at neighbouring
  knots driven by one parameter draw).
- **Hunter** (Hunter 1976, Worsley 1982): for any spanning tree T of the events,
  ``P(∪ A_i) ≤ Σ P(A_i) − Σ_{(i,j) ∈ T} P(A_i ∩ A_j)``; the best tree is the maximum
  spanning tree of the pairwise intersections (:func:`max_spanning_tree`). Each pair is a
  bivariate normal orthant, computed in closed form through Owen's T (:func:`orthant`).
  Any lower bound of an intersection keeps it valid: a pair whose correlation is not
  known enters with the least correlation its variances allow, a pair left out with 0;
  with every pair left out it is Boole's bound. It is never above Boole's.

Rounding is kept on the safe side: correlations are shifted down by 1e-9 and the
intersections by a relative 1e-9 (a smaller intersection is a larger bound).
"""

from __future__ import annotations

import numpy as np
from scipy.special import ndtr, ndtri, owens_t

BOUNDS = ("hunter", "boole")
_RHO_SHIFT = 1e-9  # correlations and intersections are rounded down by this much


def thresholds(delta) -> np.ndarray:
    """``t = Φ⁻¹(1 − δ)`` of row risks δ in (0, 0.5] (the standardised back-off)."""
    return -ndtri(np.asarray(delta, dtype=float))


def orthant(h, k, rho) -> np.ndarray:
    """``P(Z_1 > h, Z_2 > k)`` of standard normals with correlation ``rho`` (broadcast).

    Owen's formula, ``Φ_2(x, y; ρ) = ½Φ(x) + ½Φ(y) − T(x, a_x) − T(y, a_y)`` with
    ``a_x = (y − ρx) / (x √(1 − ρ²))`` at ``x = −h``, ``y = −k``; thresholds below 1e-12
    are raised to it and ``ρ`` is lowered by 1e-9 (both only lower the probability), and
    ``ρ ≤ −1 + 1e-9`` gives 0. The result is at most ``min(P(Z_1 > h), P(Z_2 > k))``.
    """
    h, k, rho = np.broadcast_arrays(*(np.asarray(a, dtype=float) for a in (h, k, rho)))
    x, y = -np.maximum(h, 1e-12), -np.maximum(k, 1e-12)
    r = np.minimum(rho - _RHO_SHIFT, 1.0 - _RHO_SHIFT)
    out = np.zeros(r.shape)
    ok = r > -1.0 + _RHO_SHIFT
    if np.any(ok):
        xo, yo, ro = x[ok], y[ok], r[ok]
        s = np.sqrt((1.0 - ro) * (1.0 + ro))
        p = (0.5 * (ndtr(xo) + ndtr(yo)) - owens_t(xo, (yo - ro * xo) / (xo * s))
             - owens_t(yo, (xo - ro * yo) / (yo * s)))
        out[ok] = np.minimum(np.maximum(p * (1.0 - _RHO_SHIFT) - 1e-15, 0.0),
                             np.minimum(ndtr(xo), ndtr(yo)))
    return out


def max_spanning_tree(W: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Edges ``(i, j)`` of a maximum spanning tree (forest) of the symmetric non-negative
    weights ``W`` (n, n) (Prim's algorithm, deterministic: the first of equal weights);
    edges of weight 0 are left out (they add nothing to Hunter's bound)."""
    n = len(W)
    if n < 2:
        return np.zeros(0, int), np.zeros(0, int)
    inside = np.zeros(n, bool)
    inside[0] = True
    best, parent = W[0].astype(float).copy(), np.zeros(n, int)
    best[0] = -np.inf
    ii, jj = [], []
    for _ in range(n - 1):
        j = int(np.argmax(np.where(inside, -np.inf, best)))
        if best[j] > 0.0:
            ii.append(parent[j])
            jj.append(j)
        inside[j] = True
        better = ~inside & (W[j] > best)
        best[better], parent[better] = W[j][better], j
    return np.asarray(ii, int), np.asarray(jj, int)


def pair_intersections(t: np.ndarray, rho: np.ndarray, pairs=None) -> np.ndarray:
    """``P(A_i ∩ A_j)`` (n, n) for thresholds ``t`` (n,) and correlations ``rho`` (n, n)
    (zero diagonal); ``pairs``: bool (n, n) mask of the pairs to compute (others 0)."""
    n = len(t)
    i, j = np.triu_indices(n, 1)
    if pairs is not None:
        keep = pairs[i, j]
        i, j = i[keep], j[keep]
    P = np.zeros((n, n))
    if len(i):
        P[i, j] = P[j, i] = orthant(t[i], t[j], rho[i, j])
    return P


def hunter_tree(t: np.ndarray, rho: np.ndarray, pairs=None):
    """The maximum spanning tree of the intersections at thresholds ``t``: ``(i, j)``."""
    return max_spanning_tree(pair_intersections(t, rho, pairs))


def tree_bound(p: np.ndarray, t: np.ndarray, rho: np.ndarray, tree) -> float:
    """Hunter's bound ``Σ p_i − Σ_{(i,j) ∈ tree} P(A_i ∩ A_j)`` for the events' own
    probabilities ``p`` and thresholds ``t`` (n,) and a fixed ``tree``."""
    i, j = tree
    return float(np.sum(p) - np.sum(orthant(t[i], t[j], rho[i, j])))


def hunter_bound(t: np.ndarray, rho: np.ndarray, p=None, pairs=None) -> float:
    """Hunter's bound over the maximum spanning tree at thresholds ``t`` (``p``: the
    events' probabilities, default ``Φ(−t)``)."""
    p = ndtr(-t) if p is None else p
    return tree_bound(p, t, rho, hunter_tree(t, rho, pairs))


def largest_within(f, lo: float, hi: float, target: float, rtol: float = 1e-4) -> float:
    """The largest ``s`` in [lo, hi] found by bisection with ``f(s) ≤ target``, given
    ``f(lo) ≤ target`` (``f`` need not be monotone: the answer always satisfies it)."""
    if f(hi) <= target:
        return hi
    while hi - lo > rtol * max(abs(hi), 1e-300):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if f(mid) <= target else (lo, mid)
    return lo
