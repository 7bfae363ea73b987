"""superr.sim.ClosedLoop: the one closed loop (toy and quadrotor), hooks, records, seeds,
and the experiments' trial built on it."""

import numpy as np
import pytest

import superr
from superr.actions import LinearToyModel
from superr.constraints import HalfSpace, InputBounds
from superr.costs import QuadraticCost
from superr.estimation import FullStateMeasurement, UnscentedKalmanFilter
from superr.mpc import MPC
from superr.sim import ClosedLoop, FilterEstimator, LoopResult, PerfectEstimator, Plant
from superr.uncertainty import Parameters, StateEstimate

DT = 0.01


def toy_mpc(delta=0.1):
    m = LinearToyModel(DT)
    cons = [HalfSpace([[0, 1], [0, -1]], [0.2, 0.0]), InputBounds(-6, 6)]
    pb = superr.ShootingProblem(m, 10, QuadraticCost(Q=1.0, R=5e-3, QT=500, x_ref=[1, 0.1]),
                                cons)
    return MPC(pb, [StateEstimate(1e-5), Parameters(1e-3)], delta=delta)


def toy_reference(t):
    """A target sliding along x: (N+1, 2) for the knots from t."""
    k = np.arange(11)
    return np.stack([np.minimum(0.2 + 2.0 * (t + k * DT), 1.0), np.full(11, 0.1)], 1)


def toy_loop(seed=0, Q=1e-8, **kw):
    mpc = toy_mpc()
    m = mpc.problem.model
    plant = Plant(m, [0.0, 0.1], m.p_nominal, Q=Q * np.eye(2), rng=np.random.default_rng(seed))
    return ClosedLoop(plant, PerfectEstimator(plant, Sx=1e-5 * np.eye(2)), mpc,
                      reference=toy_reference, **kw)


class Spy:
    """A hook logging what it sees (``start`` and ``step``)."""

    def __init__(self, name, log):
        self.name, self.log, self.infos = name, log, []

    def start(self, loop):
        self.log.append(("start", self.name, loop.t))

    def step(self, loop, info):
        self.log.append(("step", self.name, info.t))
        self.infos.append(info)


class StepOnly:
    def __init__(self, log):
        self.log = log

    def step(self, loop, info):
        self.log.append(("step", "only", info.t))


def test_toy_loop_runs_and_records(monkeypatch):
    loop = toy_loop()
    calls = []
    orig = loop.mpc.problem.set_reference
    monkeypatch.setattr(loop.mpc.problem, "set_reference",
                        lambda x_ref=None, u_ref=None: (calls.append(np.array(x_ref)),
                                                        orig(x_ref=x_ref, u_ref=u_ref)))
    res = loop.run(40)
    assert isinstance(res, LoopResult) and res.completed and res.outcome is None
    assert res.steps == 40 and res.fallback_steps == 0
    np.testing.assert_allclose(res.t, np.arange(40) * DT)
    assert {"total", "derivatives", "qp_solve"} <= set(res.timings)
    assert all(v.shape == (40,) for v in res.timings.values())
    assert np.all(res.timings["total"] > 0)
    assert sum(res.status_counts.values()) == 40 and len(res.status) == 40
    np.testing.assert_array_equal(res.x_final, loop.plant.x)
    # the reference: once before the warm start at t = 0, then once per step
    assert len(calls) == 41
    np.testing.assert_allclose(calls[0], toy_reference(0.0))
    np.testing.assert_allclose(calls[-1], toy_reference(39 * DT))
    assert 0.0 <= res.x_final[1] <= 0.2 and res.x_final[0] > 0.3  # it tracks, in the corridor


def test_hooks_and_prepare_are_called_in_order_with_the_step():
    log = []
    a, b = Spy("a", log), StepOnly(log)
    loop = toy_loop(hooks=[a, b], prepare=lambda t, lp: log.append(("prepare", t)))
    res = loop.run(3)
    assert log == [("prepare", 0.0), ("start", "a", 0.0),
                   ("step", "a", 0.0), ("step", "only", 0.0),
                   ("prepare", DT), ("step", "a", DT), ("step", "only", DT),
                   ("prepare", 2 * DT), ("step", "a", 2 * DT), ("step", "only", 2 * DT)]
    xs = [info.x_true for info in a.infos] + [res.x_final]
    m = loop.plant.model
    for i, info in enumerate(a.infos):
        assert info.t == pytest.approx(i * DT)
        np.testing.assert_array_equal(info.u, info.result.u)
        np.testing.assert_array_equal(info.estimate.x, info.x_true)  # perfect estimation
        np.testing.assert_allclose(info.x_ref, toy_reference(i * DT))
        # x_true is the state before the command: the plant moves it to the next one
        np.testing.assert_allclose(m.step(info.x_true, info.u), xs[i + 1], atol=1e-3)
    assert loop.info is a.infos[-1]


def test_keepout_and_fallback_limit_stop_the_run():
    observed = []

    class Counting(PerfectEstimator):
        def observe(self, u, x):
            observed.append(x)

    loop = toy_loop(keepout=lambda x, t: "wall" if x[0] > 0.1 else None)
    loop.estimator = Counting(loop.plant)
    res = loop.run(200)
    assert res.outcome == "wall" and not res.completed and 1 < res.steps < 200
    assert res.x_final[0] > 0.1 and len(observed) == res.steps - 1  # not after the hit
    assert len(res.t) == res.steps and len(res.timings["total"]) == res.steps


def test_same_seed_same_trajectory():
    def run(seed):
        log = []
        loop = toy_loop(seed=seed, Q=1e-6, hooks=[Spy("a", log)])
        res = loop.run(25)
        return np.array([i.x_true for i in loop.hooks[0].infos]), res.x_final

    (xa, fa), (xb, fb), (_, fc) = run(7), run(7), run(8)
    np.testing.assert_array_equal(xa, xb)
    np.testing.assert_array_equal(fa, fb)
    assert np.max(np.abs(fa - fc)) > 1e-6


def test_a_hook_that_raises_stops_the_loop():
    class Boom:
        def step(self, loop, info):
            if info.t > 2.5 * DT:
                raise RuntimeError("hook bug")

    loop = toy_loop(hooks=[Boom()])
    with pytest.raises(RuntimeError, match="hook bug"):
        loop.run(10)
    assert loop.info.t == pytest.approx(3 * DT)  # it stopped at the step that raised


def test_bad_arguments_name_themselves():
    mpc = toy_mpc()
    m = mpc.problem.model
    plant = Plant(m, [0.0, 0.1], m.p_nominal)
    est = PerfectEstimator(plant)
    with pytest.raises(superr.InputError, match="hooks"):
        ClosedLoop(plant, est, mpc, hooks=[lambda loop, info: None])
    with pytest.raises(superr.InputError, match="estimator"):
        ClosedLoop(plant, object(), mpc)
    with pytest.raises(superr.InputError, match="plant"):
        ClosedLoop(Plant(LinearToyModel(0.02), [0.0, 0.1], m.p_nominal), est, mpc)
    with pytest.raises(superr.InputError, match="steps"):
        ClosedLoop(plant, est, mpc).run(0)


def test_quadrotor_loop_with_a_ukf():
    from superr.experiments import racetrack as rt
    from superr.experiments.closed_loop import P_NOMINAL, build_mpc, hover_state

    mpc = build_mpc("SuperR-MPC", rt.walls(), N=8, dt=0.025, control_dt=0.01, delta=0.02,
                    Sp=5e-4 * np.eye(4))
    rng = np.random.default_rng(1)
    model = superr.actions.QuadrotorModel(0.01)
    x0 = hover_state([0.0, 0.0, 1.0])
    plant = Plant(model, x0, P_NOMINAL, Q=1e-9 * np.eye(12), rng=rng)
    meas = FullStateMeasurement(model.state, 1e-6 * np.eye(12))
    ukf = UnscentedKalmanFilter(model, 1e-8 * np.eye(12), x0, 1e-6 * np.eye(12), meas)
    loop = ClosedLoop(plant, FilterEstimator(ukf, meas, rng, p=P_NOMINAL), mpc,
                      reference=rt.make_reference(8, 0.025), max_fallbacks=3)
    res = loop.run(20)
    assert res.completed and res.steps == 20 and res.fallback_steps == 0
    assert np.linalg.norm(ukf.x[:3] - plant.x[:3]) < 0.01  # the filter followed the plant
    ref = rt.reference_state(20 * 0.01)[:2]  # the robot sets off after the reference
    d = res.x_final[:2] - x0[:2]
    assert d @ ref > 0.8 * np.linalg.norm(d) * np.linalg.norm(ref) and np.linalg.norm(d) > 5e-3
    assert abs(res.x_final[2] - 1.0) < 0.05


def racetrack_trial(**kw):
    from superr.experiments import racetrack as rt
    from superr.experiments.closed_loop import P_NOMINAL, hover_state, run_trial

    s = rt.SETTINGS
    return run_trial(method="SuperR-MPC", reference=rt.make_reference(8, s["dt"]),
                     keepout=lambda x, t: None, scene={"walls": []}, T=0.2, N=8, dt=s["dt"],
                     control_dt=s["control_dt"], delta=s["delta"], Sp=5e-4 * np.eye(4),
                     p_true=P_NOMINAL + [0.02, 0.003, 0.0, 0.0], x0=hover_state([0, 0, 1]),
                     constraints=rt.walls(), record=True, plan_every=5, **kw)


def test_run_trial_reproduces_its_trajectory():
    a = racetrack_trial(rng=np.random.default_rng(5))
    b = racetrack_trial(rng=np.random.default_rng(5), hooks=[Spy("a", [])])
    c = racetrack_trial(rng=np.random.default_rng(6))
    assert a["success"] and a["steps"] == 20 and len(a["record"]["x"]) == 20
    assert a["record"]["x"] == b["record"]["x"] and a["x_final"] == b["x_final"]
    assert a["record"]["x_est"] == b["record"]["x_est"]
    assert a["record"]["plans"]["k"] == [0, 5, 10, 15]
    assert a["x_final"] != c["x_final"]


def test_experiment_hooks_run_in_process():
    from superr.experiments import obstacle, racetrack

    log = []
    recs = racetrack.run(trials=2, methods=["D-MPC"], settings={"T": 0.05}, workers=1,
                         progress=False, hooks=[Spy("a", log)])
    assert all(r["result"]["success"] for r in recs)
    assert [e[0] for e in log].count("start") == 2 and len(log) == 2 * (1 + 5)
    with pytest.raises(superr.InputError, match="hooks"):
        obstacle.run(trials=1, workers=2, progress=False, hooks=[Spy("a", [])])
