"""Tests of the constant-velocity obstacle tracker: horizon prediction against Monte Carlo,
static targets, NEES consistency and input validation."""

import numpy as np
import pytest
from scipy.stats import chi2

import superr
from superr.estimation import ObstacleTracker, constant_velocity_model


def _tracker_with_history(dim=3, q=0.5, seed=0):
    """A tracker whose covariance has position-velocity correlation from a few updates."""
    rng = np.random.default_rng(seed)
    tr = ObstacleTracker(dim, meas_cov=5e-3, accel_psd=q, x0_pos=np.zeros(dim))
    pos, vel = np.zeros(dim), np.r_[1.0, -0.5, 0.2][:dim]
    for _ in range(5):
        pos = pos + 0.05 * vel
        tr.step(0.05, pos + rng.normal(0, np.sqrt(5e-3), dim))
    return tr


@pytest.mark.parametrize("dim", [2, 3])
def test_predict_horizon_matches_monte_carlo(dim):
    tr = _tracker_with_history(dim)
    N, dt, M = 20, 0.05, 20000
    centres, covs = tr.predict_horizon(N, dt)
    assert centres.shape == (N + 1, dim) and covs.shape == (N + 1, dim, dim)
    rng = np.random.default_rng(1)
    F, Q = constant_velocity_model(dim, dt, tr.accel_psd)
    s = rng.multivariate_normal(tr.mean, tr.cov, size=M)
    LQ = np.linalg.cholesky(Q)
    for k in range(N + 1):
        emp_mean, emp_cov = s[:, :dim].mean(0), np.cov(s[:, :dim].T)
        C = covs[k]
        assert np.linalg.norm(emp_cov - C) / np.linalg.norm(C) < 0.04, k
        se = np.sqrt(np.diag(C) / M)
        assert np.all(np.abs(emp_mean - centres[k]) < 5 * se), k
        s = s @ F.T + rng.standard_normal((M, 2 * dim)) @ LQ.T
    # the covariance grows along the horizon, and repeated predict() gives the same answer
    assert np.all(np.diff([np.trace(c) for c in covs]) > 0)
    for _ in range(N):
        tr.predict(dt)
    np.testing.assert_allclose(tr.position, centres[-1], atol=1e-12)
    np.testing.assert_allclose(tr.position_cov, covs[-1], rtol=1e-10, atol=1e-15)


def test_static_target_within_a_few_sigma():
    rng = np.random.default_rng(2)
    truth = np.array([0.75, 0.1, 1.0])
    R = 5e-3 * np.eye(3)
    for tr in (ObstacleTracker.static(truth + 0.1, meas_cov=R),
               ObstacleTracker(3, R, accel_psd=1e-8, x0_pos=truth + 0.1)):
        for _ in range(200):
            tr.step(0.02, truth + rng.multivariate_normal(np.zeros(3), R))
        err, S = tr.position - truth, tr.position_cov
        assert err @ np.linalg.solve(S, err) < chi2.ppf(0.999, 3)
        assert np.all(np.sqrt(np.diag(S)) < 0.01)  # ~ sqrt(5e-3 / 200) = 5 mm
        assert np.linalg.norm(tr.mean[3:]) < 0.05
        centres, covs = tr.predict_horizon(8, 0.05)  # the truth stays inside every ellipsoid
        for c, C in zip(centres, covs, strict=True):
            assert (c - truth) @ np.linalg.solve(C, c - truth) < chi2.ppf(0.999, 3)
    # the static filter never grows its covariance: zero process noise, known zero velocity
    tr = ObstacleTracker.static(truth, meas_cov=R)
    centres, covs = tr.predict_horizon(8, 0.05)
    np.testing.assert_allclose(centres, np.tile(truth, (9, 1)))
    np.testing.assert_allclose(covs, np.tile(R, (9, 1, 1)))


@pytest.mark.parametrize("dim", [2, 3])
def test_tracker_nees_consistent(dim):
    rng = np.random.default_rng(3 + dim)
    runs, steps, dt, q, R = 50, 100, 0.02, 0.3, 5e-3 * np.eye(dim)
    F, Q = constant_velocity_model(dim, dt, q)
    P0 = np.diag([5e-3] * dim + [0.25] * dim)
    m0 = np.r_[np.zeros(dim), np.full(dim, 0.5)]
    nees = np.zeros((runs, steps))
    for r in range(runs):
        s = rng.multivariate_normal(m0, P0)
        tr = ObstacleTracker(dim, R, q, x0_pos=m0[:dim], v0=m0[dim:], P0=P0)
        for k in range(steps):
            s = F @ s + rng.multivariate_normal(np.zeros(2 * dim), Q)
            tr.step(dt, s[:dim] + rng.multivariate_normal(np.zeros(dim), R))
            e = s - tr.mean
            nees[r, k] = e @ np.linalg.solve(tr.cov, e)
    anees = nees.mean(0)
    lo, hi = chi2.ppf([0.025, 0.975], runs * 2 * dim) / runs
    assert lo < anees.mean() < hi
    assert np.mean((anees > lo) & (anees < hi)) > 0.75


def test_tracker_bad_inputs():
    cases = [
        (lambda: ObstacleTracker(4), superr.InputError, "dim"),
        (lambda: ObstacleTracker(3, meas_cov=-np.eye(3)), superr.CovarianceError, "meas_cov"),
        (lambda: ObstacleTracker(3, accel_psd=np.ones(2)), superr.ShapeError, "accel_psd"),
        (lambda: ObstacleTracker(3, x0_pos=[0.0, 1.0]), superr.ShapeError, "x0_pos"),
        (lambda: ObstacleTracker(2, P0=np.eye(3)), superr.ShapeError, "P0"),
        (lambda: ObstacleTracker(3).predict(-0.1), superr.InputError, "dt"),
        (lambda: ObstacleTracker(3).update([np.nan, 0.0, 0.0]), superr.InputError, "z"),
        (lambda: ObstacleTracker(3).update([0.0, 0.0]), superr.ShapeError, "z"),
        (lambda: ObstacleTracker(3).predict_horizon(-1, 0.05), superr.InputError, "N"),
        (lambda: ObstacleTracker(3).predict_horizon(8, float("nan")), superr.InputError, "dt"),
    ]
    for call, err, name in cases:
        with pytest.raises(err, match=name) as info:
            call()
        assert info.value.argument == name
