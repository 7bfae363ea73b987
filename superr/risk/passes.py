"""Risk allocation passes: inside one solve, and across the steps of an MPC.

:func:`solve_budget` is what ``Solver.solve`` runs for a :class:`~superr.risk.RiskBudget`:
the uniform allocation at the warm start, then passes of (warm-started SQP solve at the
allocation, new allocation from the plan's rows) until the allocation moves less than the
budget's ``tol`` or ``passes`` are used up. :class:`BudgetTracker` is what an
:class:`~superr.MPC` keeps for a budget: one pass after every step, warm-started from
the last step's allocation shifted with the plan (so the real-time iterations and the
allocation converge together). Neither imports the solver: they call the methods of the
one they are given.

With Hunter's bound (``RiskBudget(bound="hunter")``) every pass also takes the rows'
cross-knot structure at its plan (:func:`superr.risk.structure.group_rows`); a solve's
passes stop only when the allocation has settled *and* its bound at the last plan is
within Δ (the allocation was made at the plan before). In an MPC the last step's allocation,
shifted, is scaled down where needed to fit the bound at the structure of the warm start
(where the step's real-time iteration linearises; one more linearisation per step).
"""

from __future__ import annotations

import numpy as np

from ..validation import as_vector
from .allocation import (
    Allocation,
    Group,
    RiskReport,
    _flat,
    allocation_change,
    boole_bound,
    iterative_allocation,
    joint_bound,
    plan_rows,
    report,
    uniform_allocation,
)
from .bounds import largest_within
from .structure import group_rows


def _structure(solver, budget, groups, lin, K, bound, contributions):
    """``(GroupRows per group, unknown source names)`` for Hunter's bound, else ``(None, [])``."""
    if budget is None or budget.bound != "hunter":
        return None, []
    return group_rows(solver.problem, lin, solver.knot_factors(lin, bound, K),
                      [b.name for b in bound], list(contributions.values()), groups)


def _step_gains(mpc, lin):
    """The gains the MPC's next real-time iteration computes at ``lin`` (None without
    feedback): its first QP variant's structure, the last step's QP as the warm start."""
    sv = mpc.solver
    if not sv.feedback:
        return None
    kind = mpc._chain[0][0]
    st = sv.soft("state" if kind is True else kind)[0] if kind else sv.structure
    res = mpc.res
    if res is not None and res.x is not None and len(res.x) != st.nz:
        res = None
    return sv.gains(lin, res, st)


def rows_at(solver, bound, xs, us, p, K=None, budget=None, groups=None, mpc=None):
    """``(g, σ, rows, unknown)`` per constraint at a trajectory, the covariances of the
    ``bound`` sources there (open loop unless gains ``K`` are given, or ``mpc``'s next
    gains); ``rows``, ``unknown`` the cross-knot structure when ``budget`` asks for
    Hunter's bound (else None, [])."""
    lin = solver.linearize(xs, us, p)
    if mpc is not None:
        K = _step_gains(mpc, lin)
    unc = solver.uncertainty(lin, bound, 0.5, K)
    gs, sig = plan_rows(solver.problem, lin.cons, unc.Sx, unc.Su, unc.Se)
    return (gs, sig, *_structure(solver, budget, groups, lin, K, bound, unc.contributions))


def _plan_rows(solver, plan, budget, groups, bound):
    lin = solver.linearize(plan.xs, plan.us, plan.p)
    gs, sig = plan_rows(solver.problem, lin.cons, plan.Sx, plan.Su, plan.Se)
    return (gs, sig, *_structure(solver, budget, groups, lin, plan.K, bound,
                                 plan.contributions))


def _next(budget, groups, fixed, deltas, gs, sig, near, rows=None):
    """The allocation after one pass at rows ``(gs, sig)`` (``rows``: their structure for
    Hunter's bound): ``(deltas, near)``."""
    if budget.allocation == "uniform":
        return uniform_allocation(groups, fixed, gs, sig, budget.far_share, near, rows)
    return iterative_allocation(groups, deltas, gs, sig, budget.alpha, budget.far_share,
                                rows)[0], near


def _fits(groups, deltas, sig, rows, far_share) -> bool:
    """The allocation's bound at the structure ``rows`` is within every group's Δ."""
    if rows is None:
        return True
    b = joint_bound(groups, deltas, sig, rows, far_share)
    return all(b[grp.label] <= grp.total * (1 + 1e-9) for grp in groups)


#: Hunter's allocations aim this fraction below Δ: the structure moves a little with the
#: plan a pass makes, and the bound is checked at the plan (:func:`_fits`)
AIM = 1.0 - 1e-3


def _scaled(groups, f: float) -> list:
    """The groups with their Δ scaled by ``f`` (at most 0.999)."""
    return groups if f == 1.0 else [Group(g.label, min(g.total * f, 0.999), g.index)
                                     for g in groups]


def _failed(plan, budget, groups, deltas, sig, rows, unknown, n, f):
    """An infeasible plan's report and reason (no plan within the budget)."""
    boole = boole_bound(groups, deltas)
    plan.risk = RiskReport([np.array(d) for d in deltas], boole if rows is None else
                           joint_bound(groups, deltas, sig, rows, budget.far_share),
                           passes=n, method=budget.bound, boole=boole, unknown=unknown)
    most = max((float(np.max(d, initial=0.0)) for d in deltas), default=0.0)
    where = ("its uniform allocation" if f == 1.0 else
             f"an allocation within {f:.3g} × the budget (the passes got no closer)")
    plan.reason = (f"risk budget {budget.total:g}: no plan at {where} (largest per-row δ "
                   f"{most:.3g}); {plan.reason}")
    plan.status = "infeasible" if plan.feasible else plan.status
    return plan


def solve_budget(solver, x0, p, bound, budget, *, xs=None, us=None, max_iter=None):
    """A plan within ``budget``: passes of ``solver.solve_bound`` at an allocation (sources
    bound and prepared); the plan carries its :class:`~superr.risk.RiskReport` as
    ``plan.risk`` and ``plan.delta`` is the budget's total.

    Iterative allocation whose first (uniform) pass has no plan starts from the uniform
    allocation of a budget widened by 1.5, 1.5², … (the first with a plan) and narrows
    it by 0.8 a pass back to Δ: only a plan at Δ itself is returned feasible."""
    pb = solver.problem
    groups, fixed = budget.layout(pb)
    x0, p = as_vector("x0", x0, pb.model.nx), pb.check_p(p)
    us = pb.u_ref if us is None else us
    xs, us = pb.check_trajectory(pb.rollout(x0, us, p) if xs is None else xs, us)
    start = rows_at(solver, bound, xs, us, p, budget=budget, groups=groups)
    gs, sig, rows, unknown = start
    aim = 1.0 if rows is None else AIM
    deltas, near = uniform_allocation(_scaled(groups, aim), fixed, gs, sig, budget.far_share,
                                      rows=rows)
    best, last, costs, converged, n, f = None, None, [], False, 0, 1.0
    widen = budget.allocation == "iterative"
    while n < budget.passes:
        n += 1
        plan = solver.solve_bound(x0, p, bound, Allocation(deltas, budget.total), xs=xs, us=us,
                                  max_iter=max_iter)
        if not plan.feasible:  # Δ too small: widen it (iterative, nothing solved yet), or stop
            f *= 1.5
            if not (widen and last is None and max(g.total for g in groups) * f < 1.0):
                f /= 1.5
                break
            deltas, near = uniform_allocation(_scaled(groups, f * aim), fixed, start[0], start[1],
                                              budget.far_share, rows=start[2])
            continue
        gs, sig, rows, unknown = _plan_rows(solver, plan, budget, groups, bound)
        last, fits = plan, f == 1.0 and _fits(groups, deltas, sig, rows, budget.far_share)
        if fits:  # (a plan whose bound at itself is over Δ is not returned)
            costs.append(plan.cost)
            best = (plan, deltas, gs, sig, rows, unknown)
        f_next = max(1.0, 0.8 * f)
        new, near = _next(budget, _scaled(groups, f_next * aim), fixed, deltas, gs, sig, near,
                          rows)
        converged = fits and allocation_change(groups, new, deltas) <= budget.tol
        if converged:
            break
        deltas, xs, us, f = new, plan.xs, plan.us, f_next
    if best is None:  # say why, beside the backend's words
        return _failed(plan, budget, groups, deltas, sig, rows, unknown, n, f)
    plan, deltas, gs, sig, rows, unknown = best
    plan.risk = report(groups, deltas, gs, sig, rows, unknown, budget.far_share, passes=n,
                       converged=converged, costs=costs)
    return plan


def shift_allocation(groups, deltas, knots: int, scale: bool = True) -> list:
    """The allocation moved ``knots`` knots along the horizon (the last knot's δ repeated),
    scaled down where a group's Σ δ would exceed its Δ (``scale``; Hunter's bound is
    fitted at the next plan instead, :func:`fit_allocation`)."""
    out = list(deltas)
    if knots <= 0:
        return out
    for grp in groups:
        for i in grp.index:
            d = deltas[i]
            s = min(knots, len(d) - 1) if len(d) else 0
            out[i] = np.concatenate([d[s:], np.repeat(d[-1:], s, axis=0)]) if s else d
        total = sum(float(out[i].sum()) for i in grp.index)
        if scale and total > grp.total:
            for i in grp.index:
                out[i] = out[i] * (grp.total / total)
    return out


def fit_allocation(groups, deltas, sigmas, rows, far_share: float = 1e-3) -> list:
    """``deltas`` scaled down, group by group, until Hunter's bound at the structure
    ``rows`` (and the rows' ``sigmas``) is within its Δ (Boole's scale always is)."""
    out = list(deltas)
    for j, grp in enumerate(groups):
        d, s = _flat(deltas, grp.index), _flat(sigmas, grp.index)
        one = [Group(grp.label, grp.total, [0])]

        def bound(x, d=d, s=s, one=one, gr=rows[j]):
            return joint_bound(one, [d * x], [s], [gr], far_share)[one[0].label]

        if d.size == 0 or bound(1.0) <= grp.total:
            continue
        lam = largest_within(bound, min(1.0, grp.total / float(d.sum())), 1.0, grp.total)
        for i in grp.index:
            out[i] = deltas[i] * lam
    return out


class BudgetTracker:
    """A :class:`~superr.risk.RiskBudget` over an MPC's steps.

    Each step tightens at :attr:`deltas` (the uniform allocation at the warm start on the
    first step), then :meth:`update` makes one allocation pass at the step's plan and
    shifts the allocation with it; :attr:`report` is the last step's
    :class:`~superr.risk.RiskReport` (the allocation it was planned with, its bound at the
    step's plan, the active rows).
    """

    def __init__(self, budget, problem):
        self.budget = budget
        self.groups, self.fixed = budget.layout(problem)
        self.deltas = None
        self._last = None  # (allocation, g, σ, converged, rows, unknown) of the last step
        self._report = None

    @property
    def report(self) -> RiskReport | None:
        """The last step's :class:`~superr.risk.RiskReport` (made when asked), or None."""
        if self._report is None and self._last is not None:
            deltas, gs, sig, converged, rows, unknown = self._last
            self._report = report(self.groups, deltas, gs, sig, rows, unknown,
                                  self.budget.far_share, passes=1, converged=converged)
        return self._report

    def allocation(self, mpc) -> Allocation:
        """The allocation of this step: made at the MPC's warm start on the first one; with
        Hunter's bound, the last step's (shifted) fitted to the structure at the warm
        start (where this step's real-time iteration linearises)."""
        first, hunter = self.deltas is None, self.budget.bound == "hunter"
        if first or hunter:
            gs, sig, rows, _ = rows_at(mpc.solver, mpc.bound, mpc.xs, mpc.us, mpc.p,
                                       budget=self.budget, groups=self.groups,
                                       mpc=mpc)
        if first:  # (a new run: forget the last one's report too)
            self._last = self._report = None
            self.deltas = uniform_allocation(self.groups, self.fixed, gs, sig,
                                             self.budget.far_share, rows=rows)[0]
        elif hunter:
            self.deltas = fit_allocation(self.groups, self.deltas, sig, rows,
                                         self.budget.far_share)
        return Allocation(self.deltas, self.budget.total)

    def update(self, mpc, it, status: str, xs, us) -> None:
        """One pass at the step's plan ``(xs, us)`` (the Jacobians and covariances of its
        linearisation), then the shift of the warm start; a step that used the shifted
        plan (no QP solved) only shifts."""
        pb = mpc.problem
        if status != "shifted" and it.lin is not None:
            gs = [cv.g for cv in pb.evaluate_constraints(xs, us)]
            u = it.uncertainty
            gs, sig = plan_rows(pb, it.lin.cons, u.Sx, u.Su, u.Se, gs)
            rows, unknown = _structure(mpc.solver, self.budget, self.groups, it.lin, it.K,
                                       mpc.bound, u.contributions)
            new, _ = _next(self.budget, self.groups, self.fixed, self.deltas, gs, sig, None,
                           rows)
            moved = allocation_change(self.groups, new, self.deltas) <= self.budget.tol
            self._last, self._report = (self.deltas, gs, sig, moved, rows, unknown), None
            self.deltas = new
        self.deltas = shift_allocation(self.groups, self.deltas, int(round(mpc.fraction)),
                                       self.budget.bound == "boole")
