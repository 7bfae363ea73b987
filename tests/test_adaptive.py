"""Online parameter estimation (JointUKF) and Adaptive-SuperR-MPC.

The consistency check runs the joint filter on the nonlinear quadrotor hovering under an
LQR on the estimate (with rotor-speed excitation), true parameters drawn from the filter's
prior: the parameter-block NEES averaged over independent runs must lie in the two-sided
95 % χ² band at several instants, and Σp must shrink.
"""

import numpy as np
import pytest
from scipy.stats import chi2

from superr.actions import LinearToyModel
from superr.actions.quadrotor import QuadrotorModel
from superr.estimation import FullStateMeasurement, sample_measurement
from superr.estimation.joint import (
    PARAM_RW,
    AugmentedModel,
    AugmentedState,
    JointUKF,
    quadrotor_step_rows,
)
from superr.exceptions import InputError
from superr.experiments import closed_loop as cl
from superr.experiments import racetrack as rt
from superr.experiments.report import format_mpc_rows, mpc_rows
from superr.gains import compute_gains
from superr.sim import Plant

SP0 = 5e-4 * np.eye(4)


def test_rows_with_their_own_parameters_match_the_model():
    m = QuadrotorModel(0.01)
    rng = np.random.default_rng(0)
    n = 9
    xs = np.stack([m.state.integrate(m.state.zero(), 0.3 * rng.standard_normal(12))
                   for _ in range(n)])
    us = 4000 + 300 * rng.standard_normal((n, 4))
    P = cl.P_NOMINAL + 0.03 * rng.standard_normal((n, 4))
    out = quadrotor_step_rows(m, xs, us, P)
    bd = m.create_batch_data(1)
    for i in range(n):
        m.calc_batch(bd, xs[i:i + 1], us[i:i + 1], P[i])
        np.testing.assert_allclose(out[i], bd.xnext[0], rtol=0, atol=1e-13)


def test_augmented_model_generic_path_and_state():
    toy = LinearToyModel(0.01)
    aug = AugmentedModel(toy)
    assert (aug.nx, aug.ndx, aug.npar) == (toy.nx + toy.npar, toy.ndx + toy.npar, 0)
    X = np.array([[0.1, 0.2, 0.12, 0.3], [0.0, -0.1, 0.05, 0.2]])
    U = np.array([[1.0, -2.0], [0.5, 0.1]])[:, :toy.nu]
    bd = aug.create_batch_data(2)
    aug.calc_batch(bd, X, U)
    d = toy.create_data()
    for i in range(2):
        toy.calc(d, X[i, :toy.nx], U[i], X[i, toy.nx:])
        np.testing.assert_allclose(bd.xnext[i, :toy.nx], d.xnext)
        np.testing.assert_array_equal(bd.xnext[i, toy.nx:], X[i, toy.nx:])
    S = AugmentedState(QuadrotorModel(0.01).state, 4)
    x = np.r_[cl.hover_state([1, 2, 3]), cl.P_NOMINAL]
    dx = 0.1 * np.arange(16)
    np.testing.assert_allclose(S.difference(x, S.integrate(x, dx)), dx, atol=1e-12)


def _filter(p0=cl.P_NOMINAL, **kw):
    m = QuadrotorModel(0.01)
    meas = FullStateMeasurement(m.state, 5e-3 * np.eye(12))
    return m, meas, JointUKF(m, cl.Q_JOINT, cl.hover_state([0, 0, 1]), meas.R, p0, SP0, meas,
                             **kw)


def test_estimate_carries_the_parameters_every_step():
    m, meas, f = _filter(param_rw=2e-6)
    np.testing.assert_allclose(np.diag(f.Q)[12:], 2e-6 * 0.01)
    e = f.estimate()
    np.testing.assert_array_equal(e.p, cl.P_NOMINAL)
    np.testing.assert_array_equal(e.Sp, SP0)
    assert e.x.shape == (13,) and e.Sx.shape == (12, 12)
    z = sample_measurement(meas, cl.hover_state([0, 0, 1]), np.random.default_rng(1))
    e2 = f.step(m.hover_input(), None, z)
    assert e2.Sp.shape == (4, 4) and np.trace(e2.Sp) < np.trace(SP0) + 1e-12
    np.testing.assert_array_equal(e2.p, f.p)
    assert f.P_aug.shape == (16, 16) and f.x_aug.shape == (17,)
    with pytest.raises(InputError):
        f.estimate(p=cl.P_NOMINAL)
    with pytest.raises(InputError):
        JointUKF(m, cl.Q_JOINT, cl.hover_state([0, 0, 1]), meas.R, cl.P_NOMINAL, SP0, meas,
                 param_rw=-1.0)
    assert PARAM_RW > 0


def test_parameter_nees_is_consistent_and_sigma_p_shrinks():
    """Run-averaged NEES of the parameter block over 40 runs of 1.5 s, at six instants
    (0.15 … 1.5 s), averaged over the instants: inside the two-sided 95 % χ² band of one
    instant (χ²(4·40)/40; averaging correlated instants can only narrow the spread, so the
    band is conservative). Σp: mean trace at the end below a quarter of the prior's."""
    dt, runs, steps = 0.01, 40, 150
    m = QuadrotorModel(dt)
    xh, uh = cl.hover_state([0, 0, 1]), m.hover_input()
    d = m.create_data()
    m.calc_diff(d, xh, uh, cl.P_NOMINAL)
    H = 300
    K = compute_gains(np.repeat(d.Fx[None], H, 0), np.repeat(d.Fu[None], H, 0),
                      np.repeat(cl.table1_weights()[None], H + 1, 0),
                      np.repeat(1e-6 * np.eye(4)[None], H, 0))[0]
    checks = (14, 29, 49, 74, 99, 149)
    nees = np.zeros((runs, len(checks)))
    trace_end = np.zeros(runs)
    for i in range(runs):
        rng = np.random.default_rng(100 + i)
        p_true = rng.multivariate_normal(cl.P_NOMINAL, SP0)
        plant = Plant(m, xh, p_true, Q=cl.Q_PLANT, u_min=m.u_min, u_max=m.u_max, rng=rng)
        meas = FullStateMeasurement(m.state, 5e-3 * np.eye(12))
        f = JointUKF(m, cl.Q_JOINT, sample_measurement(meas, xh, rng), meas.R, cl.P_NOMINAL,
                     SP0, meas)
        for k in range(steps):
            e = f.estimate()
            u = uh + K @ m.state.difference(xh, e.x) + 150 * rng.standard_normal(4)
            u = np.clip(u, m.u_min, m.u_max)
            f.step(u, None, sample_measurement(meas, plant.step(u), rng))
            if k in checks:
                err = f.p - p_true
                nees[i, checks.index(k)] = err @ np.linalg.solve(f.Sp, err)
        trace_end[i] = np.trace(f.Sp)
    lo, hi = chi2.ppf([0.025, 0.975], 4 * runs) / runs
    anees = nees.mean(axis=0)
    assert lo < anees.mean() < hi, (anees, lo, hi)
    assert np.all(anees < 2 * hi), anees  # and no instant grossly overconfident
    assert trace_end.mean() < 0.25 * np.trace(SP0)


def test_adaptive_trial_learns_and_reports_its_metrics():
    sp = rt.specs(trials=1, methods=list(cl.ALL_METHODS), settings={"T": 0.4})
    recs = []
    for s in sp:
        out = rt.trial(s)
        recs.append({"key": s["key"], "spec": s, "result": out})
        assert out["mean_backoff"] >= 0.0 and out["tracking_rmse"] > 0.0
    by = {r["spec"]["method"]: r["result"] for r in recs}
    a = by[cl.ADAPTIVE]
    assert a["success"]
    assert np.trace(a["Sp_final"]) < 0.8 * np.trace(SP0)       # learnt within 0.4 s
    assert not np.allclose(a["p_est_final"], cl.P_NOMINAL)
    np.testing.assert_array_equal(by["SuperR-MPC"]["p_est_final"], cl.P_NOMINAL)
    assert by["D-MPC"]["mean_backoff"] == 0.0 < by["PS-MPC"]["mean_backoff"]
    rows = mpc_rows(recs, rt.PAPER, list(cl.ALL_METHODS))
    for r in rows:
        assert {"success_rate", "trials", "mean_backoff", "tracking_rmse",
                "iteration_ms"} <= set(r)
        assert r["mean_backoff"] == pytest.approx(by[r["method"]]["mean_backoff"])
    assert "Adaptive-SuperR-MPC" in format_mpc_rows("t", rows, rt.PAPER)


def test_pooled_metrics_weight_trials_by_steps():
    recs = [{"key": f"m/{i}", "spec": {"method": "m"},
             "result": {"success": True, "outcome": "success", "steps": n, "mean_backoff": b,
                        "tracking_rmse": e, "iteration_samples_ms": [1.0],
                        "sensitivity_ms": 0.1}}
            for i, (n, b, e) in enumerate([(100, 0.02, 0.1), (300, 0.01, 0.3)])]
    (row,) = mpc_rows(recs, {}, ["m"])
    assert row["mean_backoff"] == pytest.approx((100 * 0.02 + 300 * 0.01) / 400)
    assert row["tracking_rmse"] == pytest.approx(np.sqrt((100 * 0.01 + 300 * 0.09) / 400))


def test_cli_methods_flag():
    from superr.cli import build_parser

    a = build_parser().parse_args(["obstacle", "--methods", "SuperR-MPC, Adaptive-SuperR-MPC"])
    assert a.methods == ["SuperR-MPC", "Adaptive-SuperR-MPC"]
    assert build_parser().parse_args(["crossing"]).methods is None
    with pytest.raises(SystemExit) as exc:
        build_parser().parse_args(["racetrack", "--methods", "SuperR-MPC,Nope"])
    assert exc.value.code == 2
    assert rt.specs(trials=1)[-1]["method"] == cl.ADAPTIVE  # run by default


def _toy_joint_run(q_p, steps, rng, jump_at=None, jump=(0.0, 0.0)):
    """JointUKF on the linear toy under random inputs; returns (trace Σp, p̂ − p) per step.
    The true parameters jump by ``jump`` at step ``jump_at``."""
    toy = LinearToyModel(0.01)
    Q, R = 1e-8 * np.eye(2), 1e-6 * np.eye(2)
    meas = FullStateMeasurement(toy.state, R)
    p_true = np.array(toy.p_nominal, float)
    f = JointUKF(toy, Q, [0.0, 0.1], 1e-4 * np.eye(2), toy.p_nominal, 1e-2 * np.eye(2), meas,
                 param_rw=q_p)
    x, d = np.array([0.0, 0.1]), toy.create_data()
    tr, err = np.zeros(steps), np.zeros((steps, 2))
    for k in range(steps):
        if k == jump_at:
            p_true = p_true + np.asarray(jump)
        u = rng.normal(0.0, 5.0, 2)
        toy.calc(d, x, u, p_true)
        x = d.xnext + rng.multivariate_normal(np.zeros(2), Q)
        f.step(u, z=sample_measurement(meas, x, rng))
        tr[k], err[k] = np.trace(f.Sp), f.p - p_true
    return tr, err


def test_parameter_random_walk_keeps_a_floor_and_follows_a_change():
    """What PARAM_RW is for: without it Σp shrinks like 1/t for ever and a changed parameter
    is never followed; with an intensity q_p, Σp settles at a floor that grows with q_p and
    the estimate follows a change (the linear toy, well excited, parameters seen at once)."""
    steps = 600

    def windows(tr):  # mean trace of Σp over steps 300-449 and 450-599
        return tr[300:450].mean(), tr[450:].mean()

    a0, b0 = windows(_toy_joint_run(0.0, steps, np.random.default_rng(1))[0])
    assert b0 < 0.8 * a0, (a0, b0)  # q_p = 0: still shrinking at the end
    floors = []
    for q in (1e-4, 1e-2):
        a, b = windows(_toy_joint_run(q, steps, np.random.default_rng(1))[0])
        assert abs(b / a - 1.0) < 0.2, (q, a, b)  # settled at a floor
        floors.append(b)
    assert floors[0] > 10 * b0 and floors[1] > 3 * floors[0], (b0, floors)
    jump = np.array([0.05, -0.05])
    err = [np.linalg.norm(_toy_joint_run(q, steps, np.random.default_rng(2), jump_at=200,
                                         jump=jump)[1][-50:], axis=1).mean()
           for q in (0.0, 1e-4)]
    assert err[0] > 0.25 * np.linalg.norm(jump), err  # q_p = 0: stuck near the old value
    assert err[1] < 0.1 * np.linalg.norm(jump), err   # followed the change
