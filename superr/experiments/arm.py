"""The arm showcase (issue 22, beyond the paper): a Panda carrying an uncertain payload past an
uncertain obstacle, D-MPC vs PS-MPC vs SuperR-MPC vs Adaptive-SuperR-MPC, closed loop.

Setting (our choices; fixed for all methods):

- Robot: example-robot-data's Panda, fingers locked (nq = nv = nu = 7), torque-controlled,
  gravity, symplectic Euler; the torque limits are the URDF's efforts (87 N·m on joints 1-4,
  12 N·m on 5-7), hard bounds of the MPC (its command is projected onto them if need be).
- Payload rigidly held at ``panda_hand``: nominal mass 1.5 kg with its centre of mass
  0.10 m along the hand's z (between the fingertips, ``panda_hand_tcp``); per payload set
  the true mass is drawn from N(1.5, 0.3²) kg and the CoM offset from N(nominal, 0.02² I) m.
  Why these values: Franka rates the Panda for 3 kg; 1.5 ± 3σ (0.6-2.4 kg) stays inside it,
  and at +3σ (2.4 kg, CoM 16 cm out) the gravity torques along the carry peak at 42 N·m
  (joint 2, limit 87) and 4.4 N·m (joint 6, limit 12), so a real Panda lifts every drawn
  payload with its torque limits to spare for the motion.
- Task: carry the payload in 2 s (minimum-jerk timing, from t = 0.2 s) along the straight
  hand line from (0.45, −0.30, 0.40) m to (0.45, 0.30, 0.40) m, hand pointing down, over a
  table whose top is at z = 0.20 m; the run lasts 3 s. The joint reference is the inverse
  kinematics of that line (solved once, nominal); the cost tracks it (``w_q``, ``w_v``).
- Collision spheres: the hand, r 0.08 m at ``panda_hand``; the payload, r 0.06 m at
  ``panda_hand_tcp``. Both must stay above the table and clear of the obstacle, a sphere of
  radius 0.06 m at (0.56, 0.0, 0.30) m (a box on the table's edge side of the line): on the
  straight line the payload's sphere would cut 1 cm into it, so the arm must swerve or lift
  and the obstacle's constraint binds for the ≈ 0.3 s it takes to pass. (Chosen so that
  D-MPC fails in about half the trials: 6/9, 8/16 and 6/16 successes on seeds 0, 1, 2 of
  short campaigns; an obstacle 1 cm closer to the line made D-MPC fail 67-89 %.)
- MPC: N 12 knots of 0.05 s (0.6 s), replanned at 50 Hz (control_dt 0.02 s), δ 0.02 per
  row, one SQP iteration per step (RTI), feedback gains of the solver.
- Sensors: joint encoders, noise s.d. ``enc_sd`` = 1 mrad (positions only); a UKF on
  (q, v) (a fixed-base arm's state is a vector space) with the nominal payload, process
  noise ``Q_ukf`` sized to cover the payload's unmodelled torque; the obstacle's centre from
  a detector with noise s.d. 1 cm per axis, tracked by the constant-velocity
  :class:`~superr.estimation.ObstacleTracker` (started 0.5 s before the carry).
- Plant: the true payload, process noise ``Q_plant`` (joint velocity s.d. 1 mrad/s per
  step), torques clipped to the limits.
- Moving variant (``settings={"obstacle_velocity": [...]}``, :data:`CROSSING`): the obstacle
  crosses the hand's line along −x at 0.1 m/s, on it at t = 1.2 s.
- Methods: D-MPC (no sources), PS-MPC (payload ``Parameters`` source, Σp the prior's),
  SuperR-MPC (state estimate, payload, process noise, obstacle estimate), and
  Adaptive-SuperR-MPC (SuperR-MPC's sources with a :class:`~superr.estimation.JointUKF`
  estimating the payload's mass and CoM online, handing ``p̂, Σp`` to the planner; state
  noise ``Q_joint``). ``FIXED`` (the ablation, not in the default list) is the same joint
  filter's tuning with the payload held fixed at its prior.
- Success: no contact of a true sphere with the table or the true obstacle at any step,
  every torque command inside the limits, the hand within ``goal_tol`` = 3 cm of the goal
  at the end; else ``table``, ``obstacle``, ``torque``, ``goal`` or ``qp_failure``.
- Common random numbers: payload set ``j`` and noise seed ``k`` are the same for every
  method; nothing a controller or an estimator reads comes from the truth except through a
  sampled measurement (``tests/test_arm.py`` replays measurements on another truth).
"""

from __future__ import annotations

import numpy as np

from ..qp import DEFAULT_QP
from .arm_trial import FIXED, KNOWN, run_arm_trial
from .campaign import run_campaign, trial_seeds
from .closed_loop import ADAPTIVE, ALL_METHODS

SETTINGS = dict(
    N=12, dt=0.05, control_dt=0.02, delta=0.02, T=3.0, t_start=0.2, move=2.0,
    mass=1.5, mass_sd=0.3, com=[0.0, 0.0, 0.10], com_sd=0.02,           # [kg], [m]
    start=[0.45, -0.30, 0.40], goal=[0.45, 0.30, 0.40], z_table=0.20,    # [m]
    obstacle=[0.56, 0.0, 0.30], obstacle_velocity=[0.0, 0.0, 0.0], radius=0.06,
    r_hand=0.08, r_payload=0.06, goal_tol=0.03,
    w_q=100.0, w_v=1.0, w_u=1e-4,
    enc_sd=1e-3, q_plant_v=1e-6, q_ukf_q=1e-8, q_ukf_v=1e-4, q_joint_v=1e-6,
    det_sd=0.01, accel_psd=0.01, v0_var=0.04, warmup=0.5, param_rw=1e-6)
CROSSING = {"obstacle": [0.57, 0.0, 0.31], "obstacle_velocity": [-0.1, 0.0, 0.0]}


def specs(payloads=10, seeds=10, seed=0, methods=ALL_METHODS, qp=DEFAULT_QP, settings=None,
          out=None):
    """``payloads × seeds`` trials per method; payload set ``j`` and noise seed ``k`` are the
    same for every method (common random numbers). ``out``: each trial writes its replay
    record under it (:mod:`superr.experiments.arm_record`)."""
    pseeds, nseeds = trial_seeds(seed, 2)
    ps, ns = trial_seeds(pseeds, payloads), trial_seeds(nseeds, seeds)
    return [{"key": f"{m}/{j}/{k}", "method": m, "param_set": j, "noise_seed": k,
             "index": j * seeds + k, "payload_seed": ps[j], "seed": ns[k], "qp": qp,
             "settings": settings or {}, **({"out": out} if out else {})}
            for m in methods for j in range(payloads) for k in range(seeds)]


def true_payload(payload_seed, s=SETTINGS) -> np.ndarray:
    """The payload set's true ``[m, c_x, c_y, c_z]``: N(nominal, prior) (mass kept ≥ 0.2 kg)."""
    rng = np.random.default_rng(payload_seed)
    m = max(s["mass"] + s["mass_sd"] * rng.standard_normal(), 0.2)
    return np.r_[m, np.asarray(s["com"], float) + s["com_sd"] * rng.standard_normal(3)]


def trial(spec: dict, hooks=()) -> dict:
    """Campaign trial: one method, one payload set, one noise seed (``hooks``: ClosedLoop
    hooks, in-process runs only)."""
    s = {**SETTINGS, **spec.get("settings", {})}
    return run_arm_trial(spec, s, true_payload(spec["payload_seed"], s), hooks)


def run(trials=None, payloads=10, seeds=10, seed=0, workers=None, qp=DEFAULT_QP,
        progress=True, results_path=None, methods=ALL_METHODS, settings=None,
        scheduler=None, record_dir=None):
    """Run the campaign (``trials`` per method, if given, keeps the first ones of the
    ``payloads × seeds`` grid); resumable through ``results_path`` (JSON lines).
    ``record_dir``: the trials run write their replay records there (``superr viz``)."""
    sp = specs(payloads, seeds, seed, methods, qp, settings, record_dir)
    if trials is not None:
        sp = [s for s in sp if s["index"] < trials]
    return run_campaign(trial, sp, results_path, workers=workers, progress=progress,
                        desc="arm", scheduler=scheduler)


__all__ = ["ADAPTIVE", "CROSSING", "FIXED", "KNOWN", "SETTINGS", "run", "specs", "trial",
           "true_payload"]
