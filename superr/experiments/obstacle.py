"""The hardware obstacle experiment (§VII-B2, Fig. 5), simulated: D-MPC vs PS-MPC vs SuperR-MPC.

Setting (paper): 50 Hz control, N 8, Δt 0.05 s, δ 0.02, Table I hardware weights; a 1.5 m
straight line past a cylindrical obstacle of radius 0.3 m; the quadrotor (bounding sphere
0.35 m) carries an unmodelled 46 g mass hanging on a 0.12 m rope from a point 0.23 m from
its centre; Σp 5e-4 I about the nominal p̂ = [1.088, 0, 0, 0]; motion-capture poses of the
robot and of the obstacle with injected noise 5e-3 I; the initial state varies; 20 trials
per method.

Choices (fixed for all methods; the paper is silent):

- The line runs along x from (0, 0, 1) to (1.5, 0, 1). The reference moves along it at
  0.5 m/s (3 s, reference velocity 0.5 m/s) and then holds the end at rest; a run lasts 5 s.
- The obstacle is a vertical cylinder at (0.75, 0.05) (0.05 m off the line, so going round
  it on the −y side is preferred), kept out by a :class:`~superr.constraints.CylinderWall`
  (``side="outside"``, ``robot_radius=0.35``): clearance 0.65 m in x-y, 0.10 m at both
  ends of the line. A trial fails with ``obstacle`` when the true robot sphere enters it.
- The extra mass rides rigidly at the end of the +x arm, 0.12 m below it (the rope hangs
  straight; its swing is not simulated): true mass 1.134 kg, true CoM offset
  0.046·(0.23, 0, −0.12)/1.134 = (9.3, 0, −4.9) mm, the same in every trial.
- The robot's measurement is its pose (position and attitude, what motion capture gives),
  noise 5e-3 I on the 6-D pose tangent; the UKF estimates the velocities. It runs 1 s
  before the start on the robot hovering there (take-off and wait), so the run starts from a
  converged estimate.
- The obstacle's noisy position (5e-3 I, 3-D) feeds the same constant-velocity
  :class:`~superr.estimation.ObstacleTracker` as in the crossing experiment (white
  acceleration 0.05 m²/s³, prior velocity s.d. 0.5 m/s; it is not told the dummy is
  static), also started 1 s early. Every method plans around its predicted mean (x-y);
  SuperR-MPC adds its covariance through an :class:`~superr.uncertainty.ObstacleEstimate`.
- Initial state: hover at the start plus a uniform offset of ±5 cm per position axis and a
  uniform velocity of ±5 cm/s per axis; noise streams differ per trial and are shared by
  the methods (trial ``i`` sees the same initial state and noise draws).
- Adaptive-SuperR-MPC (beyond the paper) is SuperR-MPC with the joint state–parameter UKF
  (:mod:`superr.experiments.closed_loop`); it learns the hanging mass in flight.
- Everything else is :mod:`superr.experiments.closed_loop` (plant noise, UKF tuning,
  outcomes ``obstacle`` / ``lost_control`` / ``qp_failure``).

Known limits of this reading: start and end of the line are only 0.10 m outside the
clearance, less than SuperR-MPC's back-off (≈ 0.08 m at knot 1 to ≈ 0.29 m at knot 8), so
its first steps are infeasible at δ 0.02 and run on the MPC's ℓ1-slack fallback. The
hanging mass's unmodelled 0.10 N·m torque leaves a steady offset of ≈ 0.65 m along +x at
the end (no integral action; success only counts collisions and loss of control).
"""

from __future__ import annotations

import json
import os

import numpy as np

from ..constraints import CylinderWall
from ..estimation import ObstacleTracker
from ..exceptions import InputError
from ..qp import DEFAULT_QP
from ..uncertainty.obstacle import ObstacleEstimate
from .campaign import run_campaign, trial_seeds
from .closed_loop import (
    ALL_METHODS,
    P_NOMINAL,
    hover_state,
    in_process,
    run_trial,
    uses_superr_sources,
)

PAPER = {"D-MPC": 11 / 20, "PS-MPC": 17 / 20, "SuperR-MPC": 20 / 20, "iteration_ms": 13.57}
EXTRA_MASS, ARM, ROPE = 0.046, 0.23, 0.12  # [kg], [m], [m]
SETTINGS = dict(N=8, dt=0.05, control_dt=0.02, delta=0.02, Sp=5e-4, T=5.0,
                start=[0.0, 0.0, 1.0], goal=[1.5, 0.0, 1.0], speed=0.5,      # [m], [m/s]
                obstacle=[0.75, 0.05, 1.0], obstacle_velocity=[0.0, 0.0, 0.0],
                radius=0.3, robot_radius=0.35, meas_cov=5e-3, obstacle_meas_cov=5e-3,
                measurement="pose", x0_pos=0.05, x0_vel=0.05,                 # [m], [m/s]
                tracker="cv", accel_psd=0.05, v0_var=0.25, warmup=1.0)  # [m²/s³], [m²/s²], [s]


def true_parameters(extra_mass=EXTRA_MASS, arm=ARM, rope=ROPE, p_nominal=P_NOMINAL):
    """``[m, x_m, y_m, z_m]`` with a point mass at ``(arm, 0, -rope)`` in the body frame."""
    m0 = p_nominal[0]
    m = m0 + extra_mass
    com = (m0 * np.asarray(p_nominal[1:]) + extra_mass * np.array([arm, 0.0, -rope])) / m
    return np.r_[m, com]


def reference_state(t, s=SETTINGS):
    """Along the line from ``start`` to ``goal`` at ``speed``, then at rest at the goal."""
    a, b = np.asarray(s["start"], float), np.asarray(s["goal"], float)
    L = np.linalg.norm(b - a)
    e, dur = (b - a) / L, L / s["speed"]
    tt = min(max(t, 0.0), dur)
    x = hover_state(a + e * s["speed"] * tt)
    if 0.0 <= t < dur:
        x[3:6] = s["speed"] * e
    return x


def make_reference(N, dt, s=SETTINGS):
    """Reference callback ``ref(t)`` → (N+1, 13) states of :func:`reference_state` every ``dt``."""

    def ref(t):
        return np.stack([reference_state(t + k * dt, s) for k in range(N + 1)])
    return ref


def obstacle_center(t, s=SETTINGS):
    """True obstacle centre (3,) [m] at time ``t`` (constant velocity from ``obstacle``)."""
    return np.asarray(s["obstacle"], float) + t * np.asarray(s["obstacle_velocity"], float)


def make_tracker(z0, t0, s=SETTINGS):
    """The obstacle's tracker at time ``t0`` [s], started from a first measurement ``z0`` (3,):
    constant velocity (``"cv"``) or known to be static (``"static"``)."""
    R = s["obstacle_meas_cov"] * np.eye(3)
    if s["tracker"] == "static":
        return ObstacleTracker.static(z0, meas_cov=R, t0=t0)
    if s["tracker"] == "cv":
        return ObstacleTracker(3, meas_cov=R, accel_psd=s["accel_psd"], x0_pos=z0,
                               v0_var=s["v0_var"], t0=t0)
    raise InputError("settings['tracker']", "'cv' or 'static'", repr(s["tracker"]))


class ObstacleScene:
    """The true obstacle, its noisy measurements and tracker, and the ``prepare`` hook.

    One instance per trial; :meth:`prepare` is the ``prepare(t, loop)`` callback of the
    trial's :class:`~superr.sim.ClosedLoop`: it measures the true centre at ``t``, updates
    the tracker and sets the tracked mean as the constraint's predicted centres (for every
    method). The truth is read only by the measurement (:meth:`_measure`) and by
    :meth:`keepout`; the planner's constraint is built at the tracked mean
    (``tests/test_truth_leak.py`` replays the measurements with another truth).
    """

    def __init__(self, s, rng: np.random.Generator, record: bool = False):
        self.s, self.rng, self.record = s, rng, record
        self._L = np.sqrt(s["obstacle_meas_cov"]) * np.eye(3)
        dtc, n_warm = s["control_dt"], int(round(s["warmup"] / s["control_dt"]))
        self.tracker = make_tracker(self._measure(-n_warm * dtc), -n_warm * dtc, s)
        for k in range(n_warm - 1, 0, -1):  # tracked before the quadrotor starts
            self.tracker.step(dtc, self._measure(-k * dtc))
        # the planner's obstacle sits where the tracker believes it is, never at the truth
        self.constraint = CylinderWall(np.array(self.tracker.position[:2], float),
                                       s["radius"], side="outside",
                                       robot_radius=s["robot_radius"], name="obstacle")
        self.source = ObstacleEstimate(self.constraint, self.tracker)
        self.last_t = -dtc if n_warm else 0.0
        self.min_clearance = np.inf  # [m] smallest free distance seen by keepout
        self.log = {"radius": s["radius"], "centers": [], "centers_est": [], "cov": []}

    def _measure(self, t):
        return obstacle_center(t, self.s) + self._L @ self.rng.standard_normal(3)

    def prepare(self, t, loop):
        """Measure at ``t``, update the tracker, set the predicted centres (every method) on
        ``loop.mpc``'s problem."""
        mpc = loop.mpc
        if t > self.last_t:
            self.tracker.step(t - self.last_t, self._measure(t))
            self.last_t = t
        # every method plans around the tracked mean; SuperR-MPC's own ObstacleEstimate
        # predicts the same instant again for its solve and finds the prediction memoised
        pb = mpc.problem
        pb.set_prediction(self.constraint, self.source.predict(pb.N, pb.model.dt)[0])
        if self.record:
            self.log["centers"].append(np.round(obstacle_center(t, self.s), 5).tolist())
            self.log["centers_est"].append(np.round(self.tracker.position, 5).tolist())
            self.log["cov"].append(np.round(self.tracker.position_cov, 9).tolist())

    def keepout(self, x, t):
        """``"obstacle"`` if the true robot sphere meets the true obstacle at ``t``."""
        c = obstacle_center(t, self.s)[:2]
        free = float(np.linalg.norm(x[:2] - c) - self.constraint.clearance)
        self.min_clearance = min(self.min_clearance, free)
        return "obstacle" if free < 0.0 else None


def run_obstacle_trial(spec: dict, settings: dict, experiment: str, hooks=()) -> dict:
    """One trial of the obstacle or crossing experiment (shared by both); ``hooks`` are
    :class:`~superr.sim.ClosedLoop` hooks (in-process runs only)."""
    s = {**settings, **spec.get("settings", {})}
    rng_x0, rng_obs, rng_run = (np.random.default_rng(c) for c in
                                np.random.SeedSequence(spec["seed"]).spawn(3))
    x0 = hover_state(np.asarray(s["start"], float)
                     + rng_x0.uniform(-s["x0_pos"], s["x0_pos"], 3))
    x0[3:6] = rng_x0.uniform(-s["x0_vel"], s["x0_vel"], 3)
    record = bool(spec.get("out"))
    scene = ObstacleScene(s, rng_obs, record=record)
    extra = [scene.source] if uses_superr_sources(spec["method"]) else []
    info = {"walls": [], "obstacles": [scene.log], "robot_radius": s["robot_radius"],
            "waypoints": [s["start"], s["goal"]]}
    out = run_trial(method=spec["method"], reference=make_reference(s["N"], s["dt"], s),
                    keepout=scene.keepout, scene=info, T=s["T"], N=s["N"], dt=s["dt"],
                    control_dt=s["control_dt"], delta=s["delta"], Sp=s["Sp"] * np.eye(4),
                    p_true=true_parameters(), x0=x0, rng=rng_run, qp=spec.get("qp", DEFAULT_QP),
                    meas_cov=s["meas_cov"], hardware=True, extra_sources=extra,
                    constraints=[scene.constraint], record=record, plan_every=5,
                    prepare=scene.prepare, measurement=s["measurement"],
                    ukf_warmup=s["warmup"], hooks=hooks)
    xf = np.asarray(out["x_final"])
    out["goal_error"] = float(np.linalg.norm(xf[:3] - np.asarray(s["goal"], float)))
    out["min_clearance"] = scene.min_clearance
    out["x0"] = x0.tolist()
    if record:
        rec = out.pop("record")
        rec.update(experiment=experiment, trial=spec["index"], success=out["success"],
                   outcome=out["outcome"])
        path = os.path.join(spec["out"], experiment, spec["method"],
                            f"trial_{spec['index']:04d}.json")
        os.makedirs(os.path.dirname(path), exist_ok=True)
        with open(path, "w") as f:
            json.dump(rec, f)
        out["record_path"] = path
    return out


def trial(spec: dict, hooks=()) -> dict:
    """Campaign trial: one method, one seed (initial state, noise)."""
    return run_obstacle_trial(spec, SETTINGS, "obstacle", hooks)


def specs(trials=20, seed=0, methods=ALL_METHODS, qp=DEFAULT_QP, out=None, settings=None):
    """Trial ``i`` has the same seed for every method (common random numbers)."""
    seeds = trial_seeds(seed, trials)
    return [{"key": f"{m}/{i}", "method": m, "index": i, "seed": seeds[i], "qp": qp,
             "out": out, "settings": settings or {}} for m in methods for i in range(trials)]


def run(trials=20, seed=0, workers=None, qp=DEFAULT_QP, progress=True, out=None,
        results_path=None, methods=ALL_METHODS, settings=None, scheduler=None, hooks=()):
    """Run the campaign; ``hooks`` run every trial in this process (see racetrack.run)."""
    fn, workers = in_process(trial, hooks, workers, scheduler)
    return run_campaign(fn, specs(trials, seed, methods, qp, out, settings), results_path,
                        workers=workers, progress=progress, desc="obstacle",
                        scheduler=scheduler)

