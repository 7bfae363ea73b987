"""Risk allocation passes: inside one solve, and across the steps of an MPC.

:func:`solve_budget` is what ``Solver.solve`` runs for a :class:`~superr.risk.RiskBudget`:
the uniform allocation at the warm start, then passes of (warm-started SQP solve at the
allocation, new allocation from the plan's rows) until the allocation moves less than the
budget's ``tol`` or ``passes`` are used up. :class:`BudgetTracker` is what an
:class:`~superr.MPC` keeps for a budget: one pass after every step, warm-started from
the last step's allocation shifted with the plan (so the real-time iterations and the
allocation converge together). Neither imports the solver: they call the methods of the
one they are given.
"""

from __future__ import annotations

import numpy as np

from ..validation import as_vector
from .allocation import (
    Allocation,
    RiskReport,
    allocation_change,
    boole_bound,
    iterative_allocation,
    plan_rows,
    report,
    uniform_allocation,
)


def rows_at(solver, bound, xs, us, p, K=None):
    """``(g, σ)`` per constraint at a trajectory, the covariances of the ``bound`` sources
    there (open loop unless gains ``K`` are given)."""
    lin = solver.linearize(xs, us, p)
    unc = solver.uncertainty(lin, bound, 0.5, K)
    return plan_rows(solver.problem, lin.cons, unc.Sx, unc.Su, unc.Se)


def _plan_rows(solver, plan):
    lin = solver.linearize(plan.xs, plan.us, plan.p)
    return plan_rows(solver.problem, lin.cons, plan.Sx, plan.Su, plan.Se)


def _next(budget, groups, fixed, deltas, gs, sig, near):
    """The allocation after one pass at rows ``(gs, sig)``: ``(deltas, near)``."""
    if budget.allocation == "uniform":
        return uniform_allocation(groups, fixed, gs, sig, budget.far_share, near)
    return iterative_allocation(groups, deltas, gs, sig, budget.alpha, budget.far_share)[0], near


def solve_budget(solver, x0, p, bound, budget, *, xs=None, us=None, max_iter=None):
    """A plan within ``budget``: passes of ``solver.solve_bound`` at an allocation (sources
    bound and prepared); the plan carries its :class:`~superr.risk.RiskReport` as
    ``plan.risk`` and ``plan.delta`` is the budget's total."""
    pb = solver.problem
    groups, fixed = budget.layout(pb)
    x0, p = as_vector("x0", x0, pb.model.nx), pb.check_p(p)
    us = pb.u_ref if us is None else us
    xs, us = pb.check_trajectory(pb.rollout(x0, us, p) if xs is None else xs, us)
    gs, sig = rows_at(solver, bound, xs, us, p)
    deltas, near = uniform_allocation(groups, fixed, gs, sig, budget.far_share)
    best, costs, converged, n = None, [], False, 0
    while n < budget.passes:
        n += 1
        plan = solver.solve_bound(x0, p, bound, Allocation(deltas, budget.total), xs=xs, us=us,
                                  max_iter=max_iter)
        if not plan.feasible:  # Δ too small (first pass), or a non-convex turn: stop
            break
        gs, sig = _plan_rows(solver, plan)
        costs.append(plan.cost)
        best = (plan, deltas, gs, sig)
        new, near = _next(budget, groups, fixed, deltas, gs, sig, near)
        converged = allocation_change(groups, new, deltas) <= budget.tol
        if converged:
            break
        deltas, xs, us = new, plan.xs, plan.us
    if best is None:  # say why, beside the backend's words
        plan.risk = RiskReport([np.array(d) for d in deltas], boole_bound(groups, deltas),
                               passes=n)
        most = max((float(np.max(d, initial=0.0)) for d in deltas), default=0.0)
        plan.reason = (f"risk budget {budget.total:g}: no plan at its uniform allocation "
                       f"(largest per-row δ {most:.3g}); {plan.reason}")
        return plan
    plan, deltas, gs, sig = best
    plan.risk = report(groups, deltas, gs, sig, passes=n, converged=converged, costs=costs)
    return plan


def shift_allocation(groups, deltas, knots: int) -> list:
    """The allocation moved ``knots`` knots along the horizon (the last knot's δ repeated),
    scaled down where a group's Σ δ would exceed its Δ."""
    out = list(deltas)
    if knots <= 0:
        return out
    for grp in groups:
        for i in grp.index:
            d = deltas[i]
            s = min(knots, len(d) - 1) if len(d) else 0
            out[i] = np.concatenate([d[s:], np.repeat(d[-1:], s, axis=0)]) if s else d
        total = sum(float(out[i].sum()) for i in grp.index)
        if total > grp.total:
            for i in grp.index:
                out[i] = out[i] * (grp.total / total)
    return out


class BudgetTracker:
    """A :class:`~superr.risk.RiskBudget` over an MPC's steps.

    Each step tightens at :attr:`deltas` (the uniform allocation at the warm start on the
    first step), then :meth:`update` makes one allocation pass at the step's plan and
    shifts the allocation with it; :attr:`report` is the last step's
    :class:`~superr.risk.RiskReport` (the allocation it was planned with, its Boole bound,
    the active rows).
    """

    def __init__(self, budget, problem):
        self.budget = budget
        self.groups, self.fixed = budget.layout(problem)
        self.deltas = None
        self._last = None  # (allocation, g, σ, converged) of the last step; report on demand
        self._report = None

    @property
    def report(self) -> RiskReport | None:
        """The last step's :class:`~superr.risk.RiskReport` (made when asked), or None."""
        if self._report is None and self._last is not None:
            deltas, gs, sig, converged = self._last
            self._report = report(self.groups, deltas, gs, sig, passes=1, converged=converged)
        return self._report

    def allocation(self, mpc) -> Allocation:
        """The allocation of this step (made at the MPC's warm start on the first one)."""
        if self.deltas is None:  # (a new run: forget the last one's report too)
            self._last = self._report = None
            gs, sig = rows_at(mpc.solver, mpc.bound, mpc.xs, mpc.us, mpc.p)
            self.deltas = uniform_allocation(self.groups, self.fixed, gs, sig,
                                             self.budget.far_share)[0]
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
            new, _ = _next(self.budget, self.groups, self.fixed, self.deltas, gs, sig, None)
            moved = allocation_change(self.groups, new, self.deltas)
            self._last, self._report = (self.deltas, gs, sig, moved <= self.budget.tol), None
            self.deltas = new
        self.deltas = shift_allocation(self.groups, self.deltas, int(round(mpc.fraction)))
