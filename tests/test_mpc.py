"""MPC (Algorithm 1): closed loop, shifting, fallbacks, gains on the quadrotor, fast racetrack."""

import numpy as np
import pytest

import superr
from superr.actions import LinearToyModel
from superr.constraints import HalfSpace, InputBounds
from superr.costs import QuadraticCost
from superr.mpc import MPC
from superr.qp.base import QPBackend, QPResult
from superr.uncertainty import Parameters, StateEstimate


def toy_mpc(sources=(), delta=0.1, qp="piqp", **kw):
    m = LinearToyModel(0.01)
    cons = [HalfSpace([[0, 1], [0, -1]], [0.2, 0.0]), InputBounds(-6, 6)]
    pb = superr.ShootingProblem(m, 20, QuadraticCost(Q=1.0, R=5e-3, QT=500, x_ref=[1, 0.1]), cons)
    return MPC(pb, sources, delta=delta, qp=qp, **kw)


def test_closed_loop_reaches_target_and_keeps_constraints():
    mpc = toy_mpc([StateEstimate(1e-5), Parameters(1e-3)])
    x = np.array([0.0, 0.1])
    mpc.reset(x)
    m = mpc.problem.model
    for i in range(150):
        r = mpc.step(superr.Estimate(x=x), t=i * m.dt)
        assert r.status == "rti"  # one real-time iteration, QP solved, no slack
        assert np.all(np.abs(r.u) <= 6 + 1e-6)
        x = m.step(x, r.u)
        assert 0.0 <= x[1] <= 0.2
    assert np.linalg.norm(x - [1, 0.1]) < 0.02
    assert all(np.all(b >= 0) for b in r.backoffs) and max(np.max(b) for b in r.backoffs) > 0


def test_shift_moves_one_knot_or_interpolates():
    mpc = toy_mpc()
    pb = mpc.problem
    us = np.tile([1.0, 0.5], (20, 1))
    xs = pb.rollout([0.0, 0.1], us)
    xs1, us1 = pb.shift(xs, us, pb.model.p_nominal)
    np.testing.assert_allclose(xs1[:-1], xs[1:])
    np.testing.assert_allclose(xs1[-1], pb.model.step(xs[-1], us[-1]))
    np.testing.assert_allclose(us1, us)
    xs_h, _ = pb.shift(xs, us, pb.model.p_nominal, fraction=0.5)
    np.testing.assert_allclose(xs_h[:-1], 0.5 * (xs[:-1] + xs[1:]))


def test_shift_from_linearisation_predicts_the_simulated_knot(rng):
    """The tail of the linearisation predicts f(x_N, u_{N-1}) after a step: exact for the
    linear toy, second-order accurate for the quadrotor."""
    mpc = toy_mpc()
    pb = mpc.problem
    us = rng.normal(size=(20, 2))
    xs = pb.rollout([0.0, 0.1], us)
    lin = pb.linearize(xs, us, pb.model.p_nominal)
    xs2, us2 = xs + 1e-2 * rng.normal(size=xs.shape), us + 1e-2 * rng.normal(size=us.shape)
    a = pb.shift(xs2, us2, pb.model.p_nominal, lin=lin)[0]
    b = pb.shift(xs2, us2, pb.model.p_nominal)[0]
    np.testing.assert_allclose(a, b, atol=1e-13)
    from superr.actions.quadrotor import QuadrotorModel
    from superr.experiments.closed_loop import hover_state

    m = QuadrotorModel(0.025)
    qp_ = superr.ShootingProblem(m, 5, QuadraticCost(R=1e-6, u_ref=m.hover_input()))
    u = np.tile(m.hover_input() + [30.0, -20.0, 10.0, 0.0], (5, 1))
    xs = qp_.rollout(hover_state([0, 0, 1]), u)
    lin = qp_.linearize(xs, u, m.p_nominal)
    for eps in (1e-2, 1e-3):
        dx = eps * rng.normal(size=(6, 12))
        xs2, u2 = m.state.integrate_batch(xs, dx), u + 100 * eps * rng.normal(size=u.shape)
        a = qp_.shift(xs2, u2, m.p_nominal, lin=lin)[0][-1]
        b = qp_.shift(xs2, u2, m.p_nominal)[0][-1]
        assert np.linalg.norm(m.state.difference(a, b)) < 50 * eps**2


class BrokenBackend(QPBackend):
    name = "broken"

    def solve(self, *a, **k):
        return QPResult("failed", info="always fails")


def test_failed_qp_never_crashes_the_loop():
    # infeasible tightening: the back-offs exceed the corridor -> soft fallback
    mpc = toy_mpc([StateEstimate(1e-2)], delta=0.01)
    x = np.array([0.0, 0.1])
    mpc.reset(x)
    r = mpc.step(superr.Estimate(x=x), t=0.0)
    assert r.status == "soft" and r.relaxed and not r.fallback
    assert np.all(np.isfinite(r.u))
    # a backend that always fails -> the shifted previous plan is used
    mpc = toy_mpc()
    mpc.reset(x)
    prev_u1 = mpc.us[1].copy()
    mpc.xs, mpc.us = mpc.problem.shift(mpc.xs, mpc.us, mpc.p)
    mpc.solver.backend = BrokenBackend()
    mpc.solver._soft = {k: (mpc.solver.soft(k)[0], BrokenBackend()) for k in ("state", "all")}
    r = mpc.step(superr.Estimate(x=x), t=0.01)
    assert r.status == "shifted" and r.fallback
    np.testing.assert_allclose(r.u, prev_u1)


def test_input_back_offs_are_given_up_before_the_limits():
    """Huge parameter uncertainty: tightened input bounds cross -> soft_inputs, |u| <= 6."""
    m = LinearToyModel(0.01)
    pb = superr.ShootingProblem(m, 20, QuadraticCost(Q=1.0, R=5e-3, QT=500, x_ref=[1, 0.1]),
                                [InputBounds(-6, 6)])
    mpc = MPC(pb, [Parameters(50.0)], delta=0.01)
    x = np.array([0.0, 0.1])
    mpc.reset(x)
    seen = set()
    for i in range(30):
        r = mpc.step(superr.Estimate(x=x), t=i * m.dt)
        seen.add(r.status)
        assert np.all(np.abs(r.u) <= 6 + 1e-6)
        x = m.step(x, r.u)
    assert "soft_inputs" in seen and "shifted" not in seen


def test_mpc_rejects_bad_input():
    mpc = toy_mpc()
    with pytest.raises(superr.ShapeError, match="estimate.x"):
        mpc.step(superr.Estimate(x=[0, 0.1, 3]))
    # no reset: the first step warm-starts itself (Algorithm 1), and is the command
    u = mpc.step(superr.Estimate(x=[0, 0.1]))
    np.testing.assert_array_equal(np.asarray(u), u.u)
    assert mpc.problem.model.step([0, 0.1], u).shape == (2,)
    with pytest.raises(superr.ShapeError, match="estimate.x"):
        mpc.step(superr.Estimate(x=[0, 0.1, 3]))
    with pytest.raises(superr.InputError, match="control_dt"):
        toy_mpc(control_dt=0.5)
    with pytest.raises(superr.InputError, match="delta"):
        toy_mpc(delta=0.0)


def test_quadrotor_gains_match_finite_difference_of_first_input():
    from superr.actions.quadrotor import QuadrotorModel
    from superr.experiments.closed_loop import hover_state, table1_weights

    m = QuadrotorModel(0.05)
    W = table1_weights()
    pb = superr.ShootingProblem(m, 6, QuadraticCost(Q=W, QT=W, R=1e-6, u_ref=m.hover_input(),
                                                    x_ref=hover_state([0.0, 0.0, 1.0])))
    # full steps: near the optimum they converge fastest, and the FD needs tight solves
    s = superr.Solver(pb, tol=1e-12, feedback=True, line_search=False)
    x0 = hover_state([0.02, -0.01, 0.99])
    plan = s.solve(x0, sources=[Parameters(1e-6)], delta=0.4, max_iter=30)
    assert plan.status == "solved"
    h = 1e-5
    fd = np.zeros((4, 12))
    for i in range(12):
        e = np.zeros(12)
        e[i] = h
        up = s.solve(m.state.integrate(x0, e), xs=plan.xs, us=plan.us, max_iter=30)
        dn = s.solve(m.state.integrate(x0, -e), xs=plan.xs, us=plan.us, max_iter=30)
        assert up.status == dn.status == "solved"
        fd[:, i] = (up.us[0] - dn.us[0]) / (2 * h)
    # Gauss-Newton gains: exact up to second-order dynamics terms, small near hover
    np.testing.assert_allclose(plan.K[0], fd, rtol=0.02, atol=0.02 * np.abs(fd).max())


@pytest.mark.parametrize("method", ["D-MPC", "PS-MPC", "SuperR-MPC"])
def test_racetrack_segment_fast_mode(method):
    from superr.experiments import racetrack as rt

    spec = rt.specs(trials=1, seed=4, methods=[method], settings={"T": 0.8})[0]
    out = rt.trial(spec)
    assert out["success"], out["outcome"]
    assert out["steps"] == 80
    assert out["iteration_ms"] > 0
    if method == "D-MPC":
        assert out["sensitivity_ms"] == 0.0
    else:
        assert out["sensitivity_ms"] > 0.0
