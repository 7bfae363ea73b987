"""Allocations under Hunter's bound: the joint risk of a group's rows with their correlations.

The rows of one group (flattened as :mod:`superr.risk.allocation` flattens them) with their
:class:`~superr.risk.structure.GroupRows` at a linearisation. Only the rows that can carry
risk enter the tree (σ > 0 and more than the negligible share η, at most :data:`MAX_ROWS`
of them by largest δ); every other row counts its δ (Boole). A row's threshold is its
back-off in units of its own σ, ``t = Φ⁻¹(1 − δ) σ_tight / σ`` (the two σ agree unless a
row reads both x and u of a closed-loop source, whose x–u covariance the tightening leaves
out).

- :func:`uniform_share`: one δ on the near rows with ``bound = Δ`` (the bound is increasing
  in a common δ ≤ 0.5 for a fixed tree; the tree of the largest correlations is the best
  one at every common δ);
- :func:`iterative_share`: Ono and Williams' pass with ``bound ≤ Δ`` in place of
  ``Σ δ ≤ Δ``: the share added to the active rows is the largest that keeps the bound
  within Δ (bisection, a tree fixed per round, two rounds), or, when the rows' correlations
  moved and the allocation no longer fits, every δ scaled down until it does.

Every answer satisfies its bound by construction (:func:`~superr.risk.bounds.largest_within`
keeps a point that does), whatever the shape of the bound in between.
"""

from __future__ import annotations

import numpy as np
from scipy.special import ndtr

from .bounds import hunter_tree, largest_within, thresholds, tree_bound

MAX_ROWS = 300  # rows in the tree at most; beyond, pairs within WINDOW knots only
WINDOW = 2


def _scale(rows, idx, s_tight):
    """σ_tight / σ of the rows ``idx`` (1 where σ is 0)."""
    s = rows.sigma[idx]
    return np.where(s > 0.0, s_tight[idx] / np.where(s > 0.0, s, 1.0), 1.0)


def _pairs(rows, idx):
    if len(idx) <= MAX_ROWS:
        return None
    k = rows.knot[idx]
    return np.abs(k[:, None] - k[None, :]) <= WINDOW


def candidates(s_tight, d, eta, extra=None) -> np.ndarray:
    """Rows entering the tree: σ > 0 and δ above η (or ``extra``), the largest δ first,
    at most :data:`MAX_ROWS` ``· 4``."""
    take = (s_tight > 0.0) & ((d > eta * (1.0 + 1e-9)) | (False if extra is None else extra))
    idx = np.flatnonzero(take)
    if len(idx) > 4 * MAX_ROWS:
        idx = np.sort(idx[np.argsort(-d[idx], kind="stable")[:4 * MAX_ROWS]])
    return idx


class TreeBound:
    """Hunter's bound of a group's allocations over fixed candidate rows ``idx``."""

    def __init__(self, rows, idx, s_tight):
        self.idx = idx
        self.kappa = _scale(rows, idx, s_tight)
        self.rho = rows.correlation(idx)
        self.pairs = _pairs(rows, idx)
        self.tree = None

    def grow(self, d) -> None:
        """Fix the tree: the maximum spanning tree of the intersections at ``d``."""
        self.tree = hunter_tree(thresholds(d[self.idx]) * self.kappa, self.rho, self.pairs)

    def value(self, d, t=None) -> float:
        """The bound of allocation ``d`` (flat, every row of the group) over the fixed tree
        (``t``: the candidates' thresholds, default from ``d``)."""
        t = thresholds(d[self.idx]) * self.kappa if t is None else t
        rest = float(np.sum(d)) - float(np.sum(d[self.idx]))
        return rest + tree_bound(ndtr(-t), t, self.rho, self.tree)


def group_bound(rows, d, s_tight, eta) -> float:
    """Hunter's bound (maximum spanning tree) of allocation ``d`` of one group."""
    tb = TreeBound(rows, candidates(s_tight, d, eta), s_tight)
    tb.grow(d)
    return min(tb.value(d), float(np.sum(d)))


def margin_bound(rows, g, s_tight, eta) -> float:
    """Hunter's bound of the rows' own risks at their margins ``−g`` (σ > 0 rows; the plan's
    estimate of P(any violated) in the linearised model)."""
    has = s_tight > 0.0
    r = np.zeros(g.shape)
    t = np.zeros(g.shape)
    sig = np.where(rows.sigma > 0.0, rows.sigma, 1.0)
    t[has] = -g[has] / sig[has]
    r[has] = ndtr(-t[has])
    tb = TreeBound(rows, candidates(s_tight, r, eta), s_tight)
    tb.kappa = np.ones(len(tb.idx))
    ti = t[tb.idx]
    tb.tree = hunter_tree(ti, tb.rho, tb.pairs)
    return min(tb.value(r, ti), float(np.sum(r)))


def uniform_share(rows, s_tight, is_near, d, total) -> np.ndarray:
    """``d`` with one common δ on the near rows, the largest with Hunter's bound ≤ total
    (at least Boole's share: far rows keep theirs)."""
    idx = np.flatnonzero(is_near & (s_tight > 0.0))
    n_near = int(is_near.sum())
    base = min(0.5, (total - float(d[~is_near].sum())) / n_near)
    out = d.copy()
    out[is_near] = base
    if len(idx) < 2:
        return out
    tb = TreeBound(rows, idx, s_tight)
    tb.grow(out)

    def at(x):
        out[is_near] = x
        return tb.value(out)

    out[is_near] = largest_within(at, base, 0.5, total)
    return out


def iterative_share(rows, s_tight, act, new, eta, total) -> np.ndarray:
    """``new`` (inactive rows already lowered) with the largest common addition to the
    active rows ``act`` that keeps Hunter's bound ≤ total; all of it scaled down instead
    when even no addition fits."""
    idx = candidates(s_tight, new, eta, act)
    tb = TreeBound(rows, idx, s_tight)
    out = new.copy()

    def added(s):
        out[act] = np.minimum(0.5, new[act] + s)
        return out

    tb.grow(new)
    if tb.value(new) > total:  # the correlations moved: scale every δ (Boole's λ fits)
        lam = largest_within(lambda x: tb.value(new * x), total / float(new.sum()), 1.0, total)
        return new * lam
    if not act.any():
        return out
    s = max(0.0, (total - float(new.sum())) / int(act.sum()))  # Boole's share fits
    for _ in range(2):  # a tree at the answer of the last round is at least as good
        s = largest_within(lambda x: tb.value(added(x)), s, 0.5, total)
        tb.grow(added(s))
    return added(s)
