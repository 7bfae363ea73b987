"""Simulation: the "true" plant the controllers are judged on, and the closed loop.

- :class:`Plant`: true parameters, process noise, input saturation.
- :class:`ClosedLoop`: plant → estimator → :class:`~superr.MPC` → plant with hooks, the
  one loop that the experiments, ``superr bench`` and the live viewer (``--viz``) run;
  :class:`FilterEstimator` (a Kalman filter and its sensor) and :class:`PerfectEstimator`
  (the true state) are its estimators, :class:`StepInfo` what hooks see each step and
  :class:`LoopResult` the per-step records of a run.
"""

from .closed_loop import ClosedLoop, FilterEstimator, LoopResult, PerfectEstimator, StepInfo
from .plant import Plant

__all__ = ["ClosedLoop", "FilterEstimator", "LoopResult", "PerfectEstimator", "Plant",
           "StepInfo"]
