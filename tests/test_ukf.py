"""Tests of the manifold UKF: linear exactness, NEES consistency on Euclidean and rotation
manifolds, measurement models, and input validation."""

import importlib.util

import numpy as np
import pytest
from scipy.stats import chi2

import superr
from superr.actions import ActionModelAbstract, LinearToyModel, StateAbstract, StateVector
from superr.estimation import (
    FullStateMeasurement,
    PoseMeasurement,
    PositionMeasurement,
    UnscentedKalmanFilter,
    sample_measurement,
)
from superr.estimation.measurements import quat_exp, quat_log, quat_mul


# -- a small rigid body [c, v, q, ω] with its own manifold (13 coordinates, 12 tangent) ------
class RigidBodyState(StateAbstract):
    """[c, v, q=(w,x,y,z), ω]; ⊕ adds except q ⊗ exp(δθ) (body-frame perturbation)."""

    def __init__(self):
        super().__init__(13, 12)

    def zero(self):
        x = np.zeros(13)
        x[6] = 1.0
        return x

    def integrate(self, x, dx):
        return self.integrate_batch(x[None], dx[None])[0]

    def difference(self, x0, x1):
        return self.difference_batch(x0[None], x1[None])[0]

    def integrate_batch(self, xs, dxs):
        q = quat_mul(xs[:, 6:10], quat_exp(dxs[:, 6:9]))
        q /= np.linalg.norm(q, axis=1, keepdims=True)
        return np.hstack([xs[:, :6] + dxs[:, :6], q, xs[:, 10:] + dxs[:, 9:]])

    def difference_batch(self, x0s, x1s):
        q0c = x0s[:, 6:10] * np.array([1.0, -1, -1, -1])
        dth = quat_log(quat_mul(q0c, x1s[:, 6:10]))
        return np.hstack([x1s[:, :6] - x0s[:, :6], dth, x1s[:, 10:] - x0s[:, 10:]])

    def Jintegrate(self, x, dx):
        raise NotImplementedError

    def Jdifference(self, x0, x1):
        raise NotImplementedError


class RigidBodyModel(ActionModelAbstract):
    """Euler step of a free rigid body: u = [world force (3) N, body torque (3) N·m]."""

    def __init__(self, dt=0.01):
        super().__init__(RigidBodyState(), nu=6, npar=1, dt=dt, p_nominal=[1.0])
        self.J = np.array([0.015, 0.015, 0.007])

    def calc(self, data, x, u, p):
        data.xnext[:] = self._f(x[None], u[None], p)[0]

    def calc_batch(self, bdata, xs, us, p):
        bdata.xnext[:] = self._f(xs, us, p)

    def _f(self, xs, us, p):
        dt, J = self.dt, self.J
        w = xs[:, 10:]
        wdot = (us[:, 3:] - np.cross(w, w * J)) / J
        dx = np.hstack([xs[:, 3:6], us[:, :3] / p[0], w, wdot]) * dt
        return self.state.integrate_batch(xs, dx)

    def calc_diff(self, data, x, u, p):
        raise NotImplementedError


def _simulate_nees(model, ukf_factory, meas, Q, P0, x0, inputs, runs, steps, seed):
    """NEES of every run and step, (runs, steps), over ``runs`` Monte Carlo runs."""
    rng = np.random.default_rng(seed)
    S, n = model.state, model.ndx
    LQ = np.linalg.cholesky(Q)
    nees = np.zeros((runs, steps))
    d = model.create_data()
    for r in range(runs):
        x = S.integrate(x0, np.linalg.cholesky(P0) @ rng.standard_normal(n))
        ukf = ukf_factory()
        for k in range(steps):
            u = inputs(rng)
            model.calc(d, x, u, model.p_nominal)
            x = S.integrate(d.xnext.copy(), LQ @ rng.standard_normal(n))
            ukf.step(u, z=sample_measurement(meas, x, rng))
            e = S.difference(ukf.x, x)
            nees[r, k] = e @ np.linalg.solve(ukf.P, e)
    return nees


def _nees_interval(nees):
    """Mean NEES over runs and steps and the half-width of its 99 % interval: runs are
    independent, so the spread of the per-run time averages gives the standard error
    (whatever the correlation of the NEES in time)."""
    per_run = nees.mean(axis=1)
    return per_run.mean(), 2.576 * per_run.std(ddof=1) / np.sqrt(len(per_run))


def _assert_consistent(nees, n, power=False):
    """Mean NEES within its 99 % interval of ``n`` and per-step ANEES mostly inside the χ²
    band; with ``power``, the same check fails a filter whose NEES is 6 % high (``P``
    shrunk by 1/1.06, the same runs)."""
    runs = nees.shape[0]
    mean, hw = _nees_interval(nees)
    assert abs(mean - n) < hw, (mean, hw, n)
    if power:
        over, hw_over = _nees_interval(1.06 * nees)
        assert abs(over - n) > hw_over, ("no power against 6 % overconfidence", over, hw_over)
    lo, hi = chi2.ppf([0.025, 0.975], runs * n) / runs
    anees = nees.mean(axis=0)
    inside = np.mean((anees > lo) & (anees < hi))
    assert inside > 0.75, inside  # per-step ANEES are correlated in time


# -- linear exactness --------------------------------------------------------------------
def _linear_kf(model, Q, R, H, x, P, us, zs):
    A, B = np.eye(2) + model.dt * model.differential.A, model.dt * model.differential.B(
        model.p_nominal)
    for u, z in zip(us, zs, strict=True):
        x, P = A @ x + B @ u, A @ P @ A.T + Q
        S = H @ P @ H.T + R
        K = P @ H.T @ np.linalg.inv(S)
        x, P = x + K @ (z - H @ x), P - K @ S @ K.T
    return x, P


@pytest.mark.parametrize("which", ["full", "position"])
def test_linear_model_equals_kalman_filter(which):
    model = LinearToyModel(dt=0.01)
    rng = np.random.default_rng(0)
    Q, P0, x0 = np.diag([2e-4, 1e-4]), np.array([[0.02, 0.005], [0.005, 0.01]]), [0.0, 0.1]
    if which == "full":
        R, H = 5e-3 * np.eye(2), np.eye(2)
        meas = FullStateMeasurement(model.state, R)
    else:
        R, H = np.array([[5e-3]]), np.array([[0.0, 1.0]])
        meas = PositionMeasurement([1], R)
    us, zs = rng.normal(size=(60, 2)), rng.normal(0.1, 0.1, size=(60, H.shape[0]))
    ukf = UnscentedKalmanFilter(model, Q, x0, P0, meas, alpha=0.5, kappa=1.0)
    for u, z in zip(us, zs, strict=True):
        ukf.step(u, z=z)
    x, P = _linear_kf(model, Q, R, H, np.array(x0), P0, us, zs)
    np.testing.assert_allclose(ukf.x, x, atol=1e-9, rtol=1e-9)
    np.testing.assert_allclose(ukf.P, P, atol=1e-12, rtol=1e-9)


def test_linear_nees_consistent():
    model = LinearToyModel(dt=0.01)
    Q, R, P0, x0 = 1e-4 * np.eye(2), 5e-3 * np.eye(2), 1e-2 * np.eye(2), np.array([0.0, 0.1])
    meas = FullStateMeasurement(model.state, R)
    nees = _simulate_nees(model, lambda: UnscentedKalmanFilter(model, Q, x0, P0, meas), meas,
                           Q, P0, x0, lambda rng: rng.normal(0, 1.0, 2), 100, 200, seed=1)
    _assert_consistent(nees, 2, power=True)


# -- rotation manifold -------------------------------------------------------------------
def test_quaternion_helpers_roundtrip():
    rng = np.random.default_rng(2)
    v = rng.normal(0, 1.0, (20, 3))
    v[0] = 0.0
    v[1] = 1e-10
    np.testing.assert_allclose(quat_log(quat_exp(v)), v, atol=1e-12)
    np.testing.assert_allclose(quat_log(-quat_exp(v)), v, atol=1e-12)  # q and -q agree
    meas = PoseMeasurement(np.eye(6))
    z = np.r_[1.0, 2.0, 3.0, quat_exp(np.array([0.3, -0.2, 0.1]))]
    dz = np.array([0.1, 0.2, -0.3, 0.05, 0.4, -0.2])
    np.testing.assert_allclose(meas.residual(meas.integrate(z, dz), z), dz, atol=1e-12)


def _rigid_setup():
    model = RigidBodyModel(dt=0.01)
    Q = np.diag([1e-6] * 3 + [1e-5] * 3 + [1e-6] * 3 + [1e-4] * 3)
    P0 = np.diag([1e-2] * 3 + [1e-2] * 3 + [2e-2] * 3 + [5e-2] * 3)
    x0 = model.state.zero()
    x0[10:] = [0.5, -0.3, 1.0]
    inputs = lambda rng: np.r_[rng.normal(0, 1, 3), rng.normal(0, 0.01, 3)]  # noqa: E731
    return model, Q, P0, x0, inputs


def test_rigid_body_full_state_nees_consistent():
    model, Q, P0, x0, inputs = _rigid_setup()
    meas = FullStateMeasurement(model.state, 5e-3 * np.eye(12))
    nees = _simulate_nees(model, lambda: UnscentedKalmanFilter(model, Q, x0, P0, meas), meas,
                           Q, P0, x0, inputs, 50, 100, seed=3)
    _assert_consistent(nees, 12)


def test_rigid_body_pose_measurement_nees_consistent():
    model, Q, P0, x0, inputs = _rigid_setup()
    meas = PoseMeasurement(5e-3 * np.eye(6))
    nees = _simulate_nees(model, lambda: UnscentedKalmanFilter(model, Q, x0, P0, meas), meas,
                           Q, P0, x0, inputs, 30, 100, seed=4)
    _assert_consistent(nees, 12)


@pytest.mark.skipif(importlib.util.find_spec("superr.actions.quadrotor") is None,
                    reason="superr.actions.quadrotor not available")
def test_quadrotor_hover_nees_consistent():
    from superr.actions.quadrotor import QuadrotorModel

    model = QuadrotorModel(dt=0.01)
    x0 = model.state.zero()
    x0[2] = 1.0
    Q = np.diag([1e-7] * 3 + [1e-5] * 3 + [1e-6] * 3 + [1e-5] * 3)
    P0 = np.diag([1e-3] * 3 + [1e-3] * 3 + [1e-3] * 3 + [1e-3] * 3)
    meas = FullStateMeasurement(model.state, 5e-3 * np.eye(12))
    inputs = lambda rng: 4035.0 + rng.normal(0, 10.0, 4)  # noqa: E731
    nees = _simulate_nees(model, lambda: UnscentedKalmanFilter(model, Q, x0, P0, meas), meas,
                           Q, P0, x0, inputs, 20, 100, seed=5)
    _assert_consistent(nees, 12)  # 60 runs of 200 steps would fail 6 % high (+1.4 %, ±5.9 %)


# -- robustness and API --------------------------------------------------------------------
def test_estimate_and_degenerate_covariance():
    model = LinearToyModel()
    meas = FullStateMeasurement(model.state, 5e-3)
    ukf = UnscentedKalmanFilter(model, 1e-6, [0.0, 0.1], np.zeros((2, 2)), meas)
    est = ukf.step([1.0, 0.0], z=[0.01, 0.1])  # P0 = 0: Cholesky needs jitter
    assert ukf.jitter_events >= 1
    assert isinstance(est, superr.Estimate) and est.Sx.shape == (2, 2)
    assert np.all(np.linalg.eigvalsh(ukf.P) > 0)
    e = ukf.estimate(Sp=2e-3)
    np.testing.assert_allclose(e.p, model.p_nominal)
    assert e.t == pytest.approx(model.dt) and e.Sp.shape == (2, 2)


def test_bad_inputs_raise_superr_errors():
    model = LinearToyModel()
    meas = FullStateMeasurement(model.state, 5e-3)
    good = dict(model=model, Q=1e-6, x0=[0.0, 0.1], P0=1e-3, measurement=meas)
    cases = [
        (dict(P0=np.array([[1.0, 0.0], [0.0, -1.0]])), superr.CovarianceError, "P0"),
        (dict(P0=np.eye(3)), superr.ShapeError, "P0"),
        (dict(Q=np.array([[1.0, 0.5], [0.0, 1.0]])), superr.CovarianceError, "Q"),
        (dict(x0=[0.0, 0.1, 0.2]), superr.ShapeError, "x0"),
        (dict(x0=[np.nan, 0.0]), superr.InputError, "x0"),
        (dict(model="toy"), superr.InputError, "model"),
        (dict(alpha=-1.0), superr.InputError, "alpha"),
        (dict(measurement=FullStateMeasurement(StateVector(3), 1.0)), superr.InputError,
         "measurement"),
    ]
    for kw, err, name in cases:
        with pytest.raises(err, match=name) as info:
            UnscentedKalmanFilter(**{**good, **kw})
        assert info.value.argument == name
    ukf = UnscentedKalmanFilter(**good)
    for call, err, name in [
        (lambda: ukf.update([np.nan, 0.0]), superr.InputError, "z"),
        (lambda: ukf.update([0.0]), superr.ShapeError, "z"),
        (lambda: ukf.predict([1.0]), superr.ShapeError, "u"),
        (lambda: ukf.predict([1.0, 0.0], p=[0.1]), superr.ShapeError, "p"),
        (lambda: sample_measurement(meas, [0.0, 0.1], rng=0), superr.InputError, "rng"),
        (lambda: PositionMeasurement([0, 1], -np.eye(2)), superr.CovarianceError, "R"),
        (lambda: ukf.estimate(Sp=-np.eye(2)), superr.CovarianceError, "Sp"),
    ]:
        with pytest.raises(err, match=name) as info:
            call()
        assert info.value.argument == name
    assert isinstance(info.value, ValueError)


def test_joint_ukf_with_known_parameters_is_the_ukf():
    """A JointUKF whose parameters are known (Σp ~ 0, no random walk) filters the state as
    the plain UKF does with those parameters (the sigma-point spread differs only by n)."""
    from superr.actions.quadrotor import QuadrotorModel
    from superr.estimation import JointUKF
    from superr.experiments.closed_loop import P_NOMINAL, Q_UKF, hover_state

    m = QuadrotorModel(0.01)
    meas = FullStateMeasurement(m.state, 5e-3 * np.eye(12))
    x0, rng = hover_state([0, 0, 1]), np.random.default_rng(0)
    ukf = UnscentedKalmanFilter(m, Q_UKF, x0, meas.R, meas)
    joint = JointUKF(m, Q_UKF, x0, meas.R, P_NOMINAL, 1e-14 * np.eye(4), meas, param_rw=0.0)
    for _ in range(50):
        z = sample_measurement(meas, x0, rng)
        u = m.hover_input() + 50 * rng.standard_normal(4)
        ukf.step(u, P_NOMINAL, z)
        est = joint.step(u, None, z)
    np.testing.assert_allclose(est.x, ukf.x, atol=1e-5)
    np.testing.assert_allclose(est.Sx, ukf.P, atol=1e-5 * np.abs(ukf.P).max())
    np.testing.assert_allclose(est.p, P_NOMINAL, atol=1e-9)
