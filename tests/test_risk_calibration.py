"""Joint budgets of 0.1 and 0.05 on the toy's wide variant: plans for both allocations, their
bounds, the cheaper iterative plan, and Monte Carlo of the rollouts against the budget."""

import pytest

import superr
from superr import cli
from superr.experiments import toy
from superr.experiments.report import wilson_interval
from superr.risk import RiskBudget

N_ROLLOUTS = 2000


@pytest.fixture(scope="module")
def wide():
    problem, solver, sources, x0 = toy.build(variant="wide")
    return problem, solver, sources, x0, solver.solve(x0)


def _violations(plan, variant, seed=3):
    s = toy.evaluate(plan, N_ROLLOUTS, seed=seed, workers=1, progress=False, variant=variant)
    return N_ROLLOUTS - s["successes"], s


def test_the_wide_variant_is_the_toy_with_a_smaller_obstacle(wide):
    problem, *_ = wide
    obstacle = problem.constraints[1]
    assert obstacle.name == "obstacle" and float(obstacle.radius) == 0.125
    paper, *_ = toy.build()
    assert float(paper.constraints[1].radius) == toy.SETTINGS["radius"] == 0.175
    assert toy.variant_settings("wide") == {**toy.SETTINGS, "radius": 0.125}
    assert toy.variant_settings() == toy.variant_settings("paper") == toy.SETTINGS


def test_the_deterministic_plan_violates_what_the_budget_keeps(wide):
    _, _, _, _, det = wide
    fails, s = _violations(det, "wide")
    lo, _ = wilson_interval(fails, N_ROLLOUTS, confidence=0.999)
    assert lo > 0.3 and s["obstacle_failures"] == fails  # (it grazes the obstacle)


@pytest.mark.parametrize("budget", [0.1, 0.05])
def test_both_allocations_keep_the_budget_on_the_wide_variant(wide, budget):
    _, solver, sources, x0, det = wide
    plans = {a: solver.solve(x0, sources=sources, delta=RiskBudget(budget, a), xs=det.xs,
                             us=det.us) for a in ("uniform", "iterative")}
    for a, plan in plans.items():
        r = plan.risk
        assert plan.feasible, (a, plan.reason)
        assert r.total <= budget * (1 + 1e-9) and r.method == "hunter"
        assert r.total < r.boole["plan"]  # (Boole's Σδ alone would not keep it)
        assert plan.cost > det.cost and r.active[1].any()  # the obstacle's rows bind
        fails, _ = _violations(plan, "wide")
        lo, _ = wilson_interval(fails, N_ROLLOUTS, confidence=0.999)
        # P(any row violated at any knot) ≤ Hunter's bound ≤ Δ: the data must not refute it
        assert lo <= budget, (a, fails / N_ROLLOUTS)
        assert fails > 0
    assert plans["iterative"].cost <= plans["uniform"].cost


def test_rollouts_run_in_the_variants_geometry(wide):
    _, solver, sources, x0, det = wide
    plan = solver.solve(x0, sources=sources, delta=RiskBudget(0.1), xs=det.xs, us=det.us)
    in_wide, _ = _violations(plan, "wide")
    in_paper, s = _violations(plan, None)  # the paper's larger obstacle lies across its path
    assert in_paper > 5 * in_wide and s["obstacle_failures"] > 0.5 * N_ROLLOUTS


def test_an_unknown_variant_is_an_input_error(wide):
    _, _, _, _, det = wide
    with pytest.raises(superr.InputError, match="variant: expected one of 'paper', 'wide'"):
        toy.build(variant="narrow")
    with pytest.raises(superr.InputError, match="variant.*'narrow'"):
        toy.evaluate(det, 10, seed=0, workers=1, progress=False, variant="narrow")


def test_cli_calibrates_the_wide_variant(tmp_path, capsys):
    rc = cli.main(["toy", "--variant", "wide", "--budget", "0.1", "--allocation", "both",
                   "--trials", "300", "--workers", "1", "--quiet", "--out", str(tmp_path)])
    out = capsys.readouterr().out
    assert rc == 0 and "--variant wide --budget 0.1" in out
    rows = {ln.split()[0] + (ln.split()[2] if ln.startswith("budget") else ""): ln.split()
            for ln in out.splitlines() if ln.startswith(("D-TO", "per-row", "budget"))}
    assert set(rows) == {"D-TO", "per-row", "budgetuniform", "budgetiterative"}
    for a in ("uniform", "iterative"):
        assert rows[f"budget{a}"][3] == "solved" and float(rows[f"budget{a}"][5]) <= 0.1
    assert float(rows["budgetiterative"][4]) <= float(rows["budgetuniform"][4])
    assert (tmp_path / "toy_0_300_auto" / "budget_wide").is_dir()
