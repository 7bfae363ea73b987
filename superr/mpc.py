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

- a bad part of one estimate (wrong shape, NaN, a non-PSD covariance, a time that is not
  finite or goes backwards) raises a :class:`~superr.SuperrError` naming it, for that step
  only: nothing of it is kept, and the next good estimate is planned as if it never came;
- the command sent always lies inside the hard input bounds (the model's ``u_min``/``u_max``
  if it has them, and every :class:`~superr.constraints.InputBounds` of the problem),
  whatever the QP returned: it is projected, and ``status="projected"`` says so;
- a failed QP never raises.

D-MPC, PS-MPC and SuperR-MPC are this class with no sources, ``[Parameters]`` and all
sources. By default every step solves the exact-penalty QP (ℓ1
slack on the state constraints); if that fails, input back-offs get a slack capped at the
back-off (physical limits are never relaxed); if that fails too, the shifted previous plan
is used. :class:`StepResult` ``status`` says which happened.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from .estimate import Estimate
from .exceptions import InputError
from .kernels import fast
from .problem import ShootingProblem
from .qp import DEFAULT_QP
from .solver import PHASES, Iteration, Solver
from .validation import as_covariance, as_vector, check_delta

_all = np.logical_and.reduce  # ndarray.all without its Python frame


def hard_input_bounds(problem):
    """``(lower, upper)`` (nu,) the commands must respect: the model's ``u_min``/``u_max``
    (if it has them) intersected with every input-bounds constraint acting at knot 0; or
    ``(None, None)`` when nothing bounds the inputs."""
    nu = problem.model.nu
    lo, hi = np.full(nu, -np.inf), np.full(nu, np.inf)
    m = problem.model
    if getattr(m, "u_min", None) is not None and getattr(m, "u_max", None) is not None:
        lo, hi = np.maximum(lo, m.u_min), np.minimum(hi, m.u_max)
    for c, d in zip(problem.constraints, problem.constraint_data, strict=True):
        if hasattr(c, "limits") and c.uses_input and 0 in d.knots:
            a, b = c.limits(nu)
            lo, hi = np.maximum(lo, a), np.minimum(hi, b)
    if not (np.any(np.isfinite(lo)) or np.any(np.isfinite(hi))):
        return None, None
    return lo, hi  # an unbounded side stays ±inf


def _check_time(t, last):
    """A finite time [s], not before ``last``."""
    try:
        t = float(t)
    except (TypeError, ValueError):
        raise InputError("t", "a finite time [s]", repr(t)) from None
    if not np.isfinite(t):
        raise InputError("t", "a finite time [s]", repr(t))
    if last is not None and t < last - 1e-9:
        raise InputError("t", f"a time not before the last step's t={last:.6g} s", repr(t))
    return t


#: step statuses: what the command came from
STATUSES = ("converged", "rti", "soft", "soft_inputs", "shifted", "projected")


@dataclass
class StepResult:
    """What one MPC step did. ``u`` is the command.

    ``status`` is

    - ``"rti"``: the step's ``sqp_iter`` real-time SQP iteration(s) ran, every QP solved, no
      slack used (the normal case);
    - ``"converged"``: the SQP converged within ``sqp_iter`` iterations;
    - ``"soft"``: the exact-penalty QP had to relax state constraints (slack > 0);
    - ``"soft_inputs"``: input back-offs were given up too (never the input limits);
    - ``"shifted"``: no QP had a solution; the shifted previous plan was used;
    - ``"projected"``: the command (from any of the above, see ``plan_status``) left the hard
      input bounds and was projected onto them.

    ``plan_status`` is the status before projection; ``qp_status`` the first QP's own status;
    ``backoffs`` one array per constraint.
    """

    u: np.ndarray
    status: str
    qp_status: str
    iterations: int
    xs: np.ndarray
    us: np.ndarray
    Sx: np.ndarray | None
    Su: np.ndarray | None
    backoffs: list
    timings: dict = field(default_factory=dict)
    plan_status: str = ""

    def __array__(self, dtype=None, copy=None):
        """The command: ``u = mpc.step(estimate)`` can be sent as it is (``np.asarray``)."""
        return np.array(self.u, dtype=dtype, copy=True)

    @property
    def fallback(self) -> bool:
        """No QP of this step had a solution: the shifted previous plan was used."""
        return (self.plan_status or self.status) == "shifted"

    @property
    def relaxed(self) -> bool:
        """The step's QP needed slack (back-offs or state constraints given up somewhere)."""
        return (self.plan_status or self.status) in ("soft", "soft_inputs")

    @property
    def projected(self) -> bool:
        """The command was projected onto the hard input bounds."""
        return self.status == "projected"


class MPC:
    """Receding-horizon SuperR-MPC over a :class:`~superr.ShootingProblem`.

    Parameters
    ----------
    problem : the horizon (its model's ``dt`` is the knot spacing).
    sources : uncertainty sources (empty: D-MPC); bound to the problem once, here.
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

    def __init__(self, problem: ShootingProblem, sources=(), delta: float = 0.02, qp=DEFAULT_QP, *,
                 sqp_iter: int = 1, feedback: bool = True, control_dt: float | None = None,
                 warm_iter: int = 50, qp_options=None, soft: bool = True,
                 soft_penalty: float = 1e3):
        self.problem = problem
        self.solver = Solver(problem, qp=qp, feedback=feedback, qp_options=qp_options,
                             soft_penalty=soft_penalty)  # line search: reset only (RTI steps)
        self.bound = self.solver.bind(sources)
        self.sources = [b.source for b in self.bound]
        self.delta = check_delta("delta", delta)
        if isinstance(sqp_iter, bool) or not (isinstance(sqp_iter, int) and sqp_iter >= 1):
            raise InputError("sqp_iter", "a positive integer", repr(sqp_iter))
        self.sqp_iter, self.warm_iter = sqp_iter, int(warm_iter)
        self.soft = bool(soft)
        # the QP variants tried in turn: (soft kind, status when it is the one that solved)
        self._chain = ([("state", None), ("all", "soft_inputs")] if self.soft else
                       [(False, None), ("state", "soft"), ("all", "soft_inputs")])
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
        self.xs = self.us = self.res = None
        self._checked_covs: dict = {}  # name -> (the last matrix given, its checked copy)
        self.p = problem.model.p_nominal.copy()
        self.t = 0.0

    # -- Algorithm 1 --------------------------------------------------------------------------
    def reset(self, x0, p0=None, *, t: float = 0.0, us=None):
        """Lines 1-5: the deterministic solution from ``x0`` is the warm start."""
        self.p = self.problem.check_p(p0)
        self.t = _check_time(t, None)
        self.solver.prepare(self.bound, self.t)  # the warm start sees predicted obstacles
        plan = self.solver.solve_bound(x0, self.p, [], 0.5, us=us, max_iter=self.warm_iter)
        self.xs, self.us, self.res = plan.xs, plan.us, plan.qp
        return plan

    def step(self, estimate: Estimate, t: float | None = None) -> StepResult:
        """One MPC iteration (lines 6-12 of the paper's Algorithm 1) from an
        :class:`~superr.Estimate`; returns the command and what happened."""
        estimate, x0, p = self._read_estimate(estimate)  # line 7, checked before it is used
        if t is not None:
            t = _check_time(t, self.t if self.xs is not None else None)
        if self.xs is None:
            self.reset(x0, p, t=0.0 if t is None else t)
            t = self.t
        T = dict.fromkeys(PHASES, 0.0)
        t0 = time.perf_counter()
        for b in self.bound:  # this step's covariances (each source checks before storing)
            b.source.update(b.data, estimate)
        self.t = self.t + self.control_dt if t is None else t
        self.solver.prepare(self.bound, self.t)
        it, status, qp_status, n = self._solve(x0, p, T)  # lines 8-10
        xs, us = (it.xs, it.us) if status != "shifted" else (self.xs, self.us)
        (u, projected), plan_status = self._command(us[0]), status  # line 11: SENDCOMMAND
        if projected:
            status = "projected"
        self._shift(xs, us, p, it, plan_status)  # line 12: SHIFTSOLUTION
        T["total"] = time.perf_counter() - t0
        unc = it.uncertainty
        return StepResult(u=u, status=status, qp_status=qp_status, iterations=n, xs=xs, us=us,
                          Sx=unc.Sx, Su=unc.Su, backoffs=unc.backoffs or [], timings=T,
                          plan_status=plan_status)

    # -- the pieces -----------------------------------------------------------------------------
    def _read_estimate(self, estimate):
        """A checked copy of the estimate, ``x̂0`` and ``p̂0``; raises before anything is kept."""
        m = self.problem.model
        if not isinstance(estimate, Estimate):
            estimate = Estimate(x=estimate)
        x0 = as_vector("estimate.x", estimate.x, m.nx)
        p = self.p if estimate.p is None else as_vector("estimate.p", estimate.p, m.npar)
        Sx = None if estimate.Sx is None else self._covariance("estimate.Sx", estimate.Sx, m.ndx)
        Sp = None if estimate.Sp is None else self._covariance("estimate.Sp", estimate.Sp,
                                                               m.npar)
        checked = Estimate(x=x0, Sx=Sx, p=None if estimate.p is None else p, Sp=Sp,
                           t=estimate.t, obstacles=estimate.obstacles)
        checked.checked = True  # sources need not check these covariances again
        return checked, x0, p

    def _covariance(self, name: str, S, n: int) -> np.ndarray:
        """:func:`~superr.validation.as_covariance`, not repeated for the matrix of the last
        step (estimators often report the same one): equal entries, the same checked copy."""
        if type(S) is not np.ndarray or S.dtype != np.float64 or S.shape != (n, n):
            return as_covariance(name, S, n)
        last = self._checked_covs.get(name)
        if last is not None and _all(last[0] == S, axis=None):  # NaN never equals: checked
            return last[1].copy()
        out = as_covariance(name, S, n)
        self._checked_covs[name] = (S.copy(), out.copy())
        return out

    def _command(self, u):
        """``(command, projected)``: ``u`` projected onto the hard input bounds (a non-finite
        entry: the bounds' middle, or 0 clipped into a one-sided bound), and whether that
        changed it (one compiled pass when the kernels are active)."""
        lo, hi = self.u_lower, self.u_upper
        if lo is None:
            return u.copy(), not bool(_all(u == u, axis=None))  # NaN: not as planned
        nb = fast()
        if nb is not None and type(u) is np.ndarray and u.dtype == np.float64 \
                and u.shape == lo.shape:
            out = np.empty(u.shape)
            return out, nb.command(u, lo, hi, self._u_safe, out)
        fin = np.isfinite(u)
        c = u if _all(fin, axis=None) else np.where(fin, u, self._u_safe)
        c = np.minimum(np.maximum(c, lo), hi)
        return c, not bool(_all(c == u, axis=None))  # np.array_equal, same shapes

    def _solve(self, x0, p, T) -> tuple[Iteration, str, str, int]:
        """The QP variants in turn until one is solved: ``(iteration, status, qp_status, n)``."""
        n, qp_status = 0, "none"
        for i, (kind, label) in enumerate(self._chain):
            it = self.solver.iterate(x0, p, self.bound, self.delta, self.xs, self.us,
                                     max_iter=self.sqp_iter, warm=self.res if i == 0 else None,
                                     timings=T, soft=kind)
            n += it.iterations
            if i == 0:
                qp_status = it.qp.status if it.qp is not None else "none"
            if it.usable:
                if label is None:
                    label = ("soft" if kind and it.slack > 1e-6 else
                             "converged" if it.status == "solved" else "rti")
                return it, label, qp_status, n
        return it, "shifted", qp_status, n

    def _shift(self, xs, us, p, it: Iteration, status: str) -> None:
        """The warm start of the next step; its QP multipliers warm the next QP."""
        self.xs, self.us = self.problem.shift(xs, us, p, self.fraction,
                                              lin=it.lin if status != "shifted" else None)
        self.res = it.qp if status != "shifted" else None
