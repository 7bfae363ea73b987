"""Obstacle uncertainty: predicted covariances vs Monte Carlo, the eq. 27 back-off in closed
form, several obstacles at once, a moving obstacle avoided in closed loop, bad input."""

import json
from types import SimpleNamespace

import numpy as np
import pytest
from scipy.special import erfinv

import superr
from superr.actions import LinearToyModel
from superr.constraints import CylinderWall, HalfSpace, SphereObstacle
from superr.costs import QuadraticCost
from superr.estimation import ObstacleTracker, constant_velocity_model
from superr.uncertainty import Contribution, ObstacleEstimate, UncertaintySource, get_source

N, DT = 8, 0.05


class ConstantState(UncertaintySource):
    """Test source: the same robot covariance ``s² I`` at every knot."""

    def __init__(self, var):
        self.var = var

    def contribute(self, ctx, data):
        return Contribution(Sx=np.broadcast_to(self.var * np.eye(ctx.problem.model.ndx),
                                               (ctx.N + 1, 2, 2)))


def toy_problem(constraints):
    m = LinearToyModel(DT)
    cost = QuadraticCost(Q=1.0, R=5e-3, QT=10.0, x_ref=[1.0, 0.0])
    return superr.ShootingProblem(m, N, cost, constraints)


def moving_tracker(dim=3, seed=0):
    """A tracker of a target moving at (1, -0.5, 0.2) m/s after 10 noisy updates."""
    rng = np.random.default_rng(seed)
    tr = ObstacleTracker(dim, meas_cov=5e-3, accel_psd=0.5, x0_pos=np.zeros(dim), v0_var=0.25)
    pos, vel = np.zeros(dim), np.r_[1.0, -0.5, 0.2][:dim]
    for _ in range(10):
        pos = pos + 0.02 * vel
        tr.step(0.02, pos + rng.normal(0, np.sqrt(5e-3), dim))
    return tr


def test_registered_under_its_name():
    assert get_source("obstacle_estimate") is ObstacleEstimate


def test_predicted_covariance_matches_monte_carlo_through_the_source():
    tr = moving_tracker(3)
    wall = CylinderWall([5.0, 5.0], 0.3, side="outside", name="pillar")  # 3-D tracker -> x-y
    pb = toy_problem([wall])
    src = ObstacleEstimate(wall, tr)
    data = src.create_data(pb)
    src.prepare(data, 0.0)
    Se = src.contribute(None, data).Se[wall]
    assert Se.shape == (N + 1, 2, 2)
    centres = pb.predicted_centers(wall)
    # Monte Carlo of the constant-velocity model from the tracker's estimate
    rng, M = np.random.default_rng(1), 40000
    F, Q = constant_velocity_model(3, DT, tr.accel_psd)
    LQ = np.linalg.cholesky(Q)
    s = rng.multivariate_normal(tr.mean, tr.cov, size=M)
    for k in range(N + 1):
        emp = np.cov(s[:, :2].T)
        assert np.linalg.norm(emp - Se[k]) / np.linalg.norm(Se[k]) < 0.03, k
        se = np.sqrt(np.diag(Se[k]) / M)
        assert np.all(np.abs(s[:, :2].mean(0) - centres[k]) < 5 * se), k
        s = s @ F.T + rng.standard_normal((M, 6)) @ LQ.T
    assert np.all(np.diff([np.trace(c) for c in Se]) > 0)  # grows along the horizon
    # a 3-D sphere takes all three coordinates, explicit axes pick others
    ball = SphereObstacle([5.0, 5.0, 1.0], 0.3)
    assert ObstacleEstimate(ball, tr).axes is None
    assert ObstacleEstimate(wall, tr, axes=[1, 2]).axes.tolist() == [1, 2]


@pytest.mark.parametrize("sr2, so2, delta", [(4e-4, 1e-3, 0.02), (1e-3, 2.5e-4, 0.1)])
@pytest.mark.parametrize("tracked", [False, True])
def test_back_off_is_the_closed_form_for_isotropic_covariances(sr2, so2, delta, tracked):
    ball = SphereObstacle([0.5, 0.6], 0.2, robot_radius=0.05)  # off the path: inactive
    pb = toy_problem([ball])
    if tracked:  # a static tracker whose position covariance is exactly so2 I
        obs = ObstacleEstimate(ball, ObstacleTracker.static([0.5, 0.6], P0_pos=so2))
    else:
        obs = ObstacleEstimate(ball, covs=so2)
    plan = superr.Solver(pb).solve([0.0, 0.0], sources=[ConstantState(sr2), obs], delta=delta)
    assert plan.feasible
    expect = erfinv(1 - 2 * delta) * np.sqrt(2 * (sr2 + so2))  # eq. 27
    np.testing.assert_allclose(plan.backoffs[0].ravel(), expect, rtol=1e-10)
    # without the obstacle source only the robot's part remains
    plan = superr.Solver(pb).solve([0.0, 0.0], sources=[ConstantState(sr2)], delta=delta)
    np.testing.assert_allclose(plan.backoffs[0].ravel(),
                               erfinv(1 - 2 * delta) * np.sqrt(2 * sr2), rtol=1e-10)


def test_several_obstacles_each_use_their_own_covariance():
    a = SphereObstacle([0.4, 0.6], 0.2, name="a")
    b = SphereObstacle([0.7, -0.6], 0.2, name="b")
    pb = toy_problem([a, b])
    S2 = np.stack([np.diag([1e-3, 4e-3]) * (1 + k) for k in range(N + 1)])  # per knot
    srcs = [ConstantState(2e-4), ObstacleEstimate(a, covs=1e-3),
            ObstacleEstimate(b, centers=[0.7, -0.5], covs=S2)]
    plan = superr.Solver(pb).solve([0.0, 0.0], sources=srcs, delta=0.05)
    f = erfinv(0.9) * np.sqrt(2)
    np.testing.assert_allclose(plan.backoffs[0].ravel(), f * np.sqrt(2e-4 + 1e-3), rtol=1e-10)
    ks = np.arange(1, N + 1)
    d = plan.xs[ks] - np.array([0.7, -0.5])          # b's fixed centre replaced its own
    ahat = d / np.linalg.norm(d, axis=1)[:, None]
    var = 2e-4 + np.einsum("ki,kij,kj->k", ahat, S2[ks], ahat)
    np.testing.assert_allclose(plan.backoffs[1].ravel(), f * np.sqrt(var), rtol=1e-6)
    assert {"obstacle_estimate[a]", "obstacle_estimate[b]"} <= set(plan.contributions)


def test_moving_obstacle_avoided_by_superr_in_a_short_crossing(tmp_path):
    from superr.experiments import crossing

    spec = {"method": "SuperR-MPC", "index": 0, "seed": 3, "out": str(tmp_path),
            "settings": {"T": 2.2}}
    r = crossing.trial(spec)
    assert r["outcome"] == "success" and r["min_clearance"] > 0.0, r["outcome"]
    rec = json.loads(open(r["record_path"]).read())
    T = len(rec["t"])
    (ob,) = rec["scene"]["obstacles"]
    assert np.shape(ob["centers"]) == (T, 3) and np.shape(ob["cov"]) == (T, 3, 3)
    assert ob["radius"] == 0.3 and rec["experiment"] == "crossing"
    y = np.array(ob["centers"])[:, 1]  # it really crossed the quadrotor's line
    assert y[0] > 0.5 and y[-1] < -0.2


def test_every_method_plans_around_the_tracked_mean():
    from superr.experiments import closed_loop, crossing
    from superr.experiments.obstacle import ObstacleScene

    for method in closed_loop.METHODS:
        scene = ObstacleScene(crossing.SETTINGS, np.random.default_rng(0))
        mpc = closed_loop.build_mpc(method, [scene.constraint], N=N, dt=DT, control_dt=0.02,
                                    delta=0.02, Sp=5e-4 * np.eye(4), hardware=True,
                                    extra_sources=[scene.source])
        scene.prepare(0.0, SimpleNamespace(mpc=mpc))  # as the ClosedLoop calls it
        mean, _ = scene.tracker.predict_horizon(N, DT)
        np.testing.assert_allclose(mpc.problem.predicted_centers(scene.constraint), mean[:, :2])
        assert mean[-1, 1] < mean[0, 1] - 0.1  # the tracked robot moves along -y
        has_obstacle_source = any(isinstance(s, ObstacleEstimate) for s in mpc.sources)
        assert has_obstacle_source == (method == "SuperR-MPC")


def test_obstacle_trial_true_parameters_of_the_hanging_mass():
    from superr.experiments.obstacle import true_parameters

    p = true_parameters()
    assert p[0] == pytest.approx(1.134)
    np.testing.assert_allclose(p[1:], 0.046 * np.array([0.23, 0.0, -0.12]) / 1.134)


def test_bad_input_names_the_argument():
    ball = SphereObstacle([0.5, 0.6], 0.2, name="ball")
    other = SphereObstacle([0.5, -0.6], 0.2, name="other")
    pb = toy_problem([ball])
    with pytest.raises(superr.InputError, match="constraint.*other"):
        superr.Solver(pb).solve([0.0, 0.0], sources=[ObstacleEstimate(other, covs=1e-3)],
                                delta=0.1)
    with pytest.raises(superr.ShapeError, match="covs"):
        ObstacleEstimate(ball, covs=np.eye(3))
    src = ObstacleEstimate(ball, covs=np.tile(np.eye(2), (4, 1, 1)))  # 4 knots, N + 1 = 9
    with pytest.raises(superr.ShapeError, match="covs"):
        src.create_data(pb)
    with pytest.raises(superr.CovarianceError, match="covs"):
        ObstacleEstimate(ball, covs=[[1.0, 0.0], [0.0, -1.0]])
    with pytest.raises(superr.InputError, match="covs"):
        ObstacleEstimate(ball)
    with pytest.raises(superr.ShapeError, match="centers"):
        ObstacleEstimate(ball, centers=[1.0, 2.0, 3.0], covs=1e-3)
    with pytest.raises(superr.InputError, match="constraint"):
        ObstacleEstimate(HalfSpace([[0, 1]], [0.2]), covs=1e-3)
    with pytest.raises(superr.InputError, match="tracker"):
        ObstacleEstimate(ball, tracker=object())
    with pytest.raises(superr.InputError, match="centers/covs"):
        ObstacleEstimate(ball, ObstacleTracker(2), covs=1e-3)
    with pytest.raises(superr.InputError, match="axes"):
        ObstacleEstimate(ball, ObstacleTracker(3), axes=[0, 3])
