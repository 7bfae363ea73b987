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


# tol 1e-10 is near rounding: a perturbed solve may stop at its cap (and warn), its u_0
# still within the finite difference's tolerance
@pytest.mark.filterwarnings("ignore::superr.warnings.ConvergenceWarning")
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


def test_a_solve_stopped_at_its_cap_warns_and_a_converged_one_does_not(reference):
    """``Solver.solve`` warns ConvergenceWarning when its SQP stops at ``max_iter`` (the
    plan usable, status "max_iter"); a converged solve and the MPC's capped real-time
    iterations stay silent."""
    import warnings

    from superr.warnings import ConvergenceWarning

    problem, solver, sources, x0 = toy.build("piqp")
    with pytest.warns(ConvergenceWarning, match="cap of 1 iterations"):
        plan = solver.solve(x0, sources=sources, delta=0.1, max_iter=1)
    assert plan.status == "max_iter" and plan.iterations == 1
    with warnings.catch_warnings():
        warnings.simplefilter("error", ConvergenceWarning)
        assert solver.solve(x0).status == "solved"
        mpc = superr.MPC(problem, sources=sources, delta=0.1, qp="piqp")
        for i in range(3):
            r = mpc.step(superr.Estimate(x=x0), t=i * problem.model.dt)
            assert r.status in ("rti", "projected") and r.iterations == mpc.sqp_iter
