"""The closed loop: plant → estimator → MPC → plant, with hooks; the one copy that the
experiments, ``superr bench`` and the live viewer all run.

At every control instant ``t = i · control_dt`` (``i = 0, 1, ...``) a :class:`ClosedLoop`

1. calls ``prepare(t, loop)``, if given: the place to move exogenous objects (obstacles),
   update their trackers and set predicted centres. At ``t = 0`` it runs once, before the
   MPC's warm start (``mpc.reset``), and not again before the first step;
2. asks the estimator for an :class:`~superr.Estimate` and sets the reference
   ``reference(t) -> (N+1, nx)`` with ``mpc.problem.set_reference(x_ref=...)``;
3. plans with ``mpc.step(estimate, t=t)`` and calls every hook's ``step(loop, info)``;
4. applies the command to the plant, checks ``keepout(x, t + control_dt)`` on the new true
   state and the fallback limit (``"qp_failure"``), and, if the run goes on, hands the
   estimator the command and the new true state.

Interfaces (duck-typed, small):

- estimator: ``estimate() -> Estimate`` (what the planner gets now) and
  ``observe(u, x_true)`` (the plant applied ``u`` and is now at ``x_true``: predict, then
  measure). :class:`FilterEstimator` wraps a Kalman filter (e.g.
  :class:`~superr.estimation.UnscentedKalmanFilter`) and its measurement model;
  :class:`PerfectEstimator` hands the planner the true state (benchmarks, tests).
- hooks: objects with optional ``start(loop)`` (after the warm start) and
  ``step(loop, info)`` (after each plan, before the plant moves; ``info`` a
  :class:`StepInfo`), called in the order given. A hook's exception propagates and ends
  the run: hooks are user code and a silent failure would hide a bug. A hook that must
  never stop the loop (the live viewer, :class:`superr.viz.live.LiveHook`) catches its
  own errors.

Assumes the plant's period (``plant.model.dt``) is the MPC's ``control_dt``. Randomness
comes only from the plant's and the estimator's generators, drawn in a fixed order (plant
noise, then the measurement), so a seed gives one trajectory.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..estimate import Estimate
from ..estimation import sample_measurement
from ..exceptions import InputError
from ..validation import as_covariance, as_vector
from .plant import Plant

__all__ = ["ClosedLoop", "FilterEstimator", "LoopResult", "PerfectEstimator", "StepInfo"]


@dataclass
class StepInfo:
    """What one control instant did (handed to every hook's ``step``).

    Attributes
    ----------
    t : time [s] of the instant.
    x_true : (nx,) true state at ``t``, before the command (a copy).
    estimate : the :class:`~superr.Estimate` the MPC planned from.
    x_ref : (N+1, nx) reference set for this plan, or None (no ``reference``).
    result : the MPC's :class:`~superr.mpc.StepResult`.
    u : (nu,) the command sent to the plant (``result.u``).
    """

    t: float
    x_true: np.ndarray
    estimate: Estimate
    x_ref: np.ndarray | None
    result: object
    u: np.ndarray


@dataclass
class LoopResult:
    """Per-step records of one :meth:`ClosedLoop.run`.

    Attributes
    ----------
    outcome : None if every step ran, else why the run stopped (a ``keepout`` outcome or
        ``"qp_failure"``).
    steps : steps planned (the last one included when the run stopped).
    t : (steps,) times [s] of the steps.
    timings : ``{key: (steps,) [s]}`` for every key of the steps' ``timings`` (``total``
        and the phases); a key missing in a step counts 0 there.
    status : (steps,) each step's ``StepResult.status``.
    fallback_steps, relaxed_steps : steps that reused the shifted plan / needed slack.
    x_final : (nx,) true state at the end.
    """

    outcome: str | None
    steps: int
    t: np.ndarray
    timings: dict
    status: list
    fallback_steps: int
    relaxed_steps: int
    x_final: np.ndarray

    @property
    def completed(self) -> bool:
        """Every step ran (no keep-out, no fallback limit)."""
        return self.outcome is None

    @property
    def status_counts(self) -> dict:
        """``{status: number of steps}``."""
        out: dict = {}
        for s in self.status:
            out[s] = out.get(s, 0) + 1
        return out


class FilterEstimator:
    """A filter with its sensor: ``observe`` samples a measurement of the true state and
    runs ``filter.step(u, p, z)``.

    Parameters
    ----------
    filter : e.g. :class:`~superr.estimation.UnscentedKalmanFilter`; needs
        ``estimate(p=, Sp=)`` and ``step(u, p, z)``.
    measurement : its measurement model (sampled with
        :func:`~superr.estimation.sample_measurement`).
    rng : ``np.random.Generator`` of the measurement noise.
    p, Sp : parameters (npar,) the filter predicts with and hands to the planner, and their
        covariance (None: not estimated).
    """

    def __init__(self, filter, measurement, rng: np.random.Generator, *, p=None, Sp=None):
        if not isinstance(rng, np.random.Generator):
            raise InputError("rng", "an np.random.Generator", type(rng).__name__)
        self.filter, self.measurement, self.rng = filter, measurement, rng
        self.p, self.Sp = p, Sp

    def estimate(self) -> Estimate:
        """The filter's current estimate, with this estimator's ``p`` and ``Sp``."""
        return self.filter.estimate(p=self.p, Sp=self.Sp)

    def observe(self, u, x_true) -> None:
        """Sample a measurement of ``x_true`` (nx,) and run ``filter.step(u, p, z)``."""
        self.filter.step(u, self.p, sample_measurement(self.measurement, x_true, self.rng))


class PerfectEstimator:
    """The plant's true state as the estimate, with fixed covariances.

    Parameters
    ----------
    plant : the :class:`Plant` whose state is handed out.
    Sx : (ndx, ndx) state covariance to report (None: none).
    p, Sp : (npar,) parameters and (npar, npar) covariance to report (None: none).
    """

    def __init__(self, plant: Plant, *, Sx=None, p=None, Sp=None):
        m = plant.model
        self.plant = plant
        self.Sx = None if Sx is None else as_covariance("Sx", Sx, m.ndx)
        self.p = None if p is None else as_vector("p", p, m.npar).copy()
        self.Sp = None if Sp is None else as_covariance("Sp", Sp, m.npar)

    def estimate(self) -> Estimate:
        """The plant's true state and time, with the fixed ``Sx``, ``p`` and ``Sp``."""
        return Estimate(x=self.plant.x.copy(), Sx=None if self.Sx is None else self.Sx.copy(),
                        p=None if self.p is None else self.p.copy(), Sp=self.Sp,
                        t=self.plant.t)

    def observe(self, u, x_true) -> None:
        """Nothing to do: :meth:`estimate` reads the plant."""


class ClosedLoop:
    """An MPC closing the loop on a plant through an estimator (see the module docstring).

    Parameters
    ----------
    plant : the true system (:class:`Plant`), its period the MPC's ``control_dt``.
    estimator : ``estimate()`` / ``observe(u, x_true)`` (:class:`FilterEstimator`,
        :class:`PerfectEstimator` or your own).
    mpc : the :class:`~superr.MPC`.
    reference : ``reference(t) -> (N+1, nx)`` knot references from ``t`` [s], set every
        step (None: keep the problem's reference).
    hooks : objects with optional ``start(loop)`` and ``step(loop, info)``.
    prepare : ``prepare(t, loop)``, once per control instant before planning.
    keepout : ``keepout(x, t) -> outcome or None`` on the new true state; an outcome
        (a string) stops the run.
    max_fallbacks : stop with ``"qp_failure"`` after more consecutive fallback steps than
        this (None: never).
    scene : what viewers draw beside the robot (walls, obstacles, waypoints: the scene of
        a :mod:`superr.viz.replay` record), or None.

    Attributes
    ----------
    t : time [s] of the current instant; ``x_ref`` : the reference set there;
    info : the last :class:`StepInfo` (None before the first step).
    """

    def __init__(self, plant: Plant, estimator, mpc, *, reference=None, hooks=(),
                 prepare=None, keepout=None, max_fallbacks: int | None = None,
                 scene: dict | None = None):
        if not isinstance(plant, Plant):
            raise InputError("plant", "a superr.sim.Plant", type(plant).__name__)
        for name in ("estimate", "observe"):
            if not callable(getattr(estimator, name, None)):
                raise InputError("estimator", "an object with estimate() and observe(u, x)",
                                 type(estimator).__name__)
        if abs(plant.model.dt - mpc.control_dt) > 1e-12:
            raise InputError("plant", f"a plant with period control_dt={mpc.control_dt}",
                             f"dt={plant.model.dt}")
        for name, fn in (("reference", reference), ("prepare", prepare),
                         ("keepout", keepout)):
            if fn is not None and not callable(fn):
                raise InputError(name, "a callable or None", type(fn).__name__)
        self.hooks = tuple(hooks)
        for h in self.hooks:
            if not (hasattr(h, "start") or hasattr(h, "step")):
                raise InputError("hooks", "objects with start(loop) and/or step(loop, info)",
                                 type(h).__name__)
        self.plant, self.estimator, self.mpc = plant, estimator, mpc
        self.reference, self.prepare, self.keepout = reference, prepare, keepout
        self.max_fallbacks, self.scene = max_fallbacks, scene
        self.dt = mpc.control_dt
        self.t, self.x_ref, self.info = 0.0, None, None

    def run(self, steps: int) -> LoopResult:
        """Warm-start the MPC at ``t = 0``, then run up to ``steps`` control steps."""
        if not (isinstance(steps, (int, np.integer)) and steps >= 1):
            raise InputError("steps", "a positive int", repr(steps))
        self._start()
        rec = _Records(int(steps))
        fails, outcome, i = 0, None, 0
        for i in range(int(steps)):
            info = self._plan(i)
            rec.add(i, info)
            fails = fails + 1 if info.result.fallback else 0
            x = self.plant.step(info.u)
            if self.keepout is not None:
                outcome = self.keepout(x, info.t + self.dt)
            if outcome is None and self.max_fallbacks is not None and fails > self.max_fallbacks:
                outcome = "qp_failure"
            if outcome is not None:
                break
            self.estimator.observe(info.u, x)
        return rec.result(outcome, i + 1, self.plant.x.copy())

    def _set_reference(self, t: float) -> None:
        if self.reference is not None:
            self.x_ref = self.reference(t)
            self.mpc.problem.set_reference(x_ref=self.x_ref)

    def _start(self) -> None:
        """``t = 0``: reference, ``prepare``, warm start from the first estimate, hooks."""
        self.t, self.info = 0.0, None
        self._set_reference(0.0)
        if self.prepare is not None:
            self.prepare(0.0, self)
        est = self.estimator.estimate()
        self.mpc.reset(est.x, est.p)
        for h in self.hooks:
            if hasattr(h, "start"):
                h.start(self)

    def _plan(self, i: int) -> StepInfo:
        """Step ``i``: ``prepare`` (from the second on), estimate, reference, plan, hooks."""
        t = i * self.dt
        self.t = t
        if i > 0 and self.prepare is not None:
            self.prepare(t, self)
        est = self.estimator.estimate()
        self._set_reference(t)
        res = self.mpc.step(est, t=t)
        self.info = info = StepInfo(t=t, x_true=self.plant.x.copy(), estimate=est,
                                    x_ref=self.x_ref, result=res, u=res.u)
        for h in self.hooks:
            if hasattr(h, "step"):
                h.step(self, info)
        return info


class _Records:
    """Preallocated per-step records of one run."""

    def __init__(self, steps: int):
        self.steps = steps
        self.t = np.zeros(steps)
        self.timings: dict = {}
        self.status: list = []
        self.fallback = self.relaxed = 0

    def add(self, i: int, info: StepInfo) -> None:
        res = info.result
        self.t[i] = info.t
        for k, v in res.timings.items():
            arr = self.timings.get(k)
            if arr is None:
                arr = self.timings[k] = np.zeros(self.steps)
            arr[i] = v
        self.status.append(res.status)
        self.fallback += bool(res.fallback)
        self.relaxed += bool(res.relaxed)

    def result(self, outcome, n: int, x_final) -> LoopResult:
        return LoopResult(outcome=outcome, steps=n, t=self.t[:n].copy(),
                          timings={k: v[:n].copy() for k, v in self.timings.items()},
                          status=self.status, fallback_steps=self.fallback,
                          relaxed_steps=self.relaxed, x_final=x_final)
