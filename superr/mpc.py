"""Algorithm 1 (SuperR-MPC): warm start, real-time SQP step, send u0, shift, re-linearise.

:meth:`MPC.reset` is lines 1-5 (SOLVEDETERMINISTIC: the deterministic solution is the warm
start); the first :meth:`MPC.step` calls it with its estimate if nobody did. Each
:meth:`MPC.step` is one pass of the loop, lines 6-12:

1. take the estimate ``x̂0, Σx0, p̂0, Σp0`` (the sources' data, for this step),
2. prepare the horizon at the step's time (predicted obstacles),
3. linearise at the shifted warm start, COMPUTEGAINS, COMPUTESENSITIVITIES, tighten and solve
   the QP — ``sqp_iter`` real-time SQP iterations (one by default),
4. SENDCOMMAND ``u0``,
5. SHIFTSOLUTION for the next step.

The step's contract (tested):

- a bad part of one estimate raises a :class:`~superr.SuperrError` naming it, for that step
  only: nothing of it is kept, and the next good estimate is planned as if it never came.
  Bad is a wrong shape, NaN or inf, a non-PSD covariance, a time that is not finite, goes
  backwards or jumps more than :data:`~superr.step.IMPLAUSIBLE` (10⁶) horizons ahead, and
  a value no sensor could mean, judged against the last plan: ``‖x̂0‖`` beyond
  10⁶ ``(1 + s)``, ``s`` the norm of the state that plan predicted for now, ``‖p̂0‖``
  beyond 10⁶ ``(1 + ‖p‖)`` of the last parameters, or a standard deviation (the square
  root of a covariance's largest diagonal entry) beyond the same bound. 10⁶ is where an
  estimate stops being something the QP can resolve: the cost is quadratic, so a
  deviation of 10⁶ outweighs the plan's own terms by 10¹², within 10⁴ of double
  precision's 10⁻¹⁶ and below every backend's relative tolerance. (Norms are Euclidean,
  in the state's coordinates; before the first plan there is no gate, and an estimate no
  plan can be made from fails the fresh solve below.)
- no warm start survives that the next step cannot linearise. For an ``x̂0`` farther
  than ``1 + s`` from the state the warm start predicted (a linearisation that far away
  says nothing about this state: so an absurd estimate the gate lets through, and the
  good one after it, each plan from scratch), a time past the horizon, a second
  ``"shifted"`` step in a row, or a warm start whose predicted state is not finite, the
  step starts from a fresh deterministic solve (:meth:`MPC.reset` at its own estimate; the
  step's QPs then start cold, so no backend's last answer survives either);
  ``s`` stays the smaller of the last two steps' (one absurd plan does not widen it).
  An exception from the maths of a step (a model, a source, the gains) at a warm start of
  earlier steps makes the step retry once from a fresh deterministic solve; if that fails
  too, the step raises a :class:`~superr.SuperrError` naming the cause (where it was
  raised and the original error, chained; ``estimate.x`` when the fresh plan's rollout,
  linearisation or gains are not finite or its sensitivities overflow, see
  :func:`superr.step.blame`), keeps nothing, and the next step starts afresh. So after
  one absurd estimate the next good one is planned normally: at once if the gate rejected
  it, from a fresh deterministic solve if it was planned (an absurd first estimate, with
  no plan to judge it by, can cost up to two more steps of the shifted plan);
- the command sent always lies inside the hard input bounds (the model's ``u_min``/``u_max``
  if it has them, and every :class:`~superr.constraints.InputBounds` of the problem),
  whatever the QP returned: it is projected, and ``status="projected"`` says so;
- a failed QP never raises, nor does a backend that raises (it counts as a failed QP, its
  words in ``qp_reason``); a user's own :class:`~superr.qp.QPBackend` works through every
  fallback (their backends are its :meth:`~superr.qp.QPBackend.twin`).

D-MPC, PS-MPC and SuperR-MPC are this class with no sources, ``[Parameters]`` and all
sources. By default every step solves the exact-penalty QP (ℓ1
slack on the state constraints); if that fails, input back-offs get a slack capped at the
back-off (physical limits are never relaxed); if that fails too, the shifted previous plan
is used. :class:`StepResult` ``status`` says which happened.
"""

from __future__ import annotations

import math
import time

import numpy as np

from .estimate import Estimate
from .exceptions import InputError, SuperrError
from .kernels import fast, plain
from .problem import ShootingProblem
from .qp import DEFAULT_QP
from .risk import BudgetTracker, RiskBudget
from .solver import PHASES, Iteration, Solver
from .step import IMPLAUSIBLE, STATUSES, StepResult, hard_input_bounds
from .step import blame as _blame
from .step import cause as _cause
from .step import check_time as _check_time
from .step import gate as _gate
from .validation import as_covariance, as_vector, check_delta

__all__ = ["IMPLAUSIBLE", "MPC", "STATUSES", "StepResult", "hard_input_bounds"]

_all = np.logical_and.reduce  # ndarray.all without its Python frame
_max = np.maximum.reduce


class MPC:
    """Receding-horizon SuperR-MPC over a :class:`~superr.ShootingProblem`.

    Parameters
    ----------
    problem : the horizon (its model's ``dt`` is the knot spacing).
    sources : uncertainty sources (empty: D-MPC); bound to the problem once, here.
    delta : default risk level of every constraint, or a :class:`~superr.RiskBudget`
        (then :attr:`risk` keeps the allocation, one pass after every step).
    qp : backend name (see :func:`superr.qp.available_backends`).
    sqp_iter : SQP iterations per step (1 = real-time iteration).
    feedback : closed-loop gains for Π, Θ (COMPUTEGAINS); False uses K = 0.
    control_dt : control period [s] (default: the model's ``dt``); the warm start is
        shifted by ``control_dt / dt`` knots each step.
    warm_iter : SQP iterations of the deterministic warm start in :meth:`reset` (a positive
        integer).
    soft : solve the exact-penalty QP (ℓ1 slack on state constraints) every step. It has
        the hard QP's solution whenever that is feasible, so one QP per step suffices and a
        too-tight tightening degrades gracefully (``status="soft"``). False solves the hard
        QP first and only falls back to the soft one.
    soft_penalty : ℓ1 price of slack (see :class:`~superr.Solver`); too high a price makes
        the controller slam the rotors to fix a violation predicted only with probability δ.
    """

    def __init__(self, problem: ShootingProblem, sources=(), delta: float = 0.02, qp=DEFAULT_QP, *,
                 sqp_iter: int = 1, feedback: bool = True, control_dt: float | None = None,
                 warm_iter: int = 50, qp_options=None, soft: bool = True,
                 soft_penalty: float = 1e3):
        self.problem = problem
        self.solver = Solver(problem, qp=qp, feedback=feedback, qp_options=qp_options,
                             soft_penalty=soft_penalty)  # line search: reset only (RTI steps)
        self.bound = self.solver.bind(sources)
        self.sources = [b.source for b in self.bound]
        self.risk = BudgetTracker(delta, problem) if isinstance(delta, RiskBudget) else None
        self.delta = check_delta("delta", delta) if self.risk is None else None
        for name, n in (("sqp_iter", sqp_iter), ("warm_iter", warm_iter)):
            if isinstance(n, bool) or not (isinstance(n, (int, np.integer)) and n >= 1):
                raise InputError(name, "a positive integer", repr(n))
        self.sqp_iter, self.warm_iter = int(sqp_iter), int(warm_iter)
        self.soft = bool(soft)
        # the QP variants tried in turn: (soft kind, status when it is the one that solved)
        self._chain = ([("state", None), ("all", "soft_inputs")] if self.soft else
                       [(False, None), ("state", "soft"), ("all", "soft_inputs")])
        for kind, _ in self._chain:  # their backends now: a backend that cannot twin says so
            if kind:
                self.solver.soft(kind)
        dt = problem.model.dt
        self.control_dt = dt if control_dt is None else float(control_dt)
        if not (0 < self.control_dt <= dt + 1e-12):
            raise InputError("control_dt", f"a period in (0, dt={dt}]", repr(control_dt))
        self.fraction = self.control_dt / dt
        self.u_lower, self.u_upper = hard_input_bounds(problem)
        if self.u_lower is not None:  # the command for a non-finite entry: the bounds' middle
            both = np.isfinite(self.u_lower) & np.isfinite(self.u_upper)
            mid = np.where(both, 0.5 * (self.u_lower + self.u_upper), 0.0)
            self._u_safe = np.clip(mid, self.u_lower, self.u_upper)
        self.horizon = problem.N * dt  # [s]
        self.xs = self.us = self.res = None
        self._checked_covs: dict = {}  # name -> (last matrix given, checked copy, max variance)
        self.p = problem.model.p_nominal.copy()
        self.t = 0.0
        self._clock = False  # a step or reset set the time
        self._scale = None  # (‖the warm start's state for now‖, ‖p‖): the gate
        self._last_scale = None  # the states' of the last step's plan
        self._shifted = 0  # "shifted" steps in a row
        self._p_scale = 0.0  # the norm of p at the last reset

    # -- Algorithm 1 --------------------------------------------------------------------------
    def reset(self, x0, p0=None, *, t: float = 0.0, us=None):
        """Lines 1-5: the deterministic solution from ``x0`` is the warm start."""
        self._last_scale = None
        return self._fresh(x0, p0, t, us)

    def _fresh(self, x0, p0, t, us=None):
        """:meth:`reset`, keeping the scale of the last step's plan (the gate's)."""
        self.p = self.problem.check_p(p0)
        self.t = _check_time(t, None)
        self.solver.prepare(self.bound, self.t)  # the warm start sees predicted obstacles
        plan = self.solver.solve_bound(x0, self.p, [], 0.5, us=us, max_iter=self.warm_iter)
        if self.risk is not None:
            self.risk.deltas = None  # a new run: a new allocation
        self.xs, self.us, self.res = plan.xs, plan.us, plan.qp
        self._clock, self._shifted = True, 0
        self._p_scale = math.sqrt(self.p @ self.p)
        self._keep_if_sound(False)
        return plan

    def step(self, estimate: Estimate, t: float | None = None) -> StepResult:
        """One MPC iteration (lines 6-12 of the paper's Algorithm 1) from an
        :class:`~superr.Estimate`; returns the command and what happened (see the step
        contract in the module docstring)."""
        estimate, x0, p, far = self._read_estimate(estimate)  # line 7, checked before use
        if t is not None:
            t = _check_time(t, self.t if self._clock else None, self.horizon)
        elif self._clock:
            t = self.t + self.control_dt
        else:
            t = 0.0
        if self.xs is not None and (far or t - self.t > self.horizon):
            self.xs = self.us = self.res = None  # the warm start does not cover this: afresh
        T = dict.fromkeys(PHASES, 0.0)
        t0 = time.perf_counter()
        for b in self.bound:  # this step's covariances (each source checks before storing)
            b.source.update(b.data, estimate)
        it, status, first, n = self._plan(x0, p, t, T)  # lines 8-10
        xs, us = (it.xs, it.us) if status != "shifted" else (self.xs, self.us)
        (u, projected), plan_status = self._command(us[0]), status  # line 11: SENDCOMMAND
        if projected:
            status = "projected"
        if self.risk is not None:  # one allocation pass at this plan (before the shift)
            self.risk.update(self, it, plan_status, xs, us)
        self._shift(xs, us, p, it, plan_status)  # line 12: SHIFTSOLUTION
        T["total"] = time.perf_counter() - t0
        unc = it.uncertainty
        return StepResult(u=u, status=status, qp_status="none" if first is None else first.status,
                          iterations=n, xs=xs, us=us,
                          Sx=unc.Sx, Su=unc.Su, backoffs=unc.backoffs or [], timings=T,
                          plan_status=plan_status, _qp=first)

    def _plan(self, x0, p, t, T):
        """Lines 8-10 at time ``t``: :meth:`_solve` from the warm start, or from a fresh
        deterministic solve (:meth:`reset`) when there is none or the maths failed at the
        one of earlier steps. A failure at a fresh one keeps nothing and raises a
        :class:`~superr.SuperrError` naming its cause."""
        last = (self.t, self._clock, self.p)
        fresh = self.xs is None
        try:
            if fresh:
                self._fresh(x0, p, t)
                self._must_have_warm_start()
                self.res = None  # the QPs start cold, not from a backend's last answer
            self.t = t
            self.solver.prepare(self.bound, t)
            try:
                return self._solve(x0, p, T)
            except Exception:
                if fresh:
                    raise
            self._fresh(x0, p, t)  # a warm start the maths could not take: afresh, once
            self._must_have_warm_start()
            self.res = None
            self.solver.prepare(self.bound, t)
            return self._solve(x0, p, T)
        except Exception as exc:
            blame = _blame(exc, self.solver, self.xs, self.us, p)
            self.xs = self.us = self.res = self._scale = self._last_scale = None  # none kept
            self.t, self._clock, self.p = last
            if blame:
                raise InputError("estimate.x", "a state a plan can be made from", blame) \
                    from exc
            if isinstance(exc, SuperrError):
                raise
            raise InputError("estimate", "an estimate a plan can be made from (the step "
                             "failed from a fresh deterministic solve too)",
                             _cause(exc)) from exc

    def _must_have_warm_start(self) -> None:
        if self.xs is None:  # (its plan was not finite: _keep_if_sound dropped it)
            raise InputError("estimate", "an estimate a plan can be made from", "one whose "
                             "deterministic solve (the warm start) is not finite")

    # -- the pieces -----------------------------------------------------------------------------
    def _read_estimate(self, estimate):
        """A checked copy of the estimate, ``x̂0``, ``p̂0`` and whether the warm start is too
        far from it to be linearised for it (:func:`superr.step.gate`); raises before
        anything is kept."""
        m = self.problem.model
        if not isinstance(estimate, Estimate):
            estimate = Estimate(x=estimate)
        x0 = as_vector("estimate.x", estimate.x, m.nx)
        p = self.p if estimate.p is None else as_vector("estimate.p", estimate.p, m.npar)
        Sx, vx = (None, 0.0) if estimate.Sx is None else \
            self._covariance("estimate.Sx", estimate.Sx, m.ndx)
        Sp, vp = (None, 0.0) if estimate.Sp is None else \
            self._covariance("estimate.Sp", estimate.Sp, m.npar)
        far = self.xs is None or self._scale is None or _gate(
            x0, self._x_pred, None if estimate.p is None else p, vx, vp, self._scale)
        checked = Estimate(x=x0, Sx=Sx, p=None if estimate.p is None else p, Sp=Sp,
                           t=estimate.t, obstacles=estimate.obstacles,
                           Sxp=estimate.Sxp)  # (checked by the source that reads it)
        checked.checked = True  # sources need not check these covariances again
        return checked, x0, p, far

    def _covariance(self, name: str, S, n: int):
        """``(covariance, its largest variance)``: :func:`~superr.validation.as_covariance`,
        not repeated for the matrix of the last step (estimators often report the same
        one): equal entries, the same checked copy."""
        if type(S) is not np.ndarray or S.dtype != np.float64 or S.shape != (n, n):
            out = as_covariance(name, S, n)
            return out, float(_max(out.diagonal(), initial=0.0))
        last = self._checked_covs.get(name)
        if last is not None and _all(last[0] == S, axis=None):  # NaN never equals: checked
            return last[1].copy(), last[2]
        out = as_covariance(name, S, n)
        v = float(_max(out.diagonal(), initial=0.0))
        self._checked_covs[name] = (S.copy(), out.copy(), v)
        return out, v

    def _command(self, u):
        """``(command, projected)``: ``u`` projected onto the hard input bounds (a non-finite
        entry: the bounds' middle, or 0 clipped into a one-sided bound), and whether that
        changed it (one compiled pass when the kernels are active)."""
        lo, hi = self.u_lower, self.u_upper
        if lo is None:
            return u.copy(), not bool(_all(u == u, axis=None))  # NaN: not as planned
        nb = fast()
        if nb is not None and plain(u) and u.shape == lo.shape:
            out = np.empty(u.shape)
            return out, nb.command(u, lo, hi, self._u_safe, out)
        fin = np.isfinite(u)
        c = u if _all(fin, axis=None) else np.where(fin, u, self._u_safe)
        c = np.minimum(np.maximum(c, lo), hi)
        return c, not bool(_all(c == u, axis=None))  # np.array_equal, same shapes

    def _solve(self, x0, p, T) -> tuple[Iteration, str, str, int]:
        """The QP variants in turn until one is solved: ``(iteration, status, the first QP's
        result, n)``."""
        n, first = 0, None
        if self.risk is not None:  # a budget: this step's allocation, at its warm start
            self.delta = self.risk.allocation(self)
        for i, (kind, label) in enumerate(self._chain):
            it = self.solver.iterate(x0, p, self.bound, self.delta, self.xs, self.us,
                                     max_iter=self.sqp_iter, warm=self.res if i == 0 else None,
                                     timings=T, soft=kind)
            n += it.iterations
            if i == 0:
                first = it.qp
            if it.usable:
                if label is None:
                    label = ("soft" if kind and it.slack > 1e-6 else
                             "converged" if it.status == "solved" else "rti")
                return it, label, first, n
        return it, "shifted", first, n

    def _shift(self, xs, us, p, it: Iteration, status: str) -> None:
        """The warm start of the next step; its QP multipliers warm the next QP. Not kept
        (the next step starts afresh) after a second "shifted" or when not finite."""
        self.xs, self.us = self.problem.shift(xs, us, p, self.fraction,
                                              lin=it.lin if status != "shifted" else None)
        self.res = it.qp if status != "shifted" else None
        self._shifted = self._shifted + 1 if status == "shifted" else 0
        if self._shifted >= 2:
            self.xs = self.us = self.res = self._scale = None
        else:
            self._keep_if_sound(True)

    def _keep_if_sound(self, stepped: bool) -> None:
        """Keep the warm start only if its first knot (the state predicted for the next
        step) is finite. The gate's state scale ``s`` (that knot's norm) is the smaller of
        this plan's and the last step's (one absurd plan does not widen the gate)."""
        x = self.xs[0].tolist()
        s = math.hypot(*x)
        if not s < math.inf:  # NaN fails too
            self.xs = self.us = self.res = self._scale = None
            return
        last, self._x_pred = self._last_scale, x  # (as math.dist takes it)
        if stepped:
            self._last_scale = s
        self._scale = (s if last is None or s < last else last, self._p_scale)
