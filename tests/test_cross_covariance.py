"""The state-parameter cross term (JointEstimate): Monte Carlo of a linear system, the
filter hands it over, and bad blocks are named."""

import numpy as np
import pytest

import superr
from superr.actions import LinearToyModel
from superr.costs import QuadraticCost
from superr.estimation import JointUKF, PositionMeasurement
from superr.uncertainty import JointEstimate, Parameters, StateEstimate
from superr.uncertainty.base import PropagationContext


@pytest.fixture(scope="module")
def linear():
    model = LinearToyModel(0.01)
    problem = superr.ShootingProblem(model, 20, QuadraticCost(R=1e-2, QT=1.0, x_ref=(1, 0)))
    us = np.tile([3.0, 2.0], (20, 1))
    x0, p = np.array([0.0, 0.1]), model.p_nominal.copy()
    xs = problem.rollout(x0, us, p)
    lin = problem.linearize(xs, us, p)
    ctx = PropagationContext(problem, xs, us, p, lin.Fx, lin.Fu, lin.Fp, None)
    A = np.array([[1.0, 0.2, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.8, 0.0, 1.0, 0.0],
                  [0.0, -0.9, 0.0, 0.4]])
    J = A @ np.diag([1e-3, 1e-3, 2e-2, 2e-2]) @ A.T  # strongly correlated x0 and p errors
    return problem, ctx, x0, p, us, J


def _contribution(source, problem, ctx):
    return source.contribute(ctx, source.create_data(problem))


def test_cross_term_matches_monte_carlo_of_a_linear_system(linear, rng):
    problem, ctx, x0, p, us, J = linear
    c = _contribution(JointEstimate(J[:2, :2], J[2:, 2:], J[:2, 2:]), problem, ctx)
    n = 6000
    draws = rng.multivariate_normal(np.r_[x0, p], J, size=n)
    finals = np.array([problem.rollout(d[:2], us, d[2:])[[5, 20]] for d in draws])  # (n, 2, 2)
    for j, k in enumerate((5, 20)):
        S_mc = np.cov(finals[:, j].T)
        S = c.Sx[k]
        se = np.sqrt((np.outer(np.diag(S), np.diag(S)) + S ** 2) / n)  # sampling error
        assert np.all(np.abs(S_mc - S) < 4.5 * se), (k, S_mc, S)
    # without the cross term the prediction is refuted by the same samples
    indep = (_contribution(StateEstimate(J[:2, :2]), problem, ctx).Sx[20]
             + _contribution(Parameters(J[2:, 2:]), problem, ctx).Sx[20])
    S_mc = np.cov(finals[:, 1].T)
    se = np.sqrt((np.outer(np.diag(S_mc), np.diag(S_mc)) + S_mc ** 2) / n)
    assert np.max(np.abs(S_mc - indep) / se) > 10.0


def test_without_a_cross_term_it_is_the_two_sources_summed(linear):
    problem, ctx, *_, J = linear
    c = _contribution(JointEstimate(J[:2, :2], J[2:, 2:]), problem, ctx)
    s = (_contribution(StateEstimate(J[:2, :2]), problem, ctx).Sx
         + _contribution(Parameters(J[2:, 2:]), problem, ctx).Sx)
    np.testing.assert_allclose(c.Sx, s, rtol=1e-12, atol=1e-18)


def test_bad_blocks_are_named(linear):
    problem, *_, J = linear
    with pytest.raises(superr.ShapeError, match="Sxp"):
        JointEstimate(J[:2, :2], J[2:, 2:], np.zeros((3, 2))).create_data(problem)
    with pytest.raises(superr.CovarianceError, match=r"\[\[Sx, Sxp\]"):
        JointEstimate(J[:2, :2], J[2:, 2:], np.ones((2, 2))).create_data(problem)
    with pytest.raises(superr.InputError, match="Sp"):
        JointEstimate(J[:2, :2], None)


def test_the_joint_ukf_hands_its_cross_covariance_to_the_mpc(linear):
    problem, _, x0, p, _, J = linear
    ukf = JointUKF(problem.model, 1e-6, x0, 1e-4, p, 1e-2, PositionMeasurement([0], 1e-4))
    for _ in range(5):
        est = ukf.step(np.array([3.0, 2.0]), z=np.array([0.01]))
    assert est.Sxp is not None and np.any(est.Sxp != 0)
    np.testing.assert_array_equal(est.Sxp, ukf.P_aug[:2, 2:])
    source = JointEstimate(J[:2, :2], J[2:, 2:])
    mpc = superr.MPC(problem, [source], delta=0.1, feedback=False)
    mpc.step(est)
    np.testing.assert_allclose(mpc.bound[0].data.Sxp, est.Sxp)
