"""Risk stated once: joint chance-constraint budgets and their allocation over rows and knots.

``superr.RiskBudget(0.05)`` is accepted wherever a per-row δ is (``Solver.solve``,
``MPC``): "the probability that the plan violates any constraint at any knot is at most
0.05" (Hunter's bound by default, Boole's with ``bound="boole"``).
:mod:`superr.risk.allocation` has the maths (budgets, the uniform and iterative
allocations) as free functions, :mod:`superr.risk.bounds` the two union bounds,
:mod:`superr.risk.structure` the rows' joint Gaussian across knots and
:mod:`superr.risk.joint` the allocations under Hunter's bound; :mod:`superr.risk.passes`
runs them inside a solve and across MPC steps.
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
    joint_bound,
    margin_risk,
    uniform_allocation,
)
from .bounds import BOUNDS, hunter_bound, orthant
from .passes import BudgetTracker, fit_allocation, shift_allocation, solve_budget

__all__ = [
    "ALLOCATIONS",
    "BOUNDS",
    "check_risk",
    "Allocation",
    "BudgetTracker",
    "RiskBudget",
    "RiskReport",
    "allocation_change",
    "boole_bound",
    "fit_allocation",
    "hunter_bound",
    "iterative_allocation",
    "joint_bound",
    "margin_risk",
    "orthant",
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
