"""The caches of the hot path (made once, checked again when what they depend on changes)."""

from __future__ import annotations

import numpy as np
import pytest

import superr
from superr.actions import LinearToyModel
from superr.constraints import CylinderWall
from superr.costs import QuadraticCost
from superr.uncertainty import Parameters, StateEstimate


def _toy_problem(N=5, constraints=()):
    return superr.ShootingProblem(LinearToyModel(), N, QuadraticCost(R=5e-3, QT=500,
                                                                     x_ref=[1.0, 0.1]),
                                  list(constraints))


def test_toy_jacobians_follow_p_and_a_replaced_or_changed_a():
    m = LinearToyModel()
    b = m.create_batch_data(3)
    xs, us = np.ones((3, 2)), np.arange(6.0).reshape(3, 2)

    def fresh(p):
        d = m.differential
        return np.eye(2) + m.dt * d.A, m.dt * d.B(p), xs + m.dt * (xs @ d.A.T + us @ d.B(p).T)

    for p in ([0.1, 0.25], [0.3, -0.2], [0.3, -0.2]):
        m.calc_diff_batch(b, xs, us, np.array(p))
        Fx, Fu, xn = fresh(p)
        assert np.array_equal(b.Fx[0], Fx) and np.array_equal(b.Fu[2], Fu)
        assert np.array_equal(b.xnext, xn)
    m.differential.A[0, 0] = 0.7  # changed in place
    m.calc_diff_batch(b, xs, us, np.array([0.3, -0.2]))
    assert np.array_equal(b.Fx[1], fresh([0.3, -0.2])[0])
    m.differential.A = np.diag([0.5, 0.5])  # replaced
    m.calc_batch(b, xs, us, np.array([0.3, -0.2]))
    assert np.array_equal(b.xnext, fresh([0.3, -0.2])[2])


def test_source_covariance_is_checked_again_when_it_changes():
    pb = _toy_problem()
    src = StateEstimate(np.diag([1e-4, 2e-4]))
    d1, d2 = src.create_data(pb), src.create_data(pb)
    assert np.array_equal(d1.Sigma, np.diag([1e-4, 2e-4])) and d1.Sigma is not d2.Sigma
    src.Sigma[1, 1] = -1.0  # changed in place: the next binding checks it again
    with pytest.raises(superr.CovarianceError, match="Sx0"):
        src.create_data(pb)
    s = Parameters(2e-3)
    assert np.array_equal(s.create_data(pb).Sigma, 2e-3 * np.eye(2))
    s.Sigma = 3e-3
    assert np.array_equal(s.create_data(pb).Sigma, 3e-3 * np.eye(2))


@pytest.mark.parametrize("velocity", [None, (0.5, -0.25)])
def test_obstacle_centres_follow_the_horizon_start(velocity):
    wall = CylinderWall([0.5, 0.2], 0.1, velocity=velocity)
    pb = _toy_problem(constraints=[wall])
    d = pb.data_of(wall)
    for t0 in (0.0, 0.3, 0.3, 1.7):
        pb.set_time(t0)
        c = wall.centers(d, d.knots)
        assert np.array_equal(c, wall.center_at(t0 + d.knots * d.dt))


def test_a_non_finite_sum_names_the_source_that_made_it():
    from superr.solver import Solver
    from superr.uncertainty.base import Contribution, UncertaintySource

    class Nan(UncertaintySource):
        name = "nan_source"

        def contribute(self, ctx, data):
            S = np.zeros((ctx.N + 1, 2, 2))
            S[2, 1, 1] = np.nan
            return Contribution(Sx=S)

    pb = _toy_problem()
    s = Solver(pb)
    with pytest.raises(superr.CovarianceError, match="nan_source: Sx"):
        s.solve([0.0, 0.1], sources=[StateEstimate(1e-4), Nan()], delta=0.1)


@pytest.mark.parametrize("kernels", ["numpy", "numba"])
def test_violation_read_off_a_linearisation(kernels):
    """A plan's violation from its final linearisation is the one evaluated afresh."""
    from superr import kernels as kn
    from superr.experiments import toy

    if kernels == "numba" and not kn.numba_available():
        pytest.skip("numba not installed")
    rng = np.random.default_rng(4)
    with kn.use_kernels(kernels):
        problem, solver, sources, x0 = toy.build()
        us = 3.0 * rng.normal(size=(problem.N, problem.model.nu))
        xs = problem.rollout(x0, us) + 0.05 * rng.normal(size=(problem.N + 1, 2))
        p = problem.model.p_nominal
        lin = problem.linearize(xs, us, p)
        assert problem.violation_at(lin) == pytest.approx(problem.violation(xs, us, p),
                                                          rel=1e-12, abs=1e-15)
        plan = solver.solve(x0, sources=sources, delta=0.1)
        assert plan.violation == pytest.approx(problem.violation(plan.xs, plan.us, plan.p),
                                               rel=1e-12, abs=1e-15)


def test_consecutive_knots_read_as_views_others_gathered():
    """evaluate_constraints gives every constraint its own knots' rows (a slice when they
    are consecutive, a gather otherwise): the values of an explicit gather."""
    from superr.constraints import HalfSpace, InputBounds

    cons = [HalfSpace([0.0, 1.0], 0.2), HalfSpace([1.0, 0.0], 2.0, knots=[2, 5, 7]),
            InputBounds(-3.0, 3.0), InputBounds(-2.0, 2.0, knots=[1, 2, 3])]
    pb = _toy_problem(8, cons)
    rng = np.random.default_rng(2)
    xs, us = rng.normal(size=(9, 2)), rng.normal(size=(8, 2))
    got = pb.evaluate_constraints(xs, us)
    for c, d, cv in zip(pb.constraints, pb.constraint_data, got, strict=True):
        ref = c.evaluate(d, xs[d.knots], us[d.knots] if c.uses_input else None)
        np.testing.assert_array_equal(cv.g, ref.g)
        assert len(cv.g) == len(d.knots)
