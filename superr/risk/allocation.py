"""Risk stated once: a joint chance-constraint budget, its allocation, and its bound.

The paper's δ is a risk per constraint row and knot: ``P(g_i(x_k) > 0) ≤ δ``. What a user
can state is a budget Δ over a set of rows and knots R: ``P(some (i, k) ∈ R violated) ≤ Δ``.
Boole's inequality ``P(∪ A_j) ≤ Σ P(A_j)`` turns the budget into one δ_j per row and knot
with ``Σ δ_j ≤ Δ``; every row is then tightened at its own δ_j (the back-off
``Φ⁻¹(1 − δ_j) σ_j`` is closed-form in δ, so an allocation changes the tightening only,
never the derivatives or the covariances). Within the linear-Gaussian model of the
tightening, a plan whose tightened rows all hold violates some row of R with probability
at most ``Σ δ_j`` (the *Boole bound* it guarantees). With ``bound="hunter"`` (the
default) the guarantee is Hunter's bound instead (:mod:`superr.risk.bounds`), which counts
the rows' correlations across knots (:mod:`superr.risk.structure`) and lets the rows take
more δ each for the same Δ (:mod:`superr.risk.joint`); "Σ δ ≤ Δ" below reads "bound ≤ Δ".

Two allocations (free functions over per-constraint arrays (K_c, m_c), Pinocchio's habit):

- :func:`uniform_allocation`: every row of a group gets at least the *negligible share*
  ``η = far_share · Δ / n`` (n rows in the group); a row is **far** when its nominal margin
  ``−g`` is at least ``Φ⁻¹(1 − η) σ`` (it holds even tightened at η), or has no variance.
  Far rows keep η; the rows that can be active (the others) share the rest evenly (no row
  near: Δ is split over them all). Within
  one solve the set of near rows only grows, so the passes stop after at most one pass per
  row (in practice two or three).
- :func:`iterative_allocation` (Ono and Williams, 2008): a row whose tightened constraint
  is inactive gives up risk, ``δ ← max(η, α δ + (1 − α) r)`` with ``r = Φ(g/σ)`` the risk
  its margin actually has (``r < δ`` for an inactive row); what is freed is shared evenly
  by the active rows (capped at 0.5), so ``Σ δ ≤ Δ`` after every pass.

Convergence: each pass solves the SQP warm-started from the last one. For a convex
problem the cost does not increase from pass to pass (the last plan stays feasible:
inactive rows are tightened no further than their margin, active rows are loosened) and
the excess ``δ − r`` of an inactive row shrinks by α per pass, so the allocation moves less
than ``tol · Δ`` after ``log(tol) / log(α)`` passes at most once the active set settles.
With non-convex constraints (obstacles) the active set can change; the passes are capped
(``passes``) and a pass that fails returns the last feasible plan (``converged=False``).
The result is a point where every row with more than the negligible share is active,
not a certified optimum of the Boole-relaxed problem.

A budget too small for the problem makes the first pass's QP infeasible: the plan comes
back with ``status="infeasible"`` (the solver's own classification, as with a too small
per-row δ) and ``risk.converged`` False; ``Solver.solve(..., raise_on_failure=True)``
raises :class:`~superr.InfeasibleError`. Iterative allocation needs a feasible first pass
(its first pass is the uniform allocation).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.special import ndtr

from ..exceptions import InputError
from ..tightening import chance_factor, chance_factors, row_deviations
from ..validation import check_delta
from .bounds import BOUNDS
from .joint import group_bound, iterative_share, margin_bound, uniform_share

ALLOCATIONS = ("uniform", "iterative")
JOINT = "plan"  # the label of a budget over every constraint


def _budget_value(name: str, v) -> float:
    try:
        d = float(v)
    except (TypeError, ValueError):
        raise InputError(name, "a probability in (0, 1)", repr(v)) from None
    if not (0.0 < d < 1.0):  # (NaN fails too)
        raise InputError(name, "a probability in (0, 1)", repr(v))
    return d


def _groups(budget) -> list[tuple[str, tuple | None, float]]:
    """``(label, constraint names or None for all, Δ)`` of a budget argument, checked."""
    if not isinstance(budget, dict):
        return [(JOINT, None, _budget_value("budget", budget))]
    if not budget:
        raise InputError("budget", "a probability or a non-empty dict of them", "{}")
    out = []
    for key, v in budget.items():
        names = (key,) if isinstance(key, str) else key
        if not (isinstance(names, tuple) and names and all(isinstance(n, str) for n in names)):
            raise InputError("budget", "keys that are constraint names or tuples of them",
                             repr(key))
        out.append(("+".join(names), names, _budget_value(f"budget[{key!r}]", v)))
    return out


@dataclass
class Group:
    """One budget resolved for a problem: its label, Δ and the constraints it covers."""

    label: str
    total: float
    index: list


class RiskBudget:
    """A joint risk budget, accepted wherever a per-row δ is (``Solver.solve``, ``MPC``).

    Parameters
    ----------
    budget : Δ in (0, 1) over every constraint row at every knot of the plan, or a dict
        ``{name: Δ}`` / ``{(name, name, ...): Δ}``: one budget per constraint or group of
        constraints, named by their ``name`` (a name shared by several constraints covers
        them all). Each means "P(any of these rows violated at any knot) ≤ Δ".
    allocation : ``"iterative"`` (Ono and Williams' risk allocation) or ``"uniform"``.
    bound : ``"hunter"`` (default: Hunter's bound with the rows' correlations across
        knots; rows a source without known cross-knot structure affects fall back towards
        Boole's) or ``"boole"`` (``Σ δ ≤ Δ``, the rows taken as unrelated).
    passes : most allocation passes (warm-started SQP solves) of one ``Solver.solve``.
    tol : stop when no row's δ moves more than ``tol · Δ`` in a pass.
    alpha : share of an inactive row's δ kept per iterative pass, in (0, 1).
    far_share : fraction of Δ spread over the far rows (the negligible share).
    others : per-row δ of the constraints no group names (their own ``delta`` first);
        0.5 leaves them untightened.
    """

    def __init__(self, budget, allocation: str = "iterative", *, bound: str = "hunter",
                 passes: int = 20, tol: float = 1e-2, alpha: float = 0.7,
                 far_share: float = 1e-3, others: float = 0.5):
        self.groups = _groups(budget)
        if allocation not in ALLOCATIONS:
            raise InputError("allocation", f"one of {', '.join(ALLOCATIONS)}", repr(allocation))
        if not (isinstance(bound, str) and bound in BOUNDS):
            raise InputError("bound", f"one of {', '.join(BOUNDS)}", repr(bound))
        self.bound = bound
        if isinstance(passes, bool) or not isinstance(passes, (int, np.integer)) or passes < 1:
            raise InputError("passes", "a positive integer", repr(passes))
        for name, v in (("tol", tol), ("alpha", alpha), ("far_share", far_share)):
            _budget_value(name, v)
        self.allocation, self.passes = allocation, int(passes)
        self.tol, self.alpha, self.far_share = float(tol), float(alpha), float(far_share)
        self.others = check_delta("others", others)
        self.total = sum(d for _, _, d in self.groups)

    def layout(self, problem) -> tuple[list[Group], list]:
        """The groups over ``problem``'s constraints and the fixed δ of every other
        constraint (None for a covered one); an unknown or twice-named constraint is an
        :class:`~superr.InputError` naming the budget."""
        cons = problem.constraints
        names = [c.name for c in cons]
        taken: dict[int, str] = {}
        groups = []
        for label, want, total in self.groups:
            index = list(range(len(cons))) if want is None else []
            for n in want or ():
                hit = [i for i, m in enumerate(names) if m == n]
                if not hit:
                    raise InputError("budget", "names of the problem's constraints "
                                     f"({', '.join(dict.fromkeys(names))})", repr(n))
                index += hit
            for i in index:
                if i in taken:
                    raise InputError("budget", "each constraint in one group",
                                     f"{names[i]!r} in {taken[i]!r} and {label!r}")
                taken[i] = label
            groups.append(Group(label, total, sorted(set(index))))
        fixed = [None if i in taken else (c.delta if c.delta is not None else self.others)
                 for i, c in enumerate(cons)]
        return groups, fixed

    def __repr__(self):
        g = {lab: d for lab, _, d in self.groups}
        return f"RiskBudget({g}, allocation={self.allocation!r}, bound={self.bound!r})"


@dataclass
class Allocation:
    """δ per constraint row and knot (one (K_c, m_c) array per constraint), as the
    tightening takes it (:func:`superr.tightening.allocated_back_offs`); ``total`` is the
    budget it shares."""

    deltas: list
    total: float


@dataclass
class RiskReport:
    """What a plan's risk allocation guarantees.

    Attributes
    ----------
    allocation : δ per row and knot the plan was solved with, one (K_c, m_c) array per
        constraint.
    bound : group label -> the bound on P(any of its rows violated) the allocation
        guarantees at the plan (``method``'s; Boole's is ``Σ δ``).
    estimate : group label -> the same bound of the rows' own risks Φ(g/σ) at the margins
        the plan keeps (at most ``bound`` when the tightened rows hold).
    method : ``"hunter"`` or ``"boole"``, the bound of ``bound`` and ``estimate``.
    boole : group label -> Σ δ, Boole's bound of the same allocation (``bound`` is at most
        it).
    unknown : names of the sources whose cross-knot structure is not known (Hunter's
        bound takes the least correlation their share allows on the rows they affect).
    active : bool (K_c, m_c) per constraint: the tightened row binds at the plan.
    passes, converged : allocation passes made, and whether the last moved less than tol.
    costs : the plan's cost after each feasible pass.
    """

    allocation: list
    bound: dict
    estimate: dict = field(default_factory=dict)
    active: list = field(default_factory=list)
    passes: int = 0
    converged: bool = False
    costs: list = field(default_factory=list)
    method: str = "boole"
    boole: dict = field(default_factory=dict)
    unknown: list = field(default_factory=list)

    @property
    def total(self) -> float:
        """Σ of the groups' bounds: P(any covered row violated anywhere) ≤ total."""
        return float(sum(self.bound.values()))


def _flat(arrays, index) -> np.ndarray:
    return np.concatenate([np.ravel(arrays[i]) for i in index]) if index else np.zeros(0)


def _unflat(v, like, index, out) -> None:
    at = 0
    for i in index:
        n = like[i].size
        out[i] = v[at:at + n].reshape(like[i].shape)
        at += n


def _fixed(fixed, gs) -> list:
    return [None if d is None else np.full(np.shape(g), float(d)) for d, g in zip(fixed, gs,
                                                                                 strict=True)]


def boole_bound(groups, deltas) -> dict:
    """Group label -> Σ δ over its rows and knots (Boole: P(any violated) ≤ Σ δ)."""
    return {grp.label: float(_flat(deltas, grp.index).sum()) for grp in groups}


def margin_risk(g: np.ndarray, sigma: np.ndarray) -> np.ndarray:
    """``Φ(g/σ)``: each row's probability of violation at mean value ``g`` and deviation
    ``σ`` (0 or 1 for a row without variance)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        r = ndtr(np.asarray(g) / np.asarray(sigma))
    return np.where(sigma > 0.0, r, (np.asarray(g) > 0.0).astype(float))


def negligible_share(total: float, n: int, far_share: float) -> float:
    """η = far_share · Δ / n: the risk of a far row (or a row without variance)."""
    return far_share * total / max(n, 1)


def uniform_allocation(groups, fixed, gs, sigmas, far_share: float = 1e-3, near=None,
                       rows=None):
    """Δ of each group split evenly over its rows that can be active; far rows get η.

    ``gs``, ``sigmas``: per constraint (K_c, m_c) values and deviations at the iterate;
    ``near``: per-group bool masks of rows already near (kept near); ``rows``: one
    :class:`~superr.risk.structure.GroupRows` per group for Hunter's bound (the common δ
    of the near rows is then the largest with bound = Δ), None for Boole's. Returns
    ``(deltas, near)``."""
    out, masks = _fixed(fixed, gs), []
    for j, grp in enumerate(groups):
        g, s = _flat(gs, grp.index), _flat(sigmas, grp.index)
        eta = negligible_share(grp.total, g.size, far_share)
        is_near = (s > 0.0) & (-g < chance_factor(eta) * s)
        if near is not None:
            is_near |= near[j]
        n_near = int(is_near.sum())  # (none: no row can be active, Δ split over them all)
        d = np.full(g.size, eta if n_near else min(0.5, grp.total / max(g.size, 1)))
        if n_near:
            d[is_near] = min(0.5, (grp.total - eta * (g.size - n_near)) / n_near)
            if rows is not None:
                d = uniform_share(rows[j], s, is_near, d, grp.total)
        masks.append(is_near)
        _unflat(d, gs, grp.index, out)
    return out, masks


def active_rows(g, sigma, delta, rtol: float = 1e-3) -> np.ndarray:
    """Rows with variance whose tightened constraint binds: ``g + Φ⁻¹(1−δ)σ ≥ −rtol σ``."""
    return (sigma > 0.0) & (g + chance_factors(delta) * sigma >= -(rtol * sigma + 1e-9))


def iterative_allocation(groups, deltas, gs, sigmas, alpha: float = 0.7,
                         far_share: float = 1e-3, rows=None):
    """One pass of iterative risk allocation; returns ``(deltas, active)`` (per group).
    ``rows`` (one :class:`~superr.risk.structure.GroupRows` per group): the freed risk is
    given to the active rows as far as Hunter's bound allows, not Σ δ."""
    out, act_masks = list(deltas), []
    for j, grp in enumerate(groups):
        g, s, d = (_flat(a, grp.index) for a in (gs, sigmas, deltas))
        eta = negligible_share(grp.total, g.size, far_share)
        act = active_rows(g, s, d)
        free = ~act & (d > eta)
        new = d.copy()
        r = np.where(s[free] > 0.0, margin_risk(g[free], s[free]), 0.0)  # (σ = 0: no risk)
        new[free] = np.maximum(eta, alpha * d[free] + (1 - alpha) * r)
        n_act = int(act.sum())
        if rows is not None:
            new = iterative_share(rows[j], s, act, new, eta, grp.total)
        elif n_act:
            spare = grp.total - float(new.sum())
            new[act] = np.minimum(0.5, new[act] + max(spare, 0.0) / n_act)
        excess = float(new.sum()) - grp.total  # rounding: never above Δ
        if excess > 0.0 and rows is None:
            new *= grp.total / float(new.sum())
        act_masks.append(act)
        _unflat(new, deltas, grp.index, out)
    return out, act_masks


def allocation_change(groups, a, b) -> float:
    """Largest move of a row's δ between allocations ``a`` and ``b``, relative to its Δ."""
    return max((max((float(np.max(np.abs(a[i] - b[i]), initial=0.0)) for i in grp.index),
                    default=0.0) / grp.total for grp in groups), default=0.0)


def plan_rows(problem, cons, Sx, Su, Se, gs=None):
    """``(g, σ)`` per constraint from a linearisation's constraint values ``cons`` and the
    summed covariances (``gs``: values taken elsewhere, e.g. after the step)."""
    sig = row_deviations(cons, problem.knots, problem.constraints, Sx, Su, Se)
    return [cv.g for cv in cons] if gs is None else gs, sig


def joint_bound(groups, deltas, sigmas, rows, far_share: float = 1e-3) -> dict:
    """Group label -> Hunter's bound of allocation ``deltas`` (``rows``: one
    :class:`~superr.risk.structure.GroupRows` per group at the plan)."""
    out = {}
    for grp, gr in zip(groups, rows, strict=True):
        d, s = _flat(deltas, grp.index), _flat(sigmas, grp.index)
        out[grp.label] = group_bound(gr, d, s, negligible_share(grp.total, d.size, far_share))
    return out


def report(groups, deltas, gs, sigmas, rows=None, unknown=(), far_share: float = 1e-3,
           **kw) -> RiskReport:
    """The :class:`RiskReport` of allocation ``deltas`` at rows ``(gs, sigmas)``; with
    ``rows`` (one :class:`~superr.risk.structure.GroupRows` per group) its bounds are
    Hunter's, ``unknown`` the sources without cross-knot structure."""
    est = {}
    for j, grp in enumerate(groups):  # (a row without variance is the QP's: plan.violation)
        s, g = _flat(sigmas, grp.index), _flat(gs, grp.index)
        r = np.where(s > 0.0, margin_risk(g, s), 0.0)
        est[grp.label] = float(r.sum()) if rows is None else margin_bound(
            rows[j], g, s, negligible_share(grp.total, g.size, far_share))
    act = [np.zeros(np.shape(g), bool) for g in gs]
    for grp in groups:
        for i in grp.index:
            act[i] = active_rows(gs[i], sigmas[i], deltas[i])
    boole = boole_bound(groups, deltas)
    bound = boole if rows is None else joint_bound(groups, deltas, sigmas, rows, far_share)
    return RiskReport([np.array(d) for d in deltas], bound, est, act, method=(
        "boole" if rows is None else "hunter"), boole=boole, unknown=list(unknown), **kw)
