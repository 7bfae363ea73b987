"""SQP / QP backends: same optimum everywhere, KKT optimality, infeasibility, gains."""

import numpy as np
import pytest
from scipy.optimize import minimize

import superr
from superr.actions import LinearToyModel
from superr.constraints import HalfSpace, InputBounds
from superr.costs import QuadraticCost
from superr.experiments import toy
from superr.qp import available_backends
from superr.uncertainty import Parameters, ProcessNoise, StateEstimate


@pytest.fixture(scope="module")
def reference():
    problem, solver, sources, x0 = toy.build("piqp")
    return solver.solve(x0), x0


@pytest.mark.parametrize("qp", available_backends() + ["qpsolvers:piqp"])
def test_every_backend_reaches_the_same_d_to_optimum(qp, reference):
    ref, x0 = reference
    problem, solver, _, _ = toy.build(qp)
    plan = solver.solve(x0)
    assert plan.status == "solved", qp
    assert plan.cost == pytest.approx(ref.cost, rel=1e-6)
    np.testing.assert_allclose(plan.us, ref.us, atol=2e-4)
    np.testing.assert_allclose(plan.xs, ref.xs, atol=1e-6)


def test_d_to_optimum_is_a_local_optimum_of_the_nlp(reference):
    """Independent check: SLSQP on the single-shooting NLP from our solution stays there."""
    ref, x0 = reference
    problem, _, _, _ = toy.build()

    def J(v):
        us = v.reshape(-1, 2)
        return problem.cost_value(problem.rollout(x0, us), us)

    def g(v):
        us = v.reshape(-1, 2)
        return -np.concatenate([c.g.ravel() for c in
                                problem.evaluate_constraints(problem.rollout(x0, us), us)])

    res = minimize(J, ref.us.ravel(), constraints=[{"type": "ineq", "fun": g}], method="SLSQP",
                   options={"ftol": 1e-12, "maxiter": 200})
    assert res.fun == pytest.approx(ref.cost, rel=1e-5)
    assert ref.cost <= res.fun * (1 + 1e-7)
    assert problem.max_violation(ref.xs, ref.us) < 1e-8


def test_superr_to_is_more_conservative_and_consistent(reference):
    ref, x0 = reference
    problem, solver, sources, _ = toy.build()
    plan = solver.solve(x0, sources=sources, delta=0.1, xs=ref.xs, us=ref.us)
    assert plan.status == "solved"
    assert plan.cost > ref.cost
    # every constraint row holds with its back-off (the fixed point is consistent)
    for cv, beta in zip(problem.evaluate_constraints(plan.xs, plan.us), plan.backoffs,
                        strict=True):
        assert np.all(cv.g + beta <= 1e-7)
    # per-source contributions add up to the total
    tot = sum(c.Sx for c in plan.contributions.values() if c.Sx is not None)
    np.testing.assert_allclose(tot, plan.Sx, atol=1e-15)
    assert set(plan.contributions) == {"state_estimate", "parameters", "process_noise"}
    # back-offs grow as delta shrinks
    p2 = solver.solve(x0, sources=sources, delta=0.06, xs=ref.xs, us=ref.us)
    assert np.all(p2.backoffs[0] >= plan.backoffs[0] - 1e-12)


def test_delta_half_is_deterministic(reference):
    ref, x0 = reference
    problem, solver, sources, _ = toy.build()
    plan = solver.solve(x0, sources=sources, delta=0.5)
    assert plan.cost == pytest.approx(ref.cost, rel=1e-9)


def test_too_strict_delta_reports_infeasible(reference):
    ref, x0 = reference
    problem, solver, sources, _ = toy.build()
    plan = solver.solve(x0, sources=sources, delta=0.01, xs=ref.xs, us=ref.us)
    assert plan.status == "infeasible" and not plan.feasible
    d = toy.lowest_feasible_delta(solver, x0, sources, ref)
    assert 0.045 <= d <= 0.052


def test_per_constraint_delta_overrides_default():
    m = LinearToyModel(0.01)
    up = HalfSpace([0, 1], 0.2, delta=0.01)
    lo = HalfSpace([0, -1], 0.0)
    pb = superr.ShootingProblem(m, 10, QuadraticCost(R=1e-3, QT=100, x_ref=[0.5, 0.19]), [up, lo])
    s = superr.Solver(pb)
    plan = s.solve([0, 0.1], sources=[StateEstimate(1e-5)], delta=0.4)
    from superr.tightening import chance_factor

    sig = np.sqrt(plan.Sx[1:, 1, 1])
    np.testing.assert_allclose(plan.backoffs[0][:, 0], chance_factor(0.01) * sig, rtol=1e-9)
    np.testing.assert_allclose(plan.backoffs[1][:, 0], chance_factor(0.4) * sig, rtol=1e-9)


def test_gains_match_finite_difference_of_first_input():
    """K_0 from COMPUTEGAINS equals d u_0*/d x_0 of the solved problem (active bounds incl.)."""
    m = LinearToyModel(0.05)
    pb = superr.ShootingProblem(m, 8, QuadraticCost(Q=[1.0, 2.0], R=0.1, QT=50, x_ref=[1.0, 0.5]),
                                [InputBounds([-3.0, -1.0], [3.0, 0.8])])
    s = superr.Solver(pb, tol=1e-10)
    x0 = np.array([0.1, -0.2])
    plan = s.solve(x0, sources=[Parameters(1e-3)], delta=0.4, max_iter=5)
    from superr.gains import active_input_rows, compute_gains

    lin = pb.linearize(plan.xs, plan.us, plan.p)
    duals = s.structure.constraint_duals(plan.qp.z)
    act = active_input_rows(pb, lin, duals)
    assert any(a is not None for a in act), "the test wants an active bound"
    K = compute_gains(lin.Fx, lin.Fu, lin.Hxx, lin.Huu, act)
    h = 1e-5
    fd = np.zeros((2, 2))
    for i in range(2):
        e = np.zeros(2)
        e[i] = h
        up = s.solve(x0 + e, xs=plan.xs, us=plan.us).us[0]
        dn = s.solve(x0 - e, xs=plan.xs, us=plan.us).us[0]
        fd[:, i] = (up - dn) / (2 * h)
    np.testing.assert_allclose(K[0], fd, atol=1e-5)


def test_solver_and_problem_reject_bad_input():
    problem, solver, sources, x0 = toy.build()
    with pytest.raises(superr.ShapeError, match=r"x0: expected shape \(2,\)"):
        solver.solve([0, 0, 0])
    with pytest.raises(superr.InputError, match="x0"):
        solver.solve([np.nan, 0.1])
    with pytest.raises(superr.InputError, match="delta"):
        solver.solve(x0, sources=sources, delta=0.0)
    with pytest.raises(superr.InputError, match="delta"):
        solver.solve(x0, sources=sources, delta=0.7)
    with pytest.raises(superr.UnknownNameError, match="qp: expected one of .*piqp"):
        superr.Solver(problem, qp="gurobi9000")
    with pytest.raises(ValueError, match="source"):
        solver.solve(x0, sources=["no_such_source"], delta=0.1)
    with pytest.raises(superr.CovarianceError, match="Sx0: expected a positive semi-definite"):
        solver.solve(x0, sources=[StateEstimate(np.diag([1e-3, -1e-3]))], delta=0.1)
    with pytest.raises(superr.CovarianceError, match="Sp: expected a symmetric"):
        solver.solve(x0, sources=[Parameters([[1e-3, 1e-4], [0, 1e-3]])], delta=0.1)
    with pytest.raises(superr.ShapeError, match="SQ"):
        solver.solve(x0, sources=[ProcessNoise(np.eye(3))], delta=0.1)
    with pytest.raises(superr.InputError, match="sources\\[0\\]"):
        solver.solve(x0, sources=[object()], delta=0.1)
    with pytest.raises(superr.ShapeError, match="xs"):
        solver.solve(x0, xs=np.zeros((3, 2)))
    with pytest.raises(superr.InputError, match="N"):
        superr.ShootingProblem(problem.model, 0)
    with pytest.raises(superr.InputError, match="radius"):
        superr.constraints.SphereObstacle([0, 0], -1.0)
    with pytest.raises(superr.InputError, match="lower"):
        InputBounds(1.0, -1.0)
    for exc in (superr.ShapeError, superr.CovarianceError, superr.UnknownNameError):
        assert issubclass(exc, ValueError) and issubclass(exc, superr.SuperrError)


@pytest.mark.parametrize("closed", [False, True])
def test_paper_sources_in_one_call_equal_their_own_contribute(closed):
    """The paper's three sources computed in one compiled call give each source's own
    ``contribute`` to the bit (open loop and with gains), in order, beside another source
    (a second process noise, computed by its own ``contribute``); a subclass is never fused."""
    import superr.solver as S
    from superr.experiments import racetrack as rt
    from superr.experiments.closed_loop import build_mpc

    mpc = build_mpc("SuperR-MPC", rt.walls(), N=8, dt=0.025, control_dt=0.01, delta=0.02,
                    Sp=5e-4 * np.eye(4))

    class MyNoise(ProcessNoise):
        pass

    solver, pb = mpc.solver, mpc.problem
    extra = solver.bind([ProcessNoise(1e-5 * np.eye(12)), MyNoise(2e-5 * np.eye(12))])
    bound = mpc.bound[:2] + extra[:1] + mpc.bound[2:] + extra[1:]
    xs = pb.rollout(mpc.problem.model.state.zero() + np.r_[np.zeros(2), 1.0, np.zeros(10)],
                    np.tile(pb.model.hover_input(), (8, 1)))
    lin = solver.linearize(xs, np.tile(pb.model.hover_input(), (8, 1)), pb.model.p_nominal)
    K = solver.gains(lin, None, solver.structure) if closed else None
    fused, totals = S._paper_contributions(lin, bound, K)
    assert [c is None for c in fused] == [False, False, False, True, True]  # 2nd noise
    assert totals is None  # other sources: the solver sums
    ctx = superr.uncertainty.PropagationContext(pb, lin.xs, lin.us, lin.p, lin.Fx, lin.Fu,
                                                lin.Fp, K)
    for c, b in zip(fused, bound, strict=True):
        if c is None:
            continue
        ref = b.source.contribute(ctx, b.data)
        for part in ("Sx", "Su"):
            a, r = getattr(c, part), getattr(ref, part)
            assert (a is None and r is None) or np.array_equal(a, r), (b.name, part)
    u = solver.uncertainty(lin, bound, 0.02, K)
    S.__dict__["_paper_contributions"], keep = (lambda *a: None), S._paper_contributions
    try:
        ref = solver.uncertainty(lin, bound, 0.02, K)  # every source's own contribute
    finally:
        S._paper_contributions = keep
    assert list(u.contributions) == list(ref.contributions) and len(u.contributions) == 5
    assert np.array_equal(u.Sx, ref.Sx) and np.array_equal(u.Su, ref.Su)
    for a, r in zip(u.backoffs, ref.backoffs, strict=True):
        assert np.array_equal(a, r)


def _quadrotor_plan(closed):
    """The quadrotor MPC (N 8) linearised at hover, with gains if ``closed``."""
    from superr.experiments import racetrack as rt
    from superr.experiments.closed_loop import build_mpc

    mpc = build_mpc("SuperR-MPC", rt.walls(), N=8, dt=0.025, control_dt=0.01, delta=0.02,
                    Sp=5e-4 * np.eye(4))
    solver, pb = mpc.solver, mpc.problem
    us = np.tile(pb.model.hover_input(), (8, 1))
    xs = pb.rollout(pb.model.state.zero() + np.r_[np.zeros(2), 1.0, np.zeros(10)], us)
    lin = solver.linearize(xs, us, pb.model.p_nominal)
    K = solver.gains(lin, None, solver.structure) if closed else None
    return mpc, lin, K


def _general_uncertainty(solver, lin, bound, K):
    """:meth:`Solver.uncertainty` with every source's own ``contribute`` (nothing fused)."""
    import superr.solver as S

    S.__dict__["_paper_contributions"], keep = (lambda *a: None), S._paper_contributions
    try:
        return solver.uncertainty(lin, bound, 0.02, K)
    finally:
        S._paper_contributions = keep


@pytest.mark.parametrize("closed", [False, True])
def test_fused_sums_and_checks_equal_the_general_path(closed):
    """With only the paper's sources bound (any of them, in any order), the kernel's summed
    Σ^x (added in bound order), Σ^u and value check give what the solver's own loop gives,
    to the bit: the contributions, their labels, the sums (the source's own array when it
    is alone) and the back-offs."""
    import itertools

    import superr.solver as S

    mpc, lin, K = _quadrotor_plan(closed)
    solver = mpc.solver
    for r in (1, 2, 3):
        for bound in itertools.permutations(mpc.bound, r):
            bound = list(bound)
            assert S._paper_contributions(lin, bound, K)[1] is not None  # all fused
            u, ref = solver.uncertainty(lin, bound, 0.02, K), _general_uncertainty(
                solver, lin, bound, K)
            assert list(u.contributions) == list(ref.contributions)
            for c, rc in zip(u.contributions.values(), ref.contributions.values(),
                             strict=True):
                for part in ("Sx", "Su"):
                    a, b = getattr(c, part), getattr(rc, part)
                    assert (a is None and b is None) or np.array_equal(a, b)
            for part in ("Sx", "Su"):
                a, b = getattr(u, part), getattr(ref, part)
                assert (a is None and b is None) or np.array_equal(a, b), (r, part)
                alone = [getattr(c, part) for c in u.contributions.values()
                         if getattr(c, part) is not None]
                assert (len(alone) == 1) == (a is not None and a is alone[0])
            assert u.Se == {} and ref.Se == {}
            for a, b in zip(u.backoffs, ref.backoffs, strict=True):
                assert np.array_equal(a, b)


@pytest.mark.parametrize("bad", [np.nan, -1.0])
def test_fused_check_names_the_failing_source_as_the_general_path(bad):
    """A covariance the kernel's check rejects (non-finite, a negative diagonal) raises the
    general path's error, naming the same source; the description stays untouched."""
    mpc, lin, K = _quadrotor_plan(True)
    solver = mpc.solver
    bound = solver.bind([b.source for b in mpc.bound])
    Sp = bound[1].data.Sigma.copy()
    Sp[1, 1] = bad
    bound[1].data.Sigma = Sp
    errors = []
    for run in (solver.uncertainty, lambda *a: _general_uncertainty(solver, *a[:2], a[3])):
        with pytest.raises(superr.CovarianceError) as e:
            run(lin, bound, 0.02, K)
        errors.append(str(e.value))
    assert errors[0] == errors[1] and "parameters" in errors[0]
    assert np.isfinite(mpc.bound[1].source.Sigma).all()
