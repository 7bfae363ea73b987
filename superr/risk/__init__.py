"""Risk stated once: joint chance-constraint budgets and their allocation over rows and knots.

``superr.RiskBudget(0.05)`` is accepted wherever a per-row δ is (``Solver.solve``,
``MPC``): "the probability that the plan violates any constraint at any knot is at most
0.05" (Boole's bound). :mod:`superr.risk.allocation` has the maths (budgets, the uniform
and iterative allocations, the bound) as free functions; :mod:`superr.risk.passes` runs
them inside a solve and across MPC steps.
"""

from ..exceptions import InputError
from ..validation import check_delta
from .allocation import (
    ALLOCATIONS,
    Allocation,
    RiskBudget,
    RiskReport,
    allocation_change,
    boole_bound,
    iterative_allocation,
    margin_risk,
    uniform_allocation,
)
from .passes import BudgetTracker, shift_allocation, solve_budget

__all__ = [
    "ALLOCATIONS",
    "check_risk",
    "Allocation",
    "BudgetTracker",
    "RiskBudget",
    "RiskReport",
    "allocation_change",
    "boole_bound",
    "iterative_allocation",
    "margin_risk",
    "shift_allocation",
    "solve_budget",
    "uniform_allocation",
]


def check_risk(name: str, delta):
    """A solve's risk argument: a :class:`RiskBudget` or an :class:`Allocation` as given,
    else a per-row δ checked to (0, 0.5]."""
    if isinstance(delta, (RiskBudget, Allocation)):
        return delta
    try:
        return check_delta(name, delta)
    except InputError:
        raise InputError(name, "a per-row risk, a float in (0, 0.5], or a superr.RiskBudget",
                         repr(delta)) from None
