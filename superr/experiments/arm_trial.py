"""One closed-loop trial of the arm experiment (:mod:`superr.experiments.arm`): the true
Panda (plant), its encoders and UKF, the obstacle's detector and tracker, the method's MPC,
and the outcome with its metrics.

The truth (payload, state, obstacle centre) reaches a controller or an estimator only
through a sampled measurement: :class:`ArmObstacle` measures the true centre and hands the
planner the tracked mean; the plant's state is measured by the encoders; the true payload
lives in the plant only. The keep-out check and the metrics read the truth.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ..estimation import (
    ObstacleTracker,
    PositionMeasurement,
    UnscentedKalmanFilter,
    sample_measurement,
)
from ..estimation.joint import JointUKF
from ..exceptions import InputError
from ..kernels import wait as wait_for_kernels
from ..mpc import MPC
from ..qp import DEFAULT_QP
from ..sim import ClosedLoop, FilterEstimator, Plant
from ..uncertainty import ObstacleEstimate, Parameters, ProcessNoise, StateEstimate
from .arm_record import ArmRecorder, write_record
from .arm_setup import (
    ArmGeometry,
    build_problem,
    carry_reference,
    load_arm,
    make_reference,
    nominal_pin_model,
    p_nominal,
    payload_cov,
)
from .closed_loop import (
    ADAPTIVE,
    ALL_METHODS,
    TrialMetrics,
    base_method,
    budget_method,
    method_risk,
)

FIXED = "Joint filter (payload fixed)"
#: the constraints a joint budget covers (``--budget``): what the success test checks
COLLISION = ("table (hand)", "table (payload)", "obstacle")
KNOWN = ALL_METHODS + (FIXED,)


def obstacle_center(t, s) -> np.ndarray:
    """The true obstacle centre (3,) [m] at ``t`` (constant velocity)."""
    return np.asarray(s["obstacle"], float) + t * np.asarray(s["obstacle_velocity"], float)


class ArmObstacle:
    """The obstacle's noisy detector and tracker; :meth:`prepare` sets the tracked mean as
    every method's predicted centres (the ``prepare`` hook of a ClosedLoop)."""

    def __init__(self, s, rng):
        self.s, self.rng, self.constraint, self.source = s, rng, None, None
        dtc, n = s["control_dt"], int(round(s["warmup"] / s["control_dt"]))
        R = s["det_sd"] ** 2 * np.eye(3)
        self.tracker = ObstacleTracker(3, meas_cov=R, accel_psd=s["accel_psd"],
                                       x0_pos=self.measure(-n * dtc), v0_var=s["v0_var"],
                                       t0=-n * dtc)
        for k in range(n - 1, 0, -1):
            self.tracker.step(dtc, self.measure(-k * dtc))
        self.last_t = -dtc if n else 0.0
        self.log = []

    def attach(self, constraint) -> None:
        """The planner's obstacle constraint (built at the tracked centre) and its source."""
        self.constraint, self.source = constraint, ObstacleEstimate(constraint, self.tracker)

    def measure(self, t) -> np.ndarray:
        """A detection of the true centre at ``t`` (noise s.d. ``det_sd``)."""
        return obstacle_center(t, self.s) + self.s["det_sd"] * self.rng.standard_normal(3)

    def prepare(self, t, loop) -> None:
        """Detect at ``t``, update the tracker, set the predicted centres on the problem."""
        if t > self.last_t:
            self.tracker.step(t - self.last_t, self.measure(t))
            self.last_t = t
        pb = loop.mpc.problem
        pb.set_prediction(self.constraint, self.source.predict(pb.N, pb.model.dt)[0])
        self.log.append(self.tracker.position.copy())


def make_sources(method, s, obstacle_source):
    """The method's uncertainty sources (D none, PS the payload, the others all)."""
    if method == "D-MPC":
        return []
    Sp = payload_cov(s)
    if method == "PS-MPC":
        return [Parameters(Sp)]
    if base_method(method) in ("SuperR-MPC", ADAPTIVE, FIXED):
        q = s["q_plant_v"] * s["dt"] / s["control_dt"]
        SQ = np.diag([q * s["dt"] ** 2] * 7 + [q] * 7)
        return [StateEstimate(1e-6), Parameters(Sp), ProcessNoise(SQ), obstacle_source]
    raise InputError("method", f"one of {KNOWN}", repr(method))


def make_estimator(method, s, model, x0, rng):
    """Encoders (positions, s.d. ``enc_sd``) and the method's filter, from a first reading."""
    meas = PositionMeasurement(range(7), s["enc_sd"] ** 2 * np.eye(7))
    xh = np.r_[sample_measurement(meas, x0, rng), np.zeros(7)]
    P0 = np.diag([s["enc_sd"] ** 2] * 7 + [1e-4] * 7)
    p0, Sp = p_nominal(s), payload_cov(s)
    if method in (ADAPTIVE, FIXED):
        Q = np.diag([s["q_ukf_q"]] * 7 + [s["q_joint_v"]] * 7)
        rw = s["param_rw"] if method == ADAPTIVE else 0.0
        Sp0 = Sp if method == ADAPTIVE else 1e-12 * np.eye(4)
        jf = JointUKF(model, Q, xh, P0, p0, Sp0, meas, param_rw=rw)
        if method == ADAPTIVE:
            return FilterEstimator(jf, meas, rng)
        return _FixedPayload(jf, meas, rng, p0, Sp)
    Q = np.diag([s["q_ukf_q"]] * 7 + [s["q_ukf_v"]] * 7)
    return FilterEstimator(UnscentedKalmanFilter(model, Q, xh, P0, meas), meas, rng,
                           p=p0, Sp=Sp)


class _FixedPayload(FilterEstimator):
    """The joint filter with the payload frozen at the prior (the ablation): it hands the
    planner the prior ``(p̂, Σp)``."""

    def __init__(self, jf, meas, rng, p, Sp):
        super().__init__(jf, meas, rng)
        self._p, self._Sp = p, Sp

    def estimate(self):
        """The filter's state estimate with the prior payload (no state-payload coupling)."""
        est = self.filter.estimate()
        return dataclasses.replace(est, p=self._p.copy(), Sp=self._Sp.copy(), Sxp=None)


def run_arm_trial(spec, s, p_true, hooks=()):
    """One trial (``spec``: method, seed, qp) with the true payload ``p_true``; a dict of
    the outcome and metrics (see :func:`superr.experiments.closed_loop.run_trial`)."""
    method = spec["method"]
    if base_method(method) not in KNOWN:
        raise InputError("method", f"one of {KNOWN} or {budget_method(0.05)!r}", repr(method))
    wait_for_kernels(unless_numpy=True)  # compiled (see closed_loop.run_trial)
    rng_obs, rng_run = (np.random.default_rng(c) for c in
                        np.random.SeedSequence(spec["seed"]).spawn(2))
    robot = load_arm(s["dt"], s)
    at = carry_reference(s, robot.x0[:7])
    x0 = at(0.0)
    scene = ArmObstacle(s, rng_obs)
    problem, ball = build_problem(robot, s, scene.tracker.position)  # never the truth
    scene.attach(ball)
    problem.set_reference(u_ref=make_reference(at, s["N"], s["dt"],
                                               nominal_pin_model(robot, s))(0.0)[1])
    mpc = MPC(problem, make_sources(method, s, scene.source),
              delta=method_risk(method, s["delta"], COLLISION),
              qp=spec.get("qp", DEFAULT_QP), control_dt=s["control_dt"])
    sim = load_arm(s["control_dt"], s)
    plant = Plant(sim.model, x0, p_true, Q=np.diag([1e-12] * 7 + [s["q_plant_v"]] * 7),
                  u_min=sim.u_min, u_max=sim.u_max, rng=rng_run)
    estimator = make_estimator(method, s, sim.model, x0, rng_run)
    geom, metrics = ArmGeometry(sim.pin_model, s), TrialMetrics(problem)
    metrics.rows = [(i, j) for i, j in metrics.rows  # metres only: table and obstacle
                    if problem.constraints[i].name.startswith(("table", "obstacle"))]
    torque = _TorqueCheck(sim.u_min, sim.u_max)
    recorder = (ArmRecorder(sim.pin_model, scene, lambda t: obstacle_center(t, s))
                if spec.get("out") else None)
    err, path = [], []
    ref_s = _Reference(make_reference(at, s["N"], s["dt"], nominal_pin_model(robot, s)),
                       problem)

    def keepout(x, t):
        hand = geom.positions(x)[0]
        path.append(hand)
        err.append(float(np.linalg.norm(hand - geom.positions(at(t))[0])))
        return geom.check(x, obstacle_center(t, s))

    loop = ClosedLoop(plant, estimator, mpc, reference=ref_s, prepare=scene.prepare,
                      keepout=keepout, max_fallbacks=10, hooks=[metrics, torque, *hooks]
                      + ([recorder] if recorder else []))
    res = loop.run(int(round(s["T"] / s["control_dt"])))
    goal = float(np.linalg.norm(geom.positions(res.x_final)[0] - np.asarray(s["goal"])))
    outcome = res.outcome or ("torque" if torque.violations else
                              "goal" if goal > s["goal_tol"] else "success")
    times = res.timings["total"]
    sens = res.timings.get("sensitivities", np.zeros_like(times))
    est = metrics.p[-1] if metrics.p and metrics.p[-1] is not None else p_nominal(s)
    out = {"success": outcome == "success", "outcome": outcome, "steps": res.steps,
            "iteration_ms": float(np.mean(times) * 1e3),
            "iteration_ms_median": float(np.median(times) * 1e3),
            "sensitivity_ms": float(np.mean(sens) * 1e3),
            "iteration_samples_ms": np.round(times * 1e3, 4).tolist(),
            "x_final": res.x_final.tolist(), "fallback_steps": res.fallback_steps,
            "relaxed_steps": res.relaxed_steps,
            "mean_backoff": metrics.summary()["mean_backoff"],
            "tracking_rmse": float(np.sqrt(np.mean(np.square(err)))) if err else None,
            "goal_error": goal, "min_table": geom.min_table,
            "min_obstacle": geom.min_obstacle, "max_torque_ratio": torque.max_ratio,
            "p_true": np.asarray(p_true).tolist(), "p_est_final": np.asarray(est).tolist(),
            "hand_path": np.round(path[::5] + path[-1:], 4).tolist(),  # every 0.1 s [m]
            "commands": torque.commands if spec.get("keep_commands") else None}
    if recorder is not None:  # `superr arm --record`: the replay's file
        out["record_path"] = write_record(
            recorder, spec, s, out, "arm_crossing" if np.any(s["obstacle_velocity"]) else "arm")
    return out


class _Reference:
    """``reference(t)`` of the ClosedLoop: sets the knots' torque references (inverse
    dynamics of the nominal model) and returns the state references."""

    def __init__(self, ref, problem):
        self.ref, self.problem = ref, problem

    def __call__(self, t):
        """The state references (N+1, 14) from ``t``; the torque references set."""
        X, U = self.ref(t)
        self.problem.set_reference(u_ref=U)
        return X


class _TorqueCheck:
    """Hook: every command inside the hard torque limits (and the commands, for tests)."""

    def __init__(self, lo, hi):
        self.lo, self.hi, self.violations, self.max_ratio = lo, hi, 0, 0.0
        self.commands = []

    def step(self, loop, info) -> None:
        """Check one command (a ClosedLoop hook)."""
        u = np.asarray(info.u, float)
        self.violations += int(np.any(u < self.lo - 1e-9) or np.any(u > self.hi + 1e-9))
        self.max_ratio = max(self.max_ratio, float(np.max(np.abs(u) / self.hi)))
        self.commands.append(u.tolist())
