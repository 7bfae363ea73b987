"""Shared machinery of the quadrotor experiments: Table I costs, the three methods, and one
closed-loop trial (plant → noisy measurement → UKF → MPC → plant) with outcome and record.

Choices fixed across D-MPC, PS-MPC and SuperR-MPC (the paper is silent):

- Stage and terminal weights are both Table I's ``Q_T`` (tracking at every knot); the input
  cost is ``R = I`` on rotor speeds in krpm about hover, i.e. ``1e-6 I`` in rpm².
- Walls act on the geometric centre (no body radius); obstacles use the 0.35 m body sphere.
- The measurement is the full state with tangent noise 5e-3 I (``measurement="full"``) or,
  as motion capture gives it, the pose only (``measurement="pose"``: position and attitude,
  5e-3 I on the 6-D pose tangent; velocities come from the UKF). The UKF uses the nominal
  parameters (not estimated, as in the paper) and hands ``x̂0, Σx0`` to the MPC each step.
- The plant adds small process noise ``Q_PLANT`` (an intensity given per 0.01 s, scaled
  to the control period); SuperR-MPC's process-noise source uses it, scaled to the knot
  spacing. The UKF's process noise ``Q_UKF`` (per 0.01 s too) is tuned for consistency.
- Outcomes: ``wall``/``obstacle`` (true state inside a keep-out set), ``saturation``
  (loss of control: tilt over 60° or altitude off by 0.75 m, or rotors pinned at a limit
  while falling), ``qp_failure`` (more than 10 consecutive fallback steps), else success.
- Exogenous objects (obstacles) are driven by the experiment through the ``prepare``
  callback of :func:`run_trial` (``prepare(t, loop)`` of :class:`~superr.sim.ClosedLoop`),
  called once per control instant before the MPC plans: it moves the true obstacle, feeds
  its noisy measurement to a tracker and sets the predicted centres of every method's
  constraint (D- and PS-MPC plan around the tracked mean too).
- The loop itself is :class:`superr.sim.ClosedLoop`; :func:`run_trial` only builds it
  (plant, UKF, MPC) and classifies the outcome. Hooks (``--viz``) are passed down by the
  experiments' ``run(hooks=...)`` and force the trials into this process (:func:`in_process`).
"""

from __future__ import annotations

import functools

import numpy as np

from ..actions.quadrotor import QuadrotorModel
from ..constraints import InputBounds
from ..costs import QuadraticCost
from ..estimation import (FullStateMeasurement, PoseMeasurement, UnscentedKalmanFilter,
                          sample_measurement)
from ..exceptions import InputError
from ..mpc import MPC
from ..problem import ShootingProblem
from ..sim import ClosedLoop, FilterEstimator, Plant
from ..uncertainty import Parameters, ProcessNoise, StateEstimate

METHODS = ("D-MPC", "PS-MPC", "SuperR-MPC")
P_NOMINAL = np.array([1.088, 0.0, 0.0, 0.0])
Q_PLANT = np.diag([1e-8] * 3 + [4e-6] * 3 + [1e-7] * 3 + [4e-5] * 3)   # per 0.01 s
NOISE_DT = 0.01  # [s] period Q_PLANT and Q_UKF are given for (scaled linearly to others)
#: UKF process noise per 0.01 s: covers the unmodelled CoM torque of the parameter spread
#: (NEES ≈ 12 = ndx on simulated runs; with Q_PLANT alone the NEES is ≈ 750)
Q_UKF = np.diag([1e-6] * 3 + [1e-4] * 3 + [1e-5] * 3 + [1e-2] * 3)


def table1_weights(hardware: bool = False):
    qc = 10.0 if hardware else 18.0
    qw = 0.025 if hardware else 0.01
    return np.diag([qc] * 3 + [0.6] * 3 + [0.01, 0.01, 0.5] + [qw] * 3)


def hover_state(pos):
    x = np.zeros(13)
    x[:3] = pos
    x[6] = 1.0
    return x


def make_sources(method, Sp, SQ_knot, Sx0=1e-4, extra=()):
    """The method's source list: D none, PS parameters, SuperR everything."""
    if method == "D-MPC":
        return []
    if method == "PS-MPC":
        return [Parameters(Sp)]
    if method == "SuperR-MPC":
        return [StateEstimate(Sx0), Parameters(Sp), ProcessNoise(SQ_knot), *extra]
    raise ValueError(f"method: expected one of {METHODS}, got {method!r}")


def build_mpc(method, constraints, *, N, dt, control_dt, delta, Sp, qp="piqp", hardware=False,
              extra_sources=()):
    model = QuadrotorModel(dt)
    W = table1_weights(hardware)
    cost = QuadraticCost(Q=W, QT=W, R=1e-6, u_ref=model.hover_input())
    cons = list(constraints) + [InputBounds(model.u_min, model.u_max, name="rotor_speeds")]
    problem = ShootingProblem(model, N, cost, cons)
    sources = make_sources(method, Sp, Q_PLANT * (dt / NOISE_DT), extra=extra_sources)
    return MPC(problem, sources, delta=delta, qp=qp, control_dt=control_dt)


def lost_control(x, ref_z):
    R33 = 1.0 - 2.0 * (x[7] ** 2 + x[8] ** 2)  # cos(tilt) from the quaternion
    return R33 < 0.5 or abs(x[2] - ref_z) > 0.75


def robot_measurement(kind, state, meas_cov):
    """The robot's measurement model: ``"full"`` state (12-D tangent) or ``"pose"`` (6-D)."""
    if kind == "full":
        return FullStateMeasurement(state, meas_cov * np.eye(12))
    if kind == "pose":
        return PoseMeasurement(meas_cov * np.eye(6))
    raise InputError("measurement", "'full' or 'pose'", repr(kind))


def initial_estimate(meas, z, model):
    """UKF prior from a first measurement ``z``: ``(x̂0, P0)``.

    A full-state measurement is the prior itself (covariance ``meas.R``); a pose gives
    position and attitude (covariance from ``meas.R``) and an at-rest prior on velocities
    (0.05 m/s, 0.1 rad/s standard deviations, wide for a robot about to take off).
    """
    if isinstance(meas, FullStateMeasurement):
        return z, meas.R
    x = hover_state(z[:3])
    x[6:10] = z[3:7] / np.linalg.norm(z[3:7])
    P = np.zeros((model.ndx, model.ndx))
    P[:3, :3], P[6:9, 6:9] = meas.R[:3, :3], meas.R[3:, 3:]
    P[3:6, 3:6], P[9:, 9:] = 0.05**2 * np.eye(3), 0.1**2 * np.eye(3)
    return x, P


class TrajectoryRecorder:
    """Hook: the trajectory record of :mod:`superr.viz.replay` (``t``, ``x``, ``x_est`` every
    step; the plan ``xs`` and its position covariances ``Sx_pos`` every ``plan_every``)."""

    def __init__(self, N: int, plan_every: int = 10):
        self.N, self.plan_every = N, plan_every
        self.rec = {"t": [], "x": [], "x_est": [], "plans": {"k": [], "xs": [], "Sx_pos": []}}

    def step(self, loop, info) -> None:
        rec, res = self.rec, info.result
        i = len(rec["t"])
        rec["t"].append(info.t)
        rec["x"].append(info.x_true.tolist())
        rec["x_est"].append(info.estimate.x.tolist())
        if i % self.plan_every == 0:
            rec["plans"]["k"].append(i)
            rec["plans"]["xs"].append(np.round(res.xs, 5).tolist())
            S = res.Sx[:, :3, :3] if res.Sx is not None else np.zeros((self.N + 1, 3, 3))
            rec["plans"]["Sx_pos"].append(np.round(S, 9).tolist())


def make_estimator(measurement, meas_cov, model, x0, rng, Sp, *, warmup=0.0):
    """The robot's UKF and sensor (:class:`~superr.sim.FilterEstimator`), started from a first
    measurement of ``x0`` and run ``warmup`` [s] on the robot hovering at ``x0``'s pose."""
    scale = model.dt / NOISE_DT
    meas = robot_measurement(measurement, model.state, meas_cov)
    xhat0, P0 = initial_estimate(meas, sample_measurement(meas, x0, rng), model)
    ukf = UnscentedKalmanFilter(model, Q_UKF * scale, xhat0, P0, meas)
    x_hold = hover_state(x0[:3])
    x_hold[6:10] = x0[6:10]
    for _ in range(int(round(warmup / model.dt))):
        ukf.step(model.hover_input(), P_NOMINAL, sample_measurement(meas, x_hold, rng))
    return FilterEstimator(ukf, meas, rng, p=P_NOMINAL, Sp=Sp)


def in_process(trial_fn, hooks, workers, scheduler):
    """``(trial_fn, workers)`` for a campaign whose trials call ``hooks``: hooks live in this
    process (a viewer cannot be pickled to workers), so the trials run here, one by one."""
    if not hooks:
        return trial_fn, workers
    if workers not in (None, 1) or scheduler is not None:
        raise InputError("hooks", "workers=1 and no scheduler (hooks run in this process)",
                         f"workers={workers!r}, scheduler={scheduler!r}")
    return functools.partial(trial_fn, hooks=tuple(hooks)), 1


def run_trial(*, method, reference, keepout, scene, T, N, dt, control_dt, delta, Sp, p_true,
              x0, rng, qp="piqp", meas_cov=5e-3, hardware=False, extra_sources=(),
              constraints=(), hooks=(), record=False, plan_every=10, prepare=None,
              measurement="full", ukf_warmup=0.0):
    """One closed-loop run (a :class:`~superr.sim.ClosedLoop`): the true plant, the UKF of
    :func:`make_estimator`, the MPC of :func:`build_mpc`, and the outcome.

    ``reference(t) -> (x_ref (N+1, 13))`` for the knots from ``t``; ``keepout(x, t) ->
    outcome or None`` checks the true state. ``prepare(t, loop)``, if given, is called once
    per control instant ``t`` before the MPC plans there (before the warm start at
    ``t = 0``, then before each step): the place to move exogenous objects, update their
    trackers and set every method's predicted obstacle centres (``loop.mpc.problem``).
    ``hooks`` are :class:`~superr.sim.ClosedLoop` hooks (e.g. the live viewer); ``scene``
    is what they and the record draw. ``measurement`` is ``"full"`` or ``"pose"`` (see
    :func:`robot_measurement`); ``extra_sources`` are SuperR-MPC's only. ``ukf_warmup`` [s]
    runs the UKF that long before ``t = 0`` on measurements of the robot hovering at
    ``x0``'s pose (at rest; as when it takes off and waits for the start), so the run
    starts from a converged estimate.

    Returns a dict with ``success``, ``outcome``, timings, ``x_final``, ``fallback_steps``
    (steps without a QP solution, on the shifted plan), ``relaxed_steps`` (steps whose QP
    needed slack) and, if ``record``,
    the trajectory record of ``superr.viz.replay`` (``t``, ``x``, ``x_est``, ``plans``).
    """
    mpc = build_mpc(method, constraints, N=N, dt=dt, control_dt=control_dt, delta=delta,
                    Sp=Sp, qp=qp, hardware=hardware, extra_sources=extra_sources)
    sim_model = QuadrotorModel(control_dt)
    plant = Plant(sim_model, x0, p_true, Q=Q_PLANT * (control_dt / NOISE_DT),
                  u_min=sim_model.u_min, u_max=sim_model.u_max, rng=rng)
    estimator = make_estimator(measurement, meas_cov, sim_model, x0, rng, Sp,
                               warmup=ukf_warmup)
    recorder = TrajectoryRecorder(N, plan_every) if record else None

    def check(x, t):  # keep-out, then loss of control against the step's reference
        hit = keepout(x, t)
        if hit is None and lost_control(x, loop.x_ref[0][2]):
            hit = "saturation"
        return hit

    loop = ClosedLoop(plant, estimator, mpc, reference=reference, prepare=prepare,
                      keepout=check, max_fallbacks=10, scene=scene,
                      hooks=([recorder] if record else []) + list(hooks))
    res = loop.run(int(round(T / control_dt)))
    times = res.timings["total"]
    sens = res.timings.get("sensitivities", np.zeros_like(times))
    outcome = "success" if res.completed else res.outcome
    out = {"success": outcome == "success", "outcome": outcome, "steps": res.steps,
           "iteration_ms": float(np.mean(times) * 1e3), "iteration_ms_median":
           float(np.median(times) * 1e3), "sensitivity_ms": float(np.mean(sens) * 1e3),
           "iteration_samples_ms": np.round(times * 1e3, 4).tolist(),
           "x_final": res.x_final.tolist(), "fallback_steps": res.fallback_steps,
           "relaxed_steps": res.relaxed_steps}
    if record:
        recorder.rec.update(scene=scene, dt=control_dt, delta=delta, method=method)
        out["record"] = recorder.rec
    return out
