"""Risk budgets: Boole's bound by Monte Carlo, the allocations' sums, errors, CLI, how-to."""

from pathlib import Path

import numpy as np
import pytest

import superr
from superr import cli
from superr.estimate import Estimate
from superr.experiments import toy
from superr.experiments.report import wilson_interval
from superr.risk import (
    Allocation,
    RiskBudget,
    iterative_allocation,
    shift_allocation,
    uniform_allocation,
)
from superr.risk.allocation import Group, active_rows, margin_risk
from superr.tightening import allocated_back_offs, constraint_back_offs

HOWTO_RISK = Path(__file__).resolve().parents[1] / "docs" / "howto-risk.md"
BUDGET = 0.6  # a plan from Δ 0.49 (Boole, uniform) or 0.14 (Hunter, iterative) on


@pytest.fixture(scope="module")
def toy_setup():
    problem, solver, sources, x0 = toy.build()
    det = solver.solve(x0)
    return problem, solver, sources, x0, det


@pytest.fixture(scope="module")
def budget_plans(toy_setup):
    _, solver, sources, x0, det = toy_setup
    return {a: solver.solve(x0, sources=sources, delta=RiskBudget(BUDGET, a), xs=det.xs,
                            us=det.us) for a in ("uniform", "iterative")}


@pytest.mark.parametrize("allocation", ["uniform", "iterative"])
def test_boole_bound_holds_on_the_toy_by_monte_carlo(budget_plans, allocation):
    plan = budget_plans[allocation]
    assert plan.feasible and plan.delta == BUDGET
    r = plan.risk
    assert r.total <= BUDGET * (1 + 1e-12)
    assert 0.0 < r.estimate["plan"] <= r.bound["plan"] * (1 + 1e-9)
    n = 3000
    s = toy.evaluate(plan, n, seed=5, workers=1, progress=False)
    fails = n - s["successes"]
    lo, _ = wilson_interval(fails, n, confidence=0.999)
    # P(any row violated at any knot) ≤ Σ Φ(g/σ) ≤ Σ δ ≤ Δ: the data must not refute it
    assert lo <= r.estimate["plan"] <= BUDGET
    assert fails > 0  # (the rows are uncertain: the bound is not met trivially)


def test_iterative_allocation_is_cheaper_than_uniform(budget_plans):
    uni, ira = budget_plans["uniform"], budget_plans["iterative"]
    assert ira.cost < uni.cost
    assert ira.risk.converged and ira.risk.passes >= 2
    assert all(b <= a + 1e-9 for a, b in zip(ira.risk.costs, ira.risk.costs[1:], strict=False))


def test_every_tightened_row_holds_at_its_own_delta(toy_setup, budget_plans):
    problem, solver, *_ = toy_setup
    plan = budget_plans["iterative"]
    lin = solver.linearize(plan.xs, plan.us, plan.p)
    betas = allocated_back_offs(lin.cons, problem.knots, problem.constraints, plan.Sx,
                                plan.Su, plan.Se, plan.risk.allocation)
    for cv, b in zip(lin.cons, betas, strict=True):
        assert np.all(cv.g + b <= 1e-6)
    assert any(a.any() for a in plan.risk.active)


def test_an_allocation_of_one_delta_is_the_float_delta(toy_setup, budget_plans):
    problem, solver, *_ = toy_setup
    plan = budget_plans["uniform"]
    lin = solver.linearize(plan.xs, plan.us, plan.p)
    args = (lin.cons, problem.knots, problem.constraints, plan.Sx, plan.Su, plan.Se)
    same = [np.full(cv.g.shape, 0.07) for cv in lin.cons]
    for a, b in zip(allocated_back_offs(*args, same), constraint_back_offs(*args, 0.07),
                    strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-15)
    assert solver.solve(np.array(toy.SETTINGS["x0"]), delta=0.1).risk is None


def test_iterative_passes_never_exceed_the_budget(rng):
    grp = [Group("plan", 0.05, [0, 1])]
    d = [np.full((10, 2), 0.05 / 40), np.full((10, 2), 0.05 / 40)]
    for _ in range(50):
        g = [rng.normal(-0.02, 0.02, (10, 2)) for _ in range(2)]
        s = [np.abs(rng.normal(0.01, 0.005, (10, 2))) for _ in range(2)]
        s[0][0] = 0.0  # rows without variance
        act = [active_rows(gi, si, di) for gi, si, di in zip(g, s, d, strict=True)]
        new, _ = iterative_allocation(grp, d, g, s)
        assert sum(x.sum() for x in new) <= 0.05 * (1 + 1e-12)
        for a, old, nw in zip(act, d, new, strict=True):
            assert np.all(nw[a] >= old[a] * (1 - 1e-12)) and np.all(nw[~a] <= old[~a] + 1e-18)
        assert all(np.all(x > 0) for x in new)
        d = shift_allocation(grp, new, 1)
        assert sum(x.sum() for x in d) <= 0.05 * (1 + 1e-12)


def test_uniform_gives_far_rows_the_negligible_share():
    grp = [Group("plan", 0.1, [0])]
    g = [np.array([[-1.0], [-0.001], [-0.002], [-0.5]])]
    s = [np.array([[0.01], [0.01], [0.01], [0.0]])]
    d, near = uniform_allocation(grp, [None], g, s, far_share=1e-3)
    eta = 1e-3 * 0.1 / 4
    np.testing.assert_allclose(d[0][[0, 3], 0], eta)
    np.testing.assert_allclose(d[0][[1, 2], 0], (0.1 - 2 * eta) / 2)
    assert d[0].sum() == pytest.approx(0.1)
    assert near[0].tolist() == [False, True, True, False]
    assert margin_risk(np.array([0.0]), np.array([1.0]))[0] == pytest.approx(0.5)


def test_a_too_small_budget_is_infeasible(toy_setup):
    _, solver, sources, x0, det = toy_setup
    plan = solver.solve(x0, sources=sources, delta=RiskBudget(0.05), xs=det.xs, us=det.us)
    assert plan.status == "infeasible" and not plan.feasible
    assert "risk budget 0.05" in plan.reason and not plan.risk.converged
    with pytest.raises(superr.InfeasibleError):
        solver.solve(x0, sources=sources, delta=RiskBudget(0.05, "uniform"), xs=det.xs,
                     us=det.us, raise_on_failure=True)


@pytest.mark.parametrize("bad", [0.0, 1.0, 1.5, -0.1, float("nan"), "x", None])
def test_a_budget_outside_zero_one_is_an_input_error(bad):
    with pytest.raises(superr.InputError, match="budget"):
        RiskBudget(bad)
    with pytest.raises(superr.InputError, match=r"budget\['walls'\]"):
        RiskBudget({"walls": bad})


def test_a_group_naming_an_unknown_constraint_is_an_input_error(toy_setup):
    problem, solver, sources, x0, _ = toy_setup
    with pytest.raises(superr.InputError, match="budget.*corridor.*'walls'"):
        solver.solve(x0, sources=sources, delta=RiskBudget({"walls": 0.1}))
    with pytest.raises(superr.InputError, match="budget.*'obstacle0'"):
        superr.MPC(problem, sources, delta=RiskBudget({("corridor", "obstacle0"): 0.1}))
    with pytest.raises(superr.InputError, match="budget.*one group"):
        solver.solve(x0, sources=sources, delta=RiskBudget({"corridor": 0.1,
                                                            ("corridor", "obstacle"): 0.1}))
    with pytest.raises(superr.InputError, match="allocation"):
        RiskBudget(0.1, "greedy")
    with pytest.raises(superr.InputError, match="delta.*RiskBudget"):
        solver.solve(x0, sources=sources, delta={"corridor": 0.1})


def test_a_budget_per_constraint_leaves_the_others_untightened(toy_setup):
    problem, solver, sources, x0, det = toy_setup
    plan = solver.solve(x0, sources=sources, delta=RiskBudget({"corridor": 0.3,
                                                               "obstacle": 0.3}, "uniform"),
                        xs=det.xs, us=det.us)
    assert plan.feasible and set(plan.risk.bound) == {"corridor", "obstacle"}
    assert all(v <= 0.3 * (1 + 1e-12) for v in plan.risk.bound.values())
    assert np.all(plan.risk.allocation[2] == 0.5)  # inputs: in no group, δ 0.5


@pytest.mark.parametrize("bound,feedback", [("hunter", False), ("hunter", True),
                                            ("boole", False)])
def test_mpc_with_a_budget_keeps_every_step_within_it(toy_setup, bound, feedback):
    problem, _, sources, x0, _ = toy_setup
    mpc = superr.MPC(problem, sources, delta=RiskBudget(BUDGET, "iterative", bound=bound),
                     feedback=feedback)
    assert superr.MPC(problem, sources, delta=0.1).risk is None
    x = x0.copy()
    for _ in range(6):
        r = mpc.step(Estimate(x=x))
        assert r.status in ("rti", "converged", "soft")
        assert mpc.risk.report.total <= BUDGET * (1 + 1e-9)
        assert mpc.risk.report.method == bound
        x = r.xs[1]  # (the plant: the nominal model)
    assert isinstance(mpc.delta, Allocation)


def _rc(argv) -> int:
    """``superr`` exit status (argparse's own errors exit through SystemExit)."""
    try:
        return cli.main(argv)
    except SystemExit as exc:
        return exc.code


def test_cli_budget_route_and_its_errors(tmp_path, capsys):
    for argv in (["--budget", "1.5"], ["--budget", "0"], ["--allocation", "iterative"],
                 ["--budget", "0.5", "--allocation", "greedy"], ["--bound", "boole"],
                 ["--budget", "0.5", "--bound", "bonferroni"], ["--variant", "wide"],
                 ["--budget", "0.1", "--variant", "narrow"]):
        assert _rc(["toy", *argv, "--out", str(tmp_path), "--quiet"]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("superr: error:"), err
    rc = cli.main(["toy", "--budget", str(BUDGET), "--allocation", "iterative", "--trials",
                   "200", "--workers", "1", "--quiet", "--out", str(tmp_path)])
    out = capsys.readouterr().out
    assert rc == 0 and "iterative" in out and "per-row δ=0.5" in out and "Boole" in out
    assert "--bound hunter" in out


def test_howto_risk_blocks_run():
    from test_howto import run_blocks

    error = run_blocks(HOWTO_RISK)
    if error:
        pytest.fail(error)
