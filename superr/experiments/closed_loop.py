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
- Outcomes: ``wall``/``obstacle`` (true state inside a keep-out set), ``lost_control``
  (tilt over 60° or altitude off the reference by more than 0.75 m), ``qp_failure`` (more
  than 10 consecutive fallback steps), else success.
- Exogenous objects (obstacles) are driven by the experiment through the ``prepare``
  callback of :func:`run_trial` (``prepare(t, loop)`` of :class:`~superr.sim.ClosedLoop`),
  called once per control instant before the MPC plans: it moves the true obstacle, feeds
  its noisy measurement to a tracker and sets the predicted centres of every method's
  constraint (D- and PS-MPC plan around the tracked mean too).
- No controller or estimator reads the truth: the plant's state, its parameters and the
  true obstacle reach a command only through a sampled measurement (the robot's sensor, the
  obstacle's motion capture); the keep-out checks and the metrics read the truth, nothing
  else does. ``tests/test_truth_leak.py`` replays one run's measurements on another truth
  and checks that every command is the same, bit for bit.
- The loop itself is :class:`superr.sim.ClosedLoop`; :func:`run_trial` only builds it
  (plant, UKF, MPC) and classifies the outcome. Hooks (``--viz``) are passed down by the
  experiments' ``run(hooks=...)`` and force the trials into this process (:func:`in_process`).

Beyond the paper (:data:`ALL_METHODS`, the experiments' default):

- **Adaptive-SuperR-MPC** is SuperR-MPC's sources with a joint state–parameter estimator
  (:class:`~superr.estimation.JointUKF`, random-walk intensity :data:`PARAM_RW_EXPERIMENT`)
  instead of the UKF: every step it plans with the current ``p̂`` and its
  :class:`~superr.uncertainty.Parameters` source takes the current ``Σp``. The joint
  filter's state noise is the plant's ``Q_PLANT`` (:data:`Q_JOINT`): it models the CoM
  torque that ``Q_UKF`` is inflated to cover. A UKF warm-up (obstacle, crossing) runs the
  plain UKF; the joint filter starts from its state estimate and the prior ``(p̂, Σp)``
  (the parameters are not learnt from the robot standing still). So its filter differs
  from the other methods' in two ways: it estimates ``p``, and its state noise is the
  plant's, 25–250× smaller than ``Q_UKF`` (:data:`FILTER_NOTE`, printed beside the results).
- **SuperR-MPC (joint-filter tuning)** (:data:`TUNED`, not in the default list: run it with
  ``--methods``) separates the two: SuperR-MPC with the plain UKF tuned as the joint filter
  (state noise :data:`Q_JOINT` after the same warm-up) and the parameters held at the prior
  ``(p̂, Σp)``. Adaptive-SuperR-MPC against it is what the parameter estimate itself buys;
  it against SuperR-MPC is what the smaller process noise buys.
- ``closed_loop_sources=True`` (:func:`run_trial`, :func:`build_mpc`) propagates the
  state-estimate and process-noise sources through the closed loop ``F_x + F_u K`` and adds
  ``K Σx Kᵀ`` to ``Σu`` (default False: the paper's open-loop model).
- **SuperR-MPC (Δ=0.05 joint)** (:func:`budget_method`, ``--budget 0.05``): SuperR-MPC
  with a joint risk budget per step instead of the per-row δ on the collision
  constraints (the ``constraints`` given: walls, obstacles): each plan violates any row
  of them at any knot with probability at most Δ (Boole's bound), the budget shared by
  iterative risk allocation (:class:`~superr.RiskBudget`, one allocation pass per step);
  the rotor-speed bounds keep the per-row δ (they are hard limits of the command).
- Every trial reports ``mean_backoff`` [m]: the mean over its steps of the mean back-off of
  every state-constraint row at knot 1 (the first knot they act on: walls, obstacle; all in
  metres; input bounds are not included), and ``tracking_rmse`` [m]: the RMS over its
  steps of the distance from the true position to the reference position at that step.
"""

from __future__ import annotations

import functools
import re

import numpy as np

from ..actions.quadrotor import QuadrotorModel
from ..constraints import InputBounds
from ..costs import QuadraticCost
from ..estimation import (
    FullStateMeasurement,
    PoseMeasurement,
    UnscentedKalmanFilter,
    sample_measurement,
)
from ..estimation.joint import PARAM_RW, JointUKF
from ..exceptions import InputError
from ..kernels import wait as wait_for_kernels
from ..mpc import MPC
from ..problem import ShootingProblem
from ..qp import DEFAULT_QP
from ..risk import RiskBudget
from ..sim import ClosedLoop, FilterEstimator, Plant
from ..uncertainty import Parameters, ProcessNoise, StateEstimate

METHODS = ("D-MPC", "PS-MPC", "SuperR-MPC")  # the paper's three
ADAPTIVE = "Adaptive-SuperR-MPC"
ALL_METHODS = METHODS + (ADAPTIVE,)  # what the experiments run by default
TUNED = "SuperR-MPC (joint-filter tuning)"
KNOWN_METHODS = ALL_METHODS + (TUNED,)  # what ``methods=`` / ``--methods`` accept
#: printed beside results that hold Adaptive-SuperR-MPC (or TUNED)
FILTER_NOTE = ("Adaptive-SuperR-MPC's joint filter uses the plant's process noise Q_PLANT; "
               "the other methods' UKF uses Q_UKF, 25-250x larger. SuperR-MPC (joint-filter "
               "tuning) = SuperR-MPC with Q_PLANT and fixed parameters (--methods).")
P_NOMINAL = np.array([1.088, 0.0, 0.0, 0.0])
Q_PLANT = np.diag([1e-8] * 3 + [4e-6] * 3 + [1e-7] * 3 + [4e-5] * 3)   # per 0.01 s
NOISE_DT = 0.01  # [s] period Q_PLANT and Q_UKF are given for (scaled linearly to others)
#: UKF process noise per 0.01 s: covers the unmodelled CoM torque of the parameter spread
#: (NEES ≈ 12 = ndx on simulated runs; with Q_PLANT alone the NEES is ≈ 750)
Q_UKF = np.diag([1e-6] * 3 + [1e-4] * 3 + [1e-5] * 3 + [1e-2] * 3)
#: joint state-parameter filter's state noise per 0.01 s: the plant's (the model is exact
#: once the parameters are estimated)
Q_JOINT = Q_PLANT
#: random-walk intensity of the parameters in the joint filter [units²/s]: the estimator's
#: default (see :mod:`superr.estimation.joint` for why it is this small)
PARAM_RW_EXPERIMENT = PARAM_RW


_BUDGET = re.compile(r"SuperR-MPC \(Δ=([0-9.eE+-]+) joint\)")


def budget_method(total: float) -> str:
    """The name of SuperR-MPC with a joint budget Δ per step: ``"SuperR-MPC (Δ=0.05 joint)"``."""
    return f"SuperR-MPC (Δ={float(total):g} joint)"


def method_budget(method) -> float | None:
    """Δ of a :func:`budget_method` name (None for any other method)."""
    m = _BUDGET.fullmatch(str(method))
    return float(m.group(1)) if m else None


def method_risk(method, delta, names=()):
    """The MPC's risk argument of ``method``: ``delta`` (per row), or for a
    :func:`budget_method` a :class:`~superr.RiskBudget` of its Δ over the constraints
    named ``names`` (the experiment's collision constraints: walls, obstacles, the table;
    iterative allocation), every other constraint keeping the per-row ``delta`` (the whole
    plan if ``names`` is empty). Boole's bound, not the default Hunter's: on the racetrack
    Hunter's costs about 8 ms more per step (its cross-knot structure and one more
    linearisation) for the same back-off (4.80 against 4.89 cm, 4 trials at seed 0)."""
    total = method_budget(method)
    if total is None:
        return delta
    names = tuple(dict.fromkeys(names))
    return RiskBudget({names: total} if names else total, others=delta, bound="boole")


def base_method(method) -> str:
    """``"SuperR-MPC"`` for a :func:`budget_method` name, else the name itself."""
    return "SuperR-MPC" if method_budget(method) is not None else method


def uses_superr_sources(method) -> bool:
    """SuperR-MPC (any risk), Adaptive-SuperR-MPC and TUNED: every source (extra ones
    included)."""
    return base_method(method) in ("SuperR-MPC", ADAPTIVE, TUNED)


def table1_weights(hardware: bool = False):
    """Table I's tracking weight ``Q_T`` (12, 12) on the tangent ``[δc, δv, δθ, δω]``.

    ``hardware=True`` gives the hardware column (position 10, angular velocity 0.025),
    else the simulation one (18, 0.01).
    """
    qc = 10.0 if hardware else 18.0
    qw = 0.025 if hardware else 0.01
    return np.diag([qc] * 3 + [0.6] * 3 + [0.01, 0.01, 0.5] + [qw] * 3)


def hover_state(pos):
    """Quadrotor state (13,) at rest at position ``pos`` (3,) [m], level (identity quaternion)."""
    x = np.zeros(13)
    x[:3] = pos
    x[6] = 1.0
    return x


def make_sources(method, Sp, SQ_knot, Sx0=1e-4, extra=(), closed_loop=False):
    """The method's source list: D none, PS parameters, SuperR (and Adaptive-SuperR)
    everything; ``closed_loop`` propagates the state-estimate and process-noise terms
    through the feedback (see :class:`~superr.uncertainty.StateEstimate`)."""
    if method == "D-MPC":
        return []
    if method == "PS-MPC":
        return [Parameters(Sp)]
    if uses_superr_sources(method):
        return [StateEstimate(Sx0, closed_loop=closed_loop), Parameters(Sp),
                ProcessNoise(SQ_knot, closed_loop=closed_loop), *extra]
    raise InputError("method", f"one of {KNOWN_METHODS}", repr(method))


def build_mpc(method, constraints, *, N, dt, control_dt, delta, Sp, qp=DEFAULT_QP, hardware=False,
              extra_sources=(), closed_loop_sources=False):
    """The ``method``'s MPC on the quadrotor: Table I costs, ``constraints`` plus rotor bounds.

    ``N`` knots spaced ``dt`` [s], replanned every ``control_dt`` [s], risk ``delta``,
    parameter covariance ``Sp`` (4, 4); sources from :func:`make_sources` (process noise
    ``Q_PLANT`` scaled to ``dt``).
    """
    model = QuadrotorModel(dt)
    W = table1_weights(hardware)
    cost = QuadraticCost(Q=W, QT=W, R=1e-6, u_ref=model.hover_input())
    cons = list(constraints) + [InputBounds(model.u_min, model.u_max, name="rotor_speeds")]
    problem = ShootingProblem(model, N, cost, cons)
    sources = make_sources(method, Sp, Q_PLANT * (dt / NOISE_DT), extra=extra_sources,
                           closed_loop=closed_loop_sources)
    risk = method_risk(method, delta, [c.name for c in constraints])
    return MPC(problem, sources, delta=risk, qp=qp, control_dt=control_dt)


def lost_control(x, ref_z):
    """Whether state ``x`` is out of control: tilt over 60° or altitude off ``ref_z`` by 0.75 m."""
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
        """Record one control instant (``info``, a :class:`~superr.sim.StepInfo`)."""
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


def make_estimator(measurement, meas_cov, model, x0, rng, Sp, *, warmup=0.0, joint=False,
                   param_rw=PARAM_RW_EXPERIMENT, plant_noise=False):
    """The robot's UKF and sensor (:class:`~superr.sim.FilterEstimator`), started from a first
    measurement of ``x0`` and run ``warmup`` [s] on the robot hovering at ``x0``'s pose.

    ``joint=True``: then a :class:`~superr.estimation.JointUKF` (state noise
    :data:`Q_JOINT`, random-walk intensity ``param_rw``) takes over from the warmed-up
    state estimate with the prior ``(P_NOMINAL, Sp)``; it hands ``p̂, Σp`` to the planner.
    ``plant_noise=True`` (method :data:`TUNED`): after the warm-up the plain UKF goes on
    with the joint filter's state noise :data:`Q_JOINT`, the parameters fixed at
    ``(P_NOMINAL, Sp)``. The random numbers drawn are the same either way."""
    scale = model.dt / NOISE_DT
    meas = robot_measurement(measurement, model.state, meas_cov)
    xhat0, P0 = initial_estimate(meas, sample_measurement(meas, x0, rng), model)
    ukf = UnscentedKalmanFilter(model, Q_UKF * scale, xhat0, P0, meas)
    x_hold = hover_state(x0[:3])
    x_hold[6:10] = x0[6:10]
    for _ in range(int(round(warmup / model.dt))):
        ukf.step(model.hover_input(), P_NOMINAL, sample_measurement(meas, x_hold, rng))
    if joint:
        jf = JointUKF(model, Q_JOINT * scale, ukf.x, ukf.P, P_NOMINAL, Sp, meas,
                      param_rw=param_rw)
        return FilterEstimator(jf, meas, rng)
    if plant_noise:
        ukf = UnscentedKalmanFilter(model, Q_JOINT * scale, ukf.x, ukf.P, meas)
    return FilterEstimator(ukf, meas, rng, p=P_NOMINAL, Sp=Sp)


class TrialMetrics:
    """Hook: per step, the knot-1 back-off of the state constraints, the tracking error and
    the parameter estimate (see the module docstring for the definitions)."""

    def __init__(self, problem):
        self.rows = []  # (constraint index, row of knot 1 in its back-off array)
        for i, (c, d) in enumerate(zip(problem.constraints, problem.constraint_data,
                                       strict=True)):
            ks = np.asarray(d.knots)
            if not c.uses_input and np.any(ks == 1):
                self.rows.append((i, int(np.flatnonzero(ks == 1)[0])))
        self.backoff, self.err2, self.p, self.Sp = [], [], [], []

    def step(self, loop, info) -> None:
        """Record one control instant (a :class:`~superr.sim.ClosedLoop` hook)."""
        b = info.result.backoffs
        vals = [np.ravel(b[i][j]) for i, j in self.rows] if len(b) else []
        self.backoff.append(float(np.mean(np.concatenate(vals))) if vals else np.nan)
        if info.x_ref is not None:
            e = info.x_true[:3] - np.asarray(info.x_ref[0][:3])
            self.err2.append(float(e @ e))
        est = info.estimate
        self.p.append(None if est.p is None else np.asarray(est.p, float).copy())
        self.Sp.append(None if est.Sp is None else np.asarray(est.Sp, float).copy())

    def summary(self) -> dict:
        """``{"mean_backoff", "tracking_rmse"}`` of the run so far [m] (None without steps)."""
        bo = np.asarray(self.backoff, float)
        return {"mean_backoff": float(np.nanmean(bo)) if np.any(np.isfinite(bo)) else None,
                "tracking_rmse": float(np.sqrt(np.mean(self.err2))) if self.err2 else None}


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
              x0, rng, qp=DEFAULT_QP, meas_cov=5e-3, hardware=False, extra_sources=(),
              constraints=(), hooks=(), record=False, plan_every=10, prepare=None,
              measurement="full", ukf_warmup=0.0, closed_loop_sources=False,
              param_rw=PARAM_RW_EXPERIMENT):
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
    starts from a converged estimate. Adaptive-SuperR-MPC estimates the parameters with a
    :class:`~superr.estimation.JointUKF` (``param_rw`` its random-walk intensity);
    ``closed_loop_sources`` propagates the state-estimate and process-noise sources through
    the feedback.

    Returns a dict with ``success``, ``outcome``, timings, ``x_final``, ``fallback_steps``
    (steps without a QP solution, on the shifted plan), ``relaxed_steps`` (steps whose QP
    needed slack), ``mean_backoff`` [m] and ``tracking_rmse`` [m] (module docstring),
    ``p_est_final`` / ``Sp_final`` (the planner's last ``p̂``, ``Σp``: the prior for the
    paper's methods) and, if ``record``, the trajectory record of ``superr.viz.replay``
    (``t``, ``x``, ``x_est``, ``plans``; plus ``p_true``, ``p_est``, ``Sp_diag`` per step).
    """
    if base_method(method) not in KNOWN_METHODS:
        raise InputError("method", f"one of {KNOWN_METHODS} or {budget_method(0.05)!r}",
                         repr(method))
    # compiled, as on a warm machine: not the NumPy reference (7x slower steps, PIQP for
    # the QPs) that a cold cache's tiered start runs meanwhile (superr.kernels.wait)
    wait_for_kernels(unless_numpy=True)
    mpc = build_mpc(method, constraints, N=N, dt=dt, control_dt=control_dt, delta=delta,
                    Sp=Sp, qp=qp, hardware=hardware, extra_sources=extra_sources,
                    closed_loop_sources=closed_loop_sources)
    sim_model = QuadrotorModel(control_dt)
    plant = Plant(sim_model, x0, p_true, Q=Q_PLANT * (control_dt / NOISE_DT),
                  u_min=sim_model.u_min, u_max=sim_model.u_max, rng=rng)
    estimator = make_estimator(measurement, meas_cov, sim_model, x0, rng, Sp,
                               warmup=ukf_warmup, joint=method == ADAPTIVE, param_rw=param_rw,
                               plant_noise=method == TUNED)
    recorder = TrajectoryRecorder(N, plan_every) if record else None
    metrics = TrialMetrics(mpc.problem)

    def check(x, t):  # keep-out, then loss of control against the step's reference
        hit = keepout(x, t)
        if hit is None and lost_control(x, loop.x_ref[0][2]):
            hit = "lost_control"
        return hit

    loop = ClosedLoop(plant, estimator, mpc, reference=reference, prepare=prepare,
                      keepout=check, max_fallbacks=10, scene=scene,
                      hooks=[metrics] + ([recorder] if record else []) + list(hooks))
    res = loop.run(int(round(T / control_dt)))
    times = res.timings["total"]
    sens = res.timings.get("sensitivities", np.zeros_like(times))
    outcome = "success" if res.completed else res.outcome
    out = {"success": outcome == "success", "outcome": outcome, "steps": res.steps,
           "iteration_ms": float(np.mean(times) * 1e3), "iteration_ms_median":
           float(np.median(times) * 1e3), "sensitivity_ms": float(np.mean(sens) * 1e3),
           "iteration_samples_ms": np.round(times * 1e3, 4).tolist(),
           "x_final": res.x_final.tolist(), "fallback_steps": res.fallback_steps,
           "relaxed_steps": res.relaxed_steps, **metrics.summary()}
    p_last = metrics.p[-1] if metrics.p and metrics.p[-1] is not None else P_NOMINAL
    S_last = metrics.Sp[-1] if metrics.Sp and metrics.Sp[-1] is not None else Sp
    out["p_est_final"] = np.asarray(p_last, float).tolist()
    out["Sp_final"] = np.asarray(S_last, float).tolist()
    if record:
        recorder.rec.update(scene=scene, dt=control_dt, delta=delta, method=method)
        recorder.rec["p_true"] = np.asarray(p_true, float).tolist()
        recorder.rec["p_est"] = [np.round(P_NOMINAL if p is None else p, 7).tolist()
                                 for p in metrics.p]
        recorder.rec["Sp_diag"] = [np.round(np.diag(np.asarray(Sp if S is None else S)),
                                            12).tolist() for S in metrics.Sp]
        out["record"] = recorder.rec
    return out
