"""Algorithm 1 (SuperR-MPC): warm start, real-time SQP step, send u0, shift, re-linearise.

``MPC.reset`` solves the deterministic problem (SOLVEDETERMINISTIC) for the warm start; the
first ``step`` calls it with its estimate if nobody did.
Each ``MPC.step(estimate)`` then

1. hands the estimate's covariances to the sources and moves predicted obstacles,
2. linearises at the shifted warm start, computes the feedback gains (COMPUTEGAINS) from the
   previous multipliers, propagates every source (COMPUTESENSITIVITIES) and tightens,
3. runs ``sqp_iter`` SQP iterations (real-time iteration: one by default) from the warm
   start with the new ``x̂0``, and returns ``u0`` (SENDCOMMAND),
4. shifts the solution for the next step (SHIFTSOLUTION).

D-MPC, PS-MPC and SuperR-MPC are this class with no sources, ``[Parameters]`` and all
sources. A failed QP never raises. By default every step solves the exact-penalty QP (ℓ1 slack on
the state constraints; ``status="soft"`` when a slack is active); if that fails, input
back-offs get a slack capped at the back-off (``status="soft_inputs"``: physical limits
are never relaxed); if that fails too, the shifted previous plan is used
(``status="shifted"``). Each step records what happened.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from .exceptions import InputError
from .problem import ShootingProblem
from .solver import PHASES, Solver
from .types import Estimate, as_vector, check_delta

OK = ("solved", "max_iter")


@dataclass
class StepResult:
    """What one MPC step did. ``u`` is the command; ``status`` is ``solved``, ``max_iter``
    (usable), ``soft`` (state constraints relaxed by slack this step), ``soft_inputs``
    (input back-offs given up too, never the limits) or ``shifted`` (previous plan
    reused)."""

    u: np.ndarray
    status: str  # see the class docstring
    qp_status: str
    iterations: int
    xs: np.ndarray
    us: np.ndarray
    Sx: np.ndarray | None
    Su: np.ndarray | None
    backoffs: list
    timings: dict = field(default_factory=dict)

    def __array__(self, dtype=None, copy=None):
        """The command: ``u = mpc.step(estimate)`` can be sent as it is (``np.asarray``)."""
        return np.array(self.u, dtype=dtype, copy=True)

    @property
    def fallback(self) -> bool:
        """No QP of this step had a solution: the shifted previous plan was used."""
        return self.status == "shifted"

    @property
    def relaxed(self) -> bool:
        """The step's QP needed slack (back-offs or state constraints given up somewhere)."""
        return self.status in ("soft", "soft_inputs")


class MPC:
    """Receding-horizon SuperR-MPC over a :class:`~superr.ShootingProblem`.

    Parameters
    ----------
    problem : the horizon (its model's ``dt`` is the knot spacing).
    sources : uncertainty sources (empty: D-MPC).
    delta : default risk level of every constraint.
    qp : backend name (see :func:`superr.qp.available_backends`).
    sqp_iter : SQP iterations per step (1 = real-time iteration).
    feedback : closed-loop gains for Π, Θ (COMPUTEGAINS); False uses K = 0.
    control_dt : control period [s] (default: the model's ``dt``); the warm start is
        shifted by ``control_dt / dt`` knots each step.
    warm_iter : SQP iterations of the deterministic warm start in :meth:`reset`.
    soft : solve the exact-penalty QP (ℓ1 slack on state constraints) every step. It has
        the hard QP's solution whenever that is feasible, so one QP per step suffices and a
        too-tight tightening degrades gracefully (``status="soft"``). False solves the hard
        QP first and only falls back to the soft one.
    soft_penalty : ℓ1 price of slack (see :class:`~superr.Solver`); too high a price makes
        the controller slam the rotors to fix a violation predicted only with probability δ.
    """

    def __init__(self, problem: ShootingProblem, sources=(), delta: float = 0.02, qp="piqp", *,
                 sqp_iter: int = 1, feedback: bool = True, control_dt: float | None = None,
                 warm_iter: int = 50, qp_options=None, soft: bool = True,
                 soft_penalty: float = 1e3):
        self.problem = problem
        self.solver = Solver(problem, qp=qp, feedback=feedback, qp_options=qp_options,
                             soft_penalty=soft_penalty)  # line search: reset only (RTI steps)
        self.sources = self.solver._check_sources(sources)
        self.delta = check_delta("delta", delta)
        if not (isinstance(sqp_iter, int) and sqp_iter >= 1):
            raise InputError("sqp_iter", "a positive integer", repr(sqp_iter))
        self.sqp_iter, self.warm_iter = sqp_iter, int(warm_iter)
        self.soft = bool(soft)
        dt = problem.model.dt
        self.control_dt = dt if control_dt is None else float(control_dt)
        if not (0 < self.control_dt <= dt + 1e-12):
            raise InputError("control_dt", f"a period in (0, dt={dt}]", repr(control_dt))
        self.fraction = self.control_dt / dt
        self.xs = self.us = self.res = None
        self.p = problem.model.p_nominal.copy()
        self.t = 0.0

    def reset(self, x0, p0=None, *, t: float = 0.0, us=None):
        """Warm start: the deterministic solution from ``x0`` (Algorithm 1, lines 1-5)."""
        pb = self.problem
        self.p = pb.check_p(p0)
        self.t = float(t)
        pb.set_time(self.t)
        for s in self.sources:
            s.prepare(pb, self.t)
        plan = self.solver.solve(x0, self.p, us=us, max_iter=self.warm_iter)
        self.xs, self.us, self.res = plan.xs, plan.us, plan.qp
        return plan

    def step(self, estimate: Estimate, t: float | None = None) -> StepResult:
        """One MPC iteration from an :class:`~superr.Estimate`; returns the command and what
        happened."""
        pb, m = self.problem, self.problem.model
        if not isinstance(estimate, Estimate):
            estimate = Estimate(x=estimate)
        x0 = as_vector("estimate.x", estimate.x, m.nx)
        p = self.p if estimate.p is None else as_vector("estimate.p", estimate.p, m.npar)
        if self.xs is None:  # Algorithm 1, lines 1-5: warm start from the first estimate
            self.reset(x0, p, t=0.0 if t is None else t)
            t = self.t
        self.t = self.t + self.control_dt if t is None else float(t)
        T = dict.fromkeys(PHASES, 0.0)
        t0 = time.perf_counter()
        pb.set_time(self.t)
        for s in self.sources:
            s.update(estimate)
            s.prepare(pb, self.t)
        # the QP variants tried in turn: (soft kind, status when it is the one that solved)
        chain = ([("state", None), ("all", "soft_inputs")] if self.soft else
                 [(False, None), ("state", "soft"), ("all", "soft_inputs")])
        it, qp_status = 0, "none"
        for i, (kind, label) in enumerate(chain):
            xs, us, status, n, res, ex = self.solver.iterate(
                x0, p, self.sources, self.delta, self.xs, self.us, max_iter=self.sqp_iter,
                warm=self.res if i == 0 else None, timings=T, soft=kind)
            it += n
            if i == 0:
                qp_status = res.status if res is not None else "none"
            if status in OK:
                if label is not None:
                    status = label
                elif kind == "state" and np.max(self.solver.soft("state")[0].slack(res.x),
                                                initial=0.0) > 1e-6:
                    status = "soft"  # the exact-penalty QP had to use slack
                break
        else:  # no QP solution at all: reuse the shifted previous plan
            status, xs, us, res = "shifted", self.xs, self.us, None
        u = us[0].copy()
        self.xs, self.us = pb.shift(xs, us, p, self.fraction,
                                    lin=ex.get("lin") if status != "shifted" else None)
        # the solver turns it into the warm start (zero step, these multipliers)
        self.res = res if status in OK + ("soft", "soft_inputs") else None
        T["total"] = time.perf_counter() - t0
        return StepResult(u=u, status=status, qp_status=qp_status, iterations=it, xs=xs, us=us,
                          Sx=ex["Sx"], Su=ex["Su"], backoffs=ex["betas"] or [], timings=T)
