"""Hunter's bound: against Monte Carlo of correlated Gaussians, Boole, the sources' cross-knot
structure (Monte Carlo of the toy's rollouts), the allocations' budgets, errors."""

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy import integrate
from scipy.sparse.csgraph import minimum_spanning_tree
from scipy.stats import norm

import superr
from superr.experiments import toy
from superr.experiments.report import wilson_interval
from superr.risk import RiskBudget, iterative_allocation, uniform_allocation
from superr.risk.allocation import Group, joint_bound, plan_rows
from superr.risk.bounds import hunter_bound, max_spanning_tree, orthant, thresholds
from superr.risk.structure import GroupRows, group_rows
from superr.uncertainty import (
    Contribution,
    JointEstimate,
    ObstacleEstimate,
    Parameters,
    ProcessNoise,
    StateEstimate,
    UncertaintySource,
)
from superr.uncertainty.base import PropagationContext


def _rows(V, u=None):
    V = np.asarray(V, float)
    u = np.zeros(len(V)) if u is None else u
    return GroupRows(V, u, np.sqrt(np.sum(V * V, 1) + u), np.arange(len(V)), [(len(V), 1)])


def _structure(rng, n, rank):
    """Rows driven by a few common factors plus their own noise (as the toy's knots are)."""
    common = rng.normal(size=(n, rank)) * rng.uniform(0.2, 3.0, size=(1, rank))
    common = np.cumsum(common, axis=0) / np.sqrt(np.arange(1, n + 1))[:, None]  # drift
    return np.hstack([common, np.diag(rng.uniform(0.05, 1.0, n))])


def test_orthant_matches_numerical_integration():
    for h, k, r in [(0.5, 1.2, 0.3), (2.0, 2.5, 0.95), (1.0, 3.0, -0.6), (0.0, 0.0, 0.0),
                    (1.7, 1.7, 0.9999)]:
        def f(z, k=k, r=r):
            return norm.pdf(z) * norm.sf((k - r * z) / np.sqrt(1 - r * r))

        exact = integrate.quad(f, h, np.inf, epsabs=1e-14, epsrel=1e-11)[0]
        got = float(orthant(h, k, r))
        assert got <= exact + 1e-13 and got == pytest.approx(exact, rel=1e-6, abs=1e-12)
    assert float(orthant(1.0, 1.0, -1.0)) == 0.0
    assert float(orthant(1.0, 1.0, 1.0)) == pytest.approx(norm.sf(1.0), rel=1e-4)


def test_max_spanning_tree_has_the_largest_weight(rng):
    for n in (2, 5, 12):
        W = rng.uniform(0.01, 1.0, (n, n))
        W = np.triu(W, 1) + np.triu(W, 1).T
        i, j = max_spanning_tree(W)
        assert len(i) == n - 1
        ref = -minimum_spanning_tree(-W).toarray().sum()
        assert W[i, j].sum() == pytest.approx(ref, rel=1e-12)


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**31 - 1), n=st.integers(2, 12), rank=st.integers(1, 3),
       level=st.floats(0.005, 0.2))
def test_hunter_bounds_the_monte_carlo_union_and_stays_below_boole(seed, n, rank, level):
    rng = np.random.default_rng(seed)
    rows = _rows(_structure(rng, n, rank))
    delta = level * rng.uniform(0.3, 1.0, n)
    t = thresholds(delta)
    rho = rows.correlation(np.arange(n))
    H = hunter_bound(t, rho, p=delta)
    m = 200_000
    z = rng.normal(size=(m, rows.V.shape[1])) @ rows.V.T / rows.sigma
    union = float(np.mean(np.any(z > t, axis=1)))
    se = np.sqrt(union * (1 - union) / m)
    assert union - 4 * se - 1e-4 <= H <= delta.sum() * (1 + 1e-12)
    if n == 2:  # two events: Hunter's bound is the union itself
        assert H == pytest.approx(delta.sum() - float(orthant(t[0], t[1], rho[0, 1])), rel=1e-12)


def test_unknown_structure_falls_back_towards_boole(rng):
    V = _structure(rng, 8, 2)
    t = thresholds(np.full(8, 0.02))
    known = hunter_bound(t, _rows(V).correlation(np.arange(8)))
    share = np.sum(V * V, 1)  # the same σ, half of it from a source without structure
    part = _rows(V / np.sqrt(2), share / 2)
    loose = hunter_bound(t, part.correlation(np.arange(8)))
    alone = hunter_bound(t, _rows(0 * V, share).correlation(np.arange(8)))
    assert known < loose <= 0.16 * (1 + 1e-12) and alone == pytest.approx(0.16, rel=1e-9)


@pytest.mark.parametrize("feedback", [False, True])
def test_factors_give_every_sources_own_contribution(feedback):
    problem, solver, _, x0 = toy.build()
    s2 = superr.Solver(problem, feedback=True) if feedback else solver
    plan = s2.solve(x0, sources=[Parameters(2e-3)], delta=0.2)
    lin = s2.linearize(plan.xs, plan.us, plan.p)
    K = plan.K if feedback else None
    ctx = PropagationContext(problem, lin.xs, lin.us, lin.p, lin.Fx, lin.Fu, lin.Fp, K)
    obstacle = problem.constraints[1]
    sources = [StateEstimate(2e-5), StateEstimate(3e-5, closed_loop=True), Parameters(2e-3),
               JointEstimate(2e-5, 2e-3, Sxp=[[1e-6, 0.0], [0.0, 2e-6]]), ProcessNoise(2e-6),
               ProcessNoise(2e-6, propagate=False), ProcessNoise(3e-6, closed_loop=True),
               ObstacleEstimate(obstacle, covs=1e-4)]
    for b in s2.bind(sources):
        f = b.source.knot_factor(ctx, b.data)
        c = b.source.contribute(ctx, b.data)
        if c.Sx is not None:
            np.testing.assert_allclose(f.Lx @ np.swapaxes(f.Lx, 1, 2), c.Sx, atol=1e-14)
        if c.Su is not None:
            np.testing.assert_allclose(f.Lu @ np.swapaxes(f.Lu, 1, 2), c.Su, atol=1e-12)
        for con, S in c.Se.items():
            np.testing.assert_allclose(f.Le[con] @ np.swapaxes(f.Le[con], 1, 2), S, atol=1e-15)


def test_cross_knot_covariance_matches_the_toys_rollouts():
    problem, solver, sources, x0 = toy.build()
    det = solver.solve(x0)
    plan = solver.solve(x0, sources=sources, delta=0.1, xs=det.xs, us=det.us)
    lin = solver.linearize(plan.xs, plan.us, plan.p)
    L = np.concatenate([f.Lx for f in solver.knot_factors(lin, solver.bind(sources))], axis=2)
    n = 20000
    paths = np.asarray(toy.rollout_chunk({"seed": 3, "n": n, "us": plan.us.tolist(),
                                          "keep_paths": True})["paths"])
    y = paths[:, :, 1] - paths[:, :, 1].mean(0)
    mc = y.T @ y / (n - 1)
    model = L[:, 1] @ L[:, 1].T  # Cov(y_k, y_l) of every pair of knots
    sd = np.sqrt(np.outer(np.diag(model), np.diag(model)))
    off = np.abs(mc - model)[1:, 1:] / np.maximum(sd[1:, 1:], 1e-300)
    assert off.max() < 5.0 / np.sqrt(n)  # (correlations' standard error ≈ 1/√n)
    i, j = 10, 15
    assert model[i, j] / sd[i, j] > 0.9  # the knots' errors are nearly one event


def _random_group(rng, n):
    V = _structure(rng, n, 2) * 0.01
    rows = _rows(V)
    g = -rng.uniform(0.0, 3.0, n) * rows.sigma
    g[rng.uniform(size=n) < 0.2] = -1.0  # far rows
    return rows, [g.reshape(n, 1)], [rows.sigma.reshape(n, 1)]


@pytest.mark.parametrize("total", [0.05, 0.2])
def test_allocations_never_exceed_the_budget_under_hunter(rng, total):
    grp = [Group("plan", total, [0])]
    for _ in range(8):
        rows, gs, sig = _random_group(rng, 15)
        d, near = uniform_allocation(grp, [None], gs, sig, rows=[rows])
        b = joint_bound(grp, d, sig, [rows])["plan"]
        if near[0].sum() > 1:
            assert b <= total * (1 + 1e-9) and b == pytest.approx(total, rel=2e-3)
            assert d[0].sum() > total  # Hunter's share is larger than Boole's
        for _ in range(5):
            d, _ = iterative_allocation(grp, d, gs, sig, rows=[rows])
            assert joint_bound(grp, d, sig, [rows])["plan"] <= total * (1 + 1e-9)
            gs = [g + rng.normal(0.0, 0.1, g.shape) * s for g, s in zip(gs, sig, strict=True)]


def test_a_bad_bound_is_an_input_error():
    for bad in ("bonferroni", None, 3):
        with pytest.raises(superr.InputError, match=r"bound.*hunter, boole"):
            RiskBudget(0.1, bound=bad)


def test_a_subclass_that_overrides_contribute_has_no_factor():
    class Scaled(Parameters):
        def contribute(self, ctx, data):
            c = super().contribute(ctx, data)
            return Contribution(2 * c.Sx, 2 * c.Su)

    problem, solver, _, x0 = toy.build()
    det = solver.solve(x0)
    lin = solver.linearize(det.xs, det.us, det.p)
    f = solver.knot_factors(lin, solver.bind([Scaled(2e-3), Parameters(2e-3)]))
    assert f[0] is None and f[1] is not None


class _Drift(UncertaintySource):
    """A plugin: per-knot covariance only (its cross-knot structure unknown)."""

    name = "drift"

    def contribute(self, ctx, data):
        return Contribution(Sx=np.arange(ctx.N + 1)[:, None, None] * 1e-7 * np.eye(2))


@pytest.fixture(scope="module")
def toy_setup():
    problem, solver, sources, x0 = toy.build()
    return problem, solver, sources, x0, solver.solve(x0)


def test_a_plugin_without_structure_is_named_and_bounded_conservatively(toy_setup):
    problem, solver, sources, x0, det = toy_setup
    srcs = [*sources, _Drift()]
    plan = solver.solve(x0, sources=srcs, delta=RiskBudget(0.4, "uniform"), xs=det.xs,
                        us=det.us)
    assert plan.feasible and plan.risk.unknown == ["drift"] and plan.risk.method == "hunter"
    budget = RiskBudget(0.3)
    groups, _ = budget.layout(problem)
    lin = solver.linearize(plan.xs, plan.us, plan.p)
    bound = solver.bind(srcs)
    _, sig = plan_rows(problem, lin.cons, plan.Sx, plan.Su, plan.Se)
    full, names = group_rows(problem, lin, solver.knot_factors(lin, bound, plan.K),
                             [b.name for b in bound], list(plan.contributions.values()), groups)
    assert names == ["drift"]
    d = plan.risk.allocation
    with_plugin = joint_bound(groups, d, sig, full)["plan"]
    known = full[0]
    as_known = [GroupRows(np.hstack([known.V, np.sqrt(known.u)[:, None]]), 0 * known.u,
                          known.sigma, known.knot, known.shapes)]  # (fully correlated drift)
    assert joint_bound(groups, d, sig, as_known)["plan"] <= with_plugin
    assert with_plugin <= plan.risk.boole["plan"] * (1 + 1e-12)


@pytest.mark.parametrize("bound", ["hunter", "boole"])
def test_the_bound_holds_on_the_toy_by_monte_carlo(toy_setup, bound):
    _, solver, sources, x0, det = toy_setup
    budget = 0.2 if bound == "hunter" else 0.6
    for allocation in ("uniform", "iterative"):
        plan = solver.solve(x0, sources=sources, delta=RiskBudget(budget, allocation,
                                                                  bound=bound),
                            xs=det.xs, us=det.us)
        r = plan.risk
        assert plan.feasible and r.method == bound and r.total <= budget * (1 + 1e-9)
        assert r.total <= sum(r.boole.values()) * (1 + 1e-12)
        n = 3000
        fails = n - toy.evaluate(plan, n, seed=7, workers=1, progress=False)["successes"]
        lo, _ = wilson_interval(fails, n, confidence=0.999)
        assert fails > 0 and lo <= sum(r.estimate.values()) <= r.total * (1 + 1e-9)
