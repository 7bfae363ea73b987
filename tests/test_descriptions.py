"""Descriptions vs data: the objects a user hands in are never changed by problems or solves.

Each of the first five tests is one bug of the 0.1 release (issue 10): they failed there.
"""

import copy

import numpy as np
import pytest

import superr
from superr.actions import (
    DifferentialActionModelAbstract,
    IntegratedActionModelEuler,
    LinearToyModel,
)
from superr.constraints import HalfSpace, InputBounds, SphereObstacle
from superr.costs import QuadraticCost
from superr.uncertainty import ObstacleEstimate, Parameters, ProcessNoise, StateEstimate


class CartDynamics(DifferentialActionModelAbstract):
    """ẋ = [v, (u - c v) / m]: one input, two parameters (nu differs from the toy's 2)."""

    def __init__(self):
        super().__init__(2, nu=1, npar=2, p_nominal=[2.0, 0.5])

    def calc(self, data, x, u, p):
        data.xdot[:] = (x[1], (u[0] - p[1] * x[1]) / p[0])

    def calc_diff(self, data, x, u, p):
        self.calc(data, x, u, p)
        m, c = p
        data.fx[:] = ((0.0, 1.0), (0.0, -c / m))
        data.fu[:] = ((0.0,), (1.0 / m,))
        data.fp[:] = ((0.0, 0.0), (-(u[0] - c * x[1]) / m**2, -x[1] / m))


def cart(dt=0.05):
    return IntegratedActionModelEuler(CartDynamics(), dt)


def shared_objects():
    cost = QuadraticCost(Q=1.0, R=1e-2, QT=50.0)
    wall = HalfSpace([0.0, 1.0], 0.8, name="speed")          # x[1] <= 0.8 on both models
    bounds = InputBounds(-2.0, 2.0)                          # scalars: any nu
    sources = [StateEstimate(1e-4), Parameters(1e-3), ProcessNoise(1e-6)]
    return cost, [wall, bounds], sources


def snapshot(*objs):
    return copy.deepcopy([vars(o) for o in objs])


def same(a, b):
    for x, y in zip(a, b, strict=True):
        assert x.keys() == y.keys()
        for k in x:
            if isinstance(x[k], np.ndarray):
                np.testing.assert_array_equal(x[k], y[k])
            elif not isinstance(x[k], list):
                assert x[k] == y[k], k


def solve_pair(pb, x_ref, sources):
    pb.set_reference(x_ref=x_ref)
    s = superr.Solver(pb)
    det = s.solve(np.zeros(2))
    rob = s.solve(np.zeros(2), sources=sources, delta=0.1, xs=det.xs, us=det.us)
    return det, rob


# -- the five bugs ------------------------------------------------------------------------------
def test_one_cost_shared_by_two_problems():
    """0.1: solving the first problem after building the second raised an IndexError."""
    cost = QuadraticCost(R=5e-3, QT=500, x_ref=[1.0, 0.1])
    first = superr.ShootingProblem(LinearToyModel(), 20, cost)
    superr.ShootingProblem(LinearToyModel(), 10, cost)
    alone = superr.ShootingProblem(LinearToyModel(), 20, QuadraticCost(R=5e-3, QT=500,
                                                                       x_ref=[1.0, 0.1]))
    a, b = superr.Solver(first).solve([0.0, 0.1]), superr.Solver(alone).solve([0.0, 0.1])
    assert a.status == "solved"
    np.testing.assert_array_equal(a.us, b.us)


def test_no_predicted_centre_leaks_into_the_next_solve():
    """0.1: ObstacleEstimate(centers=c) moved the user's obstacle for good."""
    ball = SphereObstacle([0.5, 0.2], 0.175, name="ball")
    before = snapshot(ball)
    pb = superr.ShootingProblem(LinearToyModel(), 20, QuadraticCost(R=5e-3, QT=500,
                                                                    x_ref=[1.0, 0.1]), [ball])
    s = superr.Solver(pb)
    plain = s.solve([0.0, 0.1])
    moved = s.solve([0.0, 0.1], sources=[ObstacleEstimate(ball, centers=[0.5, -0.5],
                                                          covs=1e-4)], delta=0.1)
    np.testing.assert_allclose(pb.predicted_centers(ball)[:, 1], -0.5)  # that solve's centres
    again = s.solve([0.0, 0.1])
    np.testing.assert_array_equal(again.us, plain.us)
    assert not np.allclose(moved.us, plain.us)
    np.testing.assert_allclose(pb.predicted_centers(ball), np.tile([0.5, 0.2], (21, 1)))
    same(before, snapshot(ball))


def test_scalar_input_bounds_serve_models_of_any_nu():
    """0.1: InputBounds(-1, 1) bound to nu=1 then failed on nu=2 ('expected 1 entries')."""
    b = InputBounds(-1.0, 1.0)
    one = superr.ShootingProblem(cart(), 10, QuadraticCost(R=1.0), [b])
    two = superr.ShootingProblem(LinearToyModel(), 10, QuadraticCost(R=1.0), [b])
    assert [d.nrows for d in one.constraint_data] == [2]
    assert [d.nrows for d in two.constraint_data] == [4]
    for pb, nu in ((one, 1), (two, 2)):
        g = pb.evaluate_constraints(np.zeros((11, 2)), np.full((10, nu), 1.5))[0].g
        assert g.shape == (10, 2 * nu) and np.allclose(g[:, :nu], 0.5)
    assert b.lower.shape == (1,) and b.nrows == 2
    with pytest.raises(superr.InputError, match="lower"):
        superr.ShootingProblem(LinearToyModel(), 5, None, [InputBounds([-1, -1, -1], 1.0)])


def test_linearize_returns_arrays_the_caller_owns():
    """0.1: a second linearize silently rewrote the first result (views of the buffers)."""
    pb = superr.ShootingProblem(cart(), 8, QuadraticCost(Q=1.0, R=1.0), [InputBounds(-2, 2)])
    us1, us2 = np.full((8, 1), 0.5), np.full((8, 1), -1.5)
    x0 = np.array([0.0, 0.3])
    a = pb.linearize(pb.rollout(x0, us1), us1, pb.model.p_nominal)
    keep = {k: np.copy(getattr(a, k)) for k in ("xs", "us", "Fx", "Fu", "Fp", "gaps", "gx")}
    b = pb.linearize(pb.rollout(x0, us2), us2, pb.model.p_nominal)
    for k, v in keep.items():
        np.testing.assert_array_equal(getattr(a, k), v, err_msg=k)
    assert not np.allclose(a.Fp, b.Fp)


def test_wrongly_sized_estimate_covariance_is_named_as_such():
    """0.1: a wrong Estimate.Sx was reported as 'Sx0' (the source's constructor argument)."""
    pb = superr.ShootingProblem(LinearToyModel(), 10, QuadraticCost(R=1.0, QT=10.0),
                                [InputBounds(-6, 6)])
    mpc = superr.MPC(pb, [StateEstimate(1e-4)], delta=0.1)
    mpc.reset([0.0, 0.0])
    with pytest.raises(superr.ShapeError, match=r"^estimate\.Sx"):
        mpc.step(superr.Estimate(x=[0.0, 0.0], Sx=np.eye(3)))


# -- the rule itself ----------------------------------------------------------------------------
def test_shared_descriptions_interleaved_equal_separate_builds():
    """Two problems (different nu and N) from the same cost, constraints and sources, solved
    interleaved, give exactly what separate builds give; no description changes."""
    cost, cons, sources = shared_objects()
    before = snapshot(cost, *cons, *sources)
    refs = {"toy": [1.0, 0.5], "cart": [1.0, 0.0]}
    a = superr.ShootingProblem(LinearToyModel(0.05), 12, cost, cons)
    b = superr.ShootingProblem(cart(), 7, cost, cons)
    interleaved = []
    for _ in range(2):
        interleaved.append(solve_pair(a, refs["toy"], sources))
        interleaved.append(solve_pair(b, refs["cart"], sources))
    same(before, snapshot(cost, *cons, *sources))
    for i, (model, N, ref) in enumerate(((LinearToyModel(0.05), 12, refs["toy"]),
                                         (cart(), 7, refs["cart"]))):
        c2, cons2, src2 = shared_objects()
        pb = superr.ShootingProblem(model, N, c2, cons2)
        det, rob = solve_pair(pb, ref, src2)
        for got in (interleaved[i], interleaved[i + 2]):
            np.testing.assert_array_equal(got[0].us, det.us)
            np.testing.assert_array_equal(got[1].us, rob.us)
            np.testing.assert_array_equal(got[1].Sx, rob.Sx)
        assert rob.status == "solved" and rob.Su.shape == (N, model.nu, model.nu)


def test_mpc_leaves_its_sources_and_cost_alone():
    cost, cons, sources = shared_objects()
    before = snapshot(cost, *cons, *sources)
    pb = superr.ShootingProblem(LinearToyModel(0.05), 12, cost, cons)
    mpc = superr.MPC(pb, sources, delta=0.1)
    x = np.zeros(2)
    for i in range(5):
        pb.set_reference(x_ref=[1.0, 0.5 - 0.1 * i])
        r = mpc.step(superr.Estimate(x=x, Sx=2e-4 * np.eye(2), Sp=3e-3 * np.eye(2)), t=0.05 * i)
        x = pb.model.step(x, r.u)
    same(before, snapshot(cost, *cons, *sources))
    assert cost.x_ref is None and sources[0].Sigma == 1e-4


def test_problem_set_prediction_checks_its_input():
    ball = SphereObstacle([0.5, 0.2], 0.175, name="ball")
    pb = superr.ShootingProblem(LinearToyModel(), 5, None, [ball])
    with pytest.raises(superr.ShapeError, match="centers"):
        pb.set_prediction(ball, np.zeros((3, 2)))
    with pytest.raises(superr.InputError, match="constraint.*not in the problem"):
        pb.set_prediction(SphereObstacle([0, 0], 1.0, name="other"), np.zeros((6, 2)))
    pb.set_prediction(ball, np.ones((6, 2)))
    np.testing.assert_allclose(pb.predicted_centers(ball), 1.0)
    pb.set_prediction(ball, None)
    np.testing.assert_allclose(pb.predicted_centers(ball)[0], [0.5, 0.2])


def test_raise_on_failure_raises_infeasible_with_the_plan():
    from superr.experiments import toy

    pb, s, src, x0 = toy.build("piqp")
    det = s.solve(x0)
    plan = s.solve(x0, sources=src, delta=0.03, xs=det.xs, us=det.us)
    assert plan.status == "infeasible"   # the toy's lowest feasible δ is 0.049
    with pytest.raises(superr.InfeasibleError) as err:
        s.solve(x0, sources=src, delta=0.03, xs=det.xs, us=det.us, raise_on_failure=True)
    assert err.value.result.status == "infeasible" and err.value.problem is pb
    assert s.solve(x0, raise_on_failure=True).feasible
