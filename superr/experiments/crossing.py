"""The dynamic-obstacle crossing (Fig. 1), simulated: a ground robot crosses the quadrotor's path.

Setting (paper): as the hardware obstacle experiment (:mod:`superr.experiments.obstacle`:
50 Hz, N 8, Δt 0.05 s, δ 0.02, Table I hardware weights, the unmodelled 46 g mass, Σp
5e-4 I, pose noise 5e-3 I on robot and obstacle), but the obstacle is a wheeled robot
crossing the quadrotor's straight line perpendicularly, tracked with noisy motion capture
and predicted at constant velocity. The paper ran SuperR-MPC only (20/20); we run all three.

Choices (fixed for all methods; the paper is silent):

- The ground robot is a vertical cylinder of radius 0.3 m (the static obstacle's) moving at
  a constant 0.4 m/s along −y on the line x = 0.75 m. It crosses the quadrotor's line at
  t = 1.5 s, exactly when the reference passes x = 0.75 m: a collision course for a planner
  that ignores it. At t = 0 it is at (0.75, 0.6), 0.31 m clear of the robot's sphere.
- Its tracker is the same constant-velocity Kalman filter as in the obstacle experiment
  (position measurements 5e-3 I, white-acceleration intensity 0.05 m²/s³, prior velocity
  standard deviation 0.5 m/s), started 1 s before the quadrotor so its velocity estimate has
  settled; its prediction ``c + v t`` along the horizon sets every method's obstacle and
  its growing covariance feeds SuperR-MPC's :class:`~superr.uncertainty.ObstacleEstimate`.
- Everything else (line, reference, initial-state spread, mass, outcomes) as in
  :mod:`superr.experiments.obstacle`.
"""

from __future__ import annotations

from ..qp import DEFAULT_QP
from .campaign import run_campaign
from .closed_loop import ALL_METHODS, in_process
from .obstacle import SETTINGS as OBSTACLE_SETTINGS
from .obstacle import run_obstacle_trial, specs

PAPER = {"SuperR-MPC": 20 / 20}
SPEED = 0.4        # [m/s] ground robot, along -y
T_CROSS = 1.5      # [s] when it crosses y = 0 (the reference is then at x = 0.75 m)
SETTINGS = {**OBSTACLE_SETTINGS,
            "obstacle": [0.75, SPEED * T_CROSS, 1.0], "obstacle_velocity": [0.0, -SPEED, 0.0]}


def trial(spec: dict, hooks=()) -> dict:
    """Campaign trial: one method, one seed (initial state, noise)."""
    return run_obstacle_trial(spec, SETTINGS, "crossing", hooks)


def run(trials=20, seed=0, workers=None, qp=DEFAULT_QP, progress=True, out=None,
        results_path=None, methods=ALL_METHODS, settings=None, scheduler=None, hooks=()):
    """Run the campaign; ``hooks`` run every trial in this process (see racetrack.run)."""
    fn, workers = in_process(trial, hooks, workers, scheduler)
    return run_campaign(fn, specs(trials, seed, methods, qp, out, settings), results_path,
                        workers=workers, progress=progress, desc="crossing",
                        scheduler=scheduler)
