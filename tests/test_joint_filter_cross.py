"""The joint UKF's cross-covariance against Monte Carlo of its own errors (issue 23).

On the paper's toy (eq. 28: ``x⁺ = x + dt (A x + B(p) u)``, affine in ``(x, p)`` for a
fixed input), the joint state–parameter UKF is exact, so over independent runs (truth
drawn from the filter's prior, noise as the filter models it) its errors
``(x̂ − x, p̂ − p)`` are N(0, P_aug). The tests check that

- the filter's reported ``P_aug`` (with its cross block ``Σxp``) is the empirical
  covariance of its errors, by the likelihood-ratio test of a covariance (known zero mean:
  ``M (tr S − log det S − d) → χ²(d(d+1)/2)``, ``S`` the whitened sample covariance) at
  level 1e-3, and that the same test refutes ``P_aug`` with ``Σxp`` dropped;
- propagating those errors through a planned trajectory (rollouts of the truth and of the
  estimate under the plan's inputs) has the covariance
  :class:`~superr.uncertainty.JointEstimate` predicts from the filter's blocks, and not the
  one of :class:`~superr.uncertainty.StateEstimate` + :class:`~superr.uncertainty.Parameters`.

Fixed seed; a few thousand filter steps in all.
"""

import numpy as np
import pytest
from scipy.stats import chi2, norm

import superr
from superr.actions import LinearToyModel
from superr.costs import QuadraticCost
from superr.estimation import JointUKF, PositionMeasurement
from superr.uncertainty import JointEstimate, Parameters, StateEstimate
from superr.uncertainty.base import PropagationContext

LEVEL = 1e-3  # significance of every test below (deterministic seed: passes or fails)
RUNS, STEPS, DT = 300, 6, 0.05
X0, P0 = np.array([0.0, 0.1]), np.diag([1e-3, 1e-3])
SP0 = np.diag([4e-2, 4e-2])
Q, R = 1e-6 * np.eye(2), 1e-4 * np.eye(2)
U = np.array([3.0, 2.0])  # the input while the filter runs (u[1] excites p)


def lr_statistic(errors, S0):
    """``M (tr S − log det S − d)`` of zero-mean samples (M, d) against covariance ``S0``:
    χ²(d(d+1)/2) when the samples are N(0, S0)."""
    M, d = errors.shape
    W = np.linalg.solve(np.linalg.cholesky(S0), errors.T).T
    S = W.T @ W / M
    return M * (np.trace(S) - np.linalg.slogdet(S)[1] - d)


def mean_statistic(errors, S0):
    """``M w̄ᵀ w̄`` of the whitened sample mean: χ²(d) for N(0, S0) samples."""
    W = np.linalg.solve(np.linalg.cholesky(S0), errors.T).T
    w = W.mean(axis=0)
    return len(W) * float(w @ w)


def without_cross(P, n):
    """``P`` with its off-diagonal blocks (the first ``n`` coordinates against the rest)
    set to zero."""
    P = P.copy()
    P[:n, n:] = 0.0
    P[n:, :n] = 0.0
    return P


@pytest.fixture(scope="module")
def runs():
    """``(model, truths (M, 4), estimates (M, 4), P_aug)`` of ``RUNS`` joint-UKF runs."""
    model = LinearToyModel(DT)
    p0 = model.p_nominal.copy()
    meas = PositionMeasurement([0, 1], R)
    rng = np.random.default_rng(23)
    d = model.create_data()
    truth, est, Ps = np.empty((RUNS, 4)), np.empty((RUNS, 4)), []
    for i in range(RUNS):
        x, p = rng.multivariate_normal(X0, P0), rng.multivariate_normal(p0, SP0)
        f = JointUKF(model, Q, X0, P0, p0, SP0, meas, param_rw=0.0)
        for _ in range(STEPS):
            model.calc(d, x, U, p)
            x = d.xnext + rng.multivariate_normal(np.zeros(2), Q)
            f.step(U, z=x + rng.multivariate_normal(np.zeros(2), R))
        truth[i], est[i] = np.r_[x, p], f.x_aug
        Ps.append(f.P_aug)
    # (affine system: the filter's covariance does not depend on the data)
    np.testing.assert_allclose(Ps[-1], Ps[0], rtol=1e-9, atol=1e-15)
    return model, truth, est, Ps[0]


def test_the_filters_joint_covariance_is_its_errors_covariance(runs):
    _, truth, est, P = runs
    E = est - truth
    corr = P[0, 2] / np.sqrt(P[0, 0] * P[2, 2])
    assert corr > 0.5  # the case worth testing: strongly correlated state and p errors
    d = E.shape[1]
    assert lr_statistic(E, P) < chi2.ppf(1 - LEVEL, d * (d + 1) // 2)
    assert mean_statistic(E, P) < chi2.ppf(1 - LEVEL, d)
    # the cross block entry by entry, each within its sampling error (Bonferroni over 4)
    S = E.T @ E / len(E)
    z = norm.ppf(1 - LEVEL / 8)
    se = np.sqrt((P ** 2 + np.outer(np.diag(P), np.diag(P))) / len(E))
    assert np.all(np.abs(S[:2, 2:] - P[:2, 2:]) < z * se[:2, 2:]), (S[:2, 2:], P[:2, 2:])
    # the same samples refute the covariance without its cross term
    assert lr_statistic(E, without_cross(P, 2)) > 10 * chi2.ppf(1 - LEVEL, d * (d + 1) // 2)
    assert np.max(np.abs(S[:2, 2:]) / se[:2, 2:]) > 2 * z


def test_propagated_filter_errors_match_the_cross_term(runs):
    model, truth, est, P = runs
    N = 20
    problem = superr.ShootingProblem(model, N, QuadraticCost(R=1e-2, QT=1.0, x_ref=(1, 0.1)))
    x_hat, p_hat = est.mean(axis=0)[:2], est.mean(axis=0)[2:]
    us = superr.Solver(problem).solve(x_hat, p_hat).us  # the planned inputs
    assert np.ptp(us[:, 1]) > 0.1  # (a plan, not a constant input)
    # each run: the truth and the estimate rolled out under the plan's inputs
    dX = np.array([problem.rollout(t[:2], us, t[2:]) - problem.rollout(e[:2], us, e[2:])
                   for t, e in zip(truth, est, strict=True)])  # (M, N+1, 2)
    xs = problem.rollout(x_hat, us, p_hat)
    lin = problem.linearize(xs, us, p_hat)
    ctx = PropagationContext(problem, xs, us, p_hat, lin.Fx, lin.Fu, lin.Fp, None)

    def predicted(source):
        return source.contribute(ctx, source.create_data(problem)).Sx

    joint = predicted(JointEstimate(P[:2, :2], P[2:, 2:], P[:2, 2:]))
    indep = predicted(StateEstimate(P[:2, :2])) + predicted(Parameters(P[2:, 2:]))
    bound = chi2.ppf(1 - LEVEL / 3, 3)  # three knots, 2-D: df 3 each
    for k in (1, 10, N):
        assert lr_statistic(dX[:, k], joint[k]) < bound, k
    for k in (10, N):  # (at knot 1 the parameters have barely acted yet)
        assert lr_statistic(dX[:, k], indep[k]) > 5 * bound, k
    # what the cross term changes: the predicted variance of x at the end of the plan
    # (here it removes more than half of it: the plan's inputs make Π and Ψ Σxp cancel)
    assert abs(np.log(joint[N][0, 0] / indep[N][0, 0])) > np.log(1.5)
