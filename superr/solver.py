"""SQP solver for D-TO and SuperR-TO, with the covariance / back-off fixed point.

One SQP iteration is a sequence of named steps, each a public method with a typed result:

1. :meth:`Solver.linearize` — dynamics, cost and constraints at the iterate (derivatives),
2. :meth:`Solver.gains` — feedback gains ``K_k`` from the LQ model (COMPUTEGAINS),
3. :meth:`Solver.uncertainty` — every source's covariance along the plan (Ψ, Π, Θ, eq.
   14-22), summed, and the back-off of every constraint row (eq. 25, 27): an
   :class:`Uncertainty`,
4. :meth:`Solver.build_qp` — the tightened stage-wise QP, as the backend reads it,
5. :meth:`Solver.solve_qp` — the chosen backend, warm-started,
6. the step on the manifold, with an ℓ1-merit line search (:meth:`Solver.line_search`).

Covariances are recomputed at every iterate, so at convergence plan and back-offs are a
fixed point of each other. Sources are bound to the problem explicitly
(:meth:`Solver.bind`); a solve binds its own, so nothing it learns reaches the next solve.
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass, field

import numpy as np

from .exceptions import InfeasibleError, InputError, QPError
from .gains import active_input_rows, compute_gains
from .kernels import fast
from .problem import ProblemLinearization, ShootingProblem
from .qp import DEFAULT_QP, QPBackend, QPResult, QPStructure, StageQP, make_backend
from .risk import RiskBudget, check_risk, solve_budget
from .tightening import constraint_back_offs
from .uncertainty.base import PropagationContext, UncertaintySource
from .uncertainty.total import BoundSource, Uncertainty, total
from .validation import as_vector
from .warnings import ConvergenceWarning

PHASES = ("derivatives", "gains", "sensitivities", "qp_build", "qp_solve")
USABLE = ("solved", "max_iter")


@dataclass
class Iteration:
    """What :meth:`Solver.iterate` did: the new iterate and the last linearisation's pieces.

    ``status`` is ``"solved"`` (converged), ``"max_iter"`` (iterations used up, every QP
    solved), ``"infeasible"`` or ``"failed"`` (a QP had no solution: the iterate is the one
    before it). ``slack`` is the largest slack the last QP used (0 for a hard QP).
    """

    xs: np.ndarray
    us: np.ndarray
    status: str
    iterations: int
    qp: QPResult | None
    lin: ProblemLinearization | None
    uncertainty: Uncertainty
    K: np.ndarray | None = None
    slack: float = 0.0

    @property
    def usable(self) -> bool:
        """Every QP was solved (converged or not)."""
        return self.status in USABLE


@dataclass
class Plan:
    """A solution: trajectory, covariances, back-offs, gains, status and timings.

    ``status`` is ``"solved"`` (converged), ``"max_iter"`` (iterations used up, every QP
    solved), ``"infeasible"`` (no solution at this δ: the backend certified it, or the
    exact-penalty twin of the QP needed slack) or ``"failed"`` (the backend failed on a QP
    that has a solution). ``reason`` keeps the backend's own words for the last QP;
    ``violation`` is the largest deterministic constraint violation or dynamics gap of the
    returned trajectory. ``feasible`` needs both: every QP solved and ``violation`` within
    the solver's ``feasibility_tol``. ``timings``: seconds per phase (:data:`PHASES`, and
    ``"sqp"``), and ``"qp_iterations"``, the backend's iterations summed over the QPs (a
    count).
    """

    xs: np.ndarray
    us: np.ndarray
    p: np.ndarray
    delta: float
    status: str
    iterations: int
    cost: float
    Sx: np.ndarray | None = None
    Su: np.ndarray | None = None
    Se: dict = field(default_factory=dict)
    contributions: dict = field(default_factory=dict)
    backoffs: list = field(default_factory=list)
    K: np.ndarray | None = None
    qp: object = None
    timings: dict = field(default_factory=dict)
    reason: str = ""
    violation: float = 0.0
    feasibility_tol: float = 1e-6
    risk: object = None  # a risk budget's RiskReport (superr.risk): allocation, Boole bound

    @property
    def feasible(self) -> bool:
        """Every QP of the solve had a solution and the deterministic constraints hold."""
        return self.status in USABLE and self.violation <= self.feasibility_tol

    def __repr__(self):
        return (f"Plan(status={self.status!r}, delta={self.delta}, iterations={self.iterations},"
                f" cost={self.cost:.6g})")


def _hinge_fits(gs, betas) -> bool:
    """Constraint values and back-offs the compiled hinge sum takes as they are: float64
    (K, m) pairs of one shape in C order."""
    for g, b in zip(gs, betas, strict=False):
        if not (type(g) is np.ndarray and type(b) is np.ndarray and g.dtype is _F8
                and b.dtype is _F8 and g.ndim == 2 and g.shape == b.shape
                and g.flags.c_contiguous and b.flags.c_contiguous):
            return False
    return True


def _check_count(name, n) -> int:
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise InputError(name, "a positive integer", repr(n))
    return int(n)


def _positive(name, v) -> float:
    try:
        v = float(v)
    except (TypeError, ValueError):
        raise InputError(name, "a finite positive number", repr(v)) from None
    if not (np.isfinite(v) and v > 0):
        raise InputError(name, "a finite positive number", repr(v))
    return v


_sum, _max = np.add.reduce, np.maximum.reduce
_F8 = np.dtype(np.float64)


def _step_size(S, xs, us, dxs, dus) -> float:
    """Largest step relative to the variables' size (tangent coordinates); one compiled
    pass when the kernels are active (the NumPy below is the reference)."""
    nb = fast()
    if nb is not None and dxs.ndim == 2 and dus.ndim == 2:
        return nb.step_size(xs, us, dxs, dus, S.nx == S.ndx)
    ax = np.abs(dxs)
    if S.nx == S.ndx:  # on a manifold (nx != ndx) the state part is the absolute step
        ax /= 1.0 + np.abs(xs[:, : S.ndx])
    au = np.abs(dus)
    au /= 1.0 + np.abs(us)
    return max(_max(ax, axis=None, initial=0.0), _max(au, axis=None, initial=0.0))


def _max_change(a, b) -> float:
    if b is None:  # first iterate: only the step decides
        return 0.0
    return max((float(_max(np.abs(x - y), axis=None, initial=0.0))
                for x, y in zip(a, b, strict=True)), default=0.0)


class Solver:
    """SQP over the tangent space; QP subproblems through any backend name.

    Parameters
    ----------
    problem : the :class:`~superr.ShootingProblem`.
    qp : backend name (default :data:`superr.qp.DEFAULT_QP`; ``"proxsuite"``, any qpsolvers
        name) or a :class:`~superr.qp.QPBackend`.
    max_iter : SQP iterations of :meth:`solve`.
    tol : convergence tolerance on the step (relative to the variables' size) and on the
        change of the back-offs [constraint units].
    feedback : compute Riccati gains (closed-loop Π, Θ); False is the open-loop plan (K = 0).
    qp_options : passed to the backend unchanged (none with a :class:`~superr.qp.QPBackend`
        instance: it has its own; the soft QPs' backends are its
        :meth:`~superr.qp.QPBackend.twin`).
    soft_penalty : ℓ1 price of a unit of slack in the soft QPs the MPC falls back on (per
        constraint unit, e.g. per metre of wall violation).
    line_search : backtrack on the ℓ1 merit ``J + μ (Σ|gap| + Σ max(0, g + β))`` (μ above
        the QP multipliers) so full SQP steps cannot cycle; the MPC's real-time iterations
        take full steps.
    feasibility_tol : largest deterministic constraint violation or dynamics gap
        [constraint units] a plan may have and still be ``feasible``.
    """

    def __init__(self, problem: ShootingProblem, qp=DEFAULT_QP, *, max_iter: int = 50,
                 tol: float = 1e-6, feedback: bool = False, qp_options=None,
                 line_search: bool = True, soft_penalty: float = 1e3,
                 feasibility_tol: float = 1e-6):
        if not isinstance(problem, ShootingProblem):
            raise InputError("problem", "a ShootingProblem", type(problem).__name__)
        max_iter = _check_count("max_iter", max_iter)
        tol, feasibility_tol = _positive("tol", tol), _positive("feasibility_tol", feasibility_tol)
        soft_penalty = _positive("soft_penalty", soft_penalty)
        if qp_options is not None and not isinstance(qp_options, dict):
            raise InputError("qp_options", "a dict of backend options", type(qp_options).__name__)
        if qp_options and isinstance(qp, QPBackend):  # they would be silently ignored
            raise InputError("qp_options", f"none with a QPBackend instance (give them to "
                             f"{type(qp).__name__}(...))", repr(qp_options))
        self.problem = problem
        self.backend = make_backend(qp, **(qp_options or {}))
        self.qp_name = qp if isinstance(qp, str) else self.backend.name
        self.structure = QPStructure(problem)
        self.backend.configure(self.structure)
        self._soft = {}
        self.max_iter, self.tol, self.feedback = int(max_iter), float(tol), bool(feedback)
        self.line_search_enabled = bool(line_search)
        self.soft_penalty, self.feasibility_tol = soft_penalty, feasibility_tol
        # a constraint with its own δ < 0.5 is tightened whatever the solve's δ (fixed: the
        # constraints are descriptions)
        self._constraint_risk = any(c.delta is not None and c.delta < 0.5
                                    for c in problem.constraints)

    def soft(self, kind="state"):
        """The slack twin ``(structure, backend)`` of the QP (``kind`` "state" or "all",
        see :class:`~superr.qp.QPStructure`), built on first use."""
        if kind not in self._soft:
            st = QPStructure(self.problem, soft=kind, penalty=self.soft_penalty)
            be = self.backend.twin()  # the same backend and options (a user's own too)
            if not isinstance(be, QPBackend) or be is self.backend:
                raise InputError(f"qp ({type(self.backend).__name__}).twin()",
                                 "a new QPBackend with the same options", repr(be))
            be.configure(st)
            self._soft[kind] = (st, be)
        return self._soft[kind]

    # -- binding the uncertainty -----------------------------------------------------------------
    def bind(self, sources) -> list[BoundSource]:
        """Check ``sources`` against the problem and give each its own data (one solve or
        one MPC owns the result; the source objects are not changed)."""
        if isinstance(sources, (UncertaintySource, str)) or not hasattr(sources, "__iter__"):
            raise InputError("sources", "a list of uncertainty sources",
                             type(sources).__name__)
        out = []
        for i, s in enumerate(sources):
            if isinstance(s, str):
                from .uncertainty import get_source

                get_source(s)  # raises UnknownNameError listing what exists
                raise InputError(f"sources[{i}]", "a source instance (sources need a covariance)",
                                 repr(s))
            if not isinstance(s, UncertaintySource):
                raise InputError(f"sources[{i}]", "an UncertaintySource", type(s).__name__)
            out.append(BoundSource(s, s.create_data(self.problem)))
        return out

    def prepare(self, bound: list[BoundSource], t: float | None = None) -> None:
        """Start a solve of the horizon at ``t`` [s] (default: the problem's time): forget the
        last solve's predictions, then let every bound source prepare (predicted obstacles)."""
        pb = self.problem
        if t is not None:
            pb.set_time(t)
        pb.begin_solve()
        for b in bound:
            b.source.prepare(b.data, pb.t0)

    # -- the steps of one SQP iteration ------------------------------------------------------------
    def linearize(self, xs, us, p) -> ProblemLinearization:
        """Step 1: the problem linearised at ``(xs, us, p)``."""
        return self.problem.linearize(xs, us, p)

    def gains(self, lin: ProblemLinearization, qp: QPResult | None,
              structure: QPStructure) -> np.ndarray:
        """Step 2: Riccati gains (N, nu, ndx) with the input rows active in the last QP."""
        pb = self.problem
        if qp is not None and qp.ok:  # only input constraints' rows can be active here
            z = qp.z
            duals = [z[r] if c.uses_input else None
                     for c, r in zip(pb.constraints, structure.con_rows, strict=False)]
        else:
            duals = [None] * len(pb.constraints)
        return compute_gains(lin.Fx, lin.Fu, lin.Hxx, lin.Huu, active_input_rows(pb, lin, duals))

    def uncertainty(self, lin: ProblemLinearization, bound: list[BoundSource], delta: float,
                    K: np.ndarray | None = None) -> Uncertainty:
        """Step 3: every bound source's contribution at ``lin``, summed, and the back-offs."""
        pb = self.problem
        u = total(pb, lin, bound, K)
        u.backoffs = constraint_back_offs(lin.cons, pb.knots, pb.constraints, u.Sx, u.Su, u.Se,
                                          delta)
        return u

    def knot_factors(self, lin: ProblemLinearization, bound: list[BoundSource],
                     K: np.ndarray | None = None) -> list:
        """Every bound source's error across knots at ``lin`` (its
        :meth:`~superr.uncertainty.UncertaintySource.knot_factor`, None where it is not
        known): what a joint risk bound needs beyond the per-knot covariances."""
        pb = self.problem
        ctx = PropagationContext(pb, lin.xs, lin.us, lin.p, lin.Fx, lin.Fu, lin.Fp, K,
                                 t0=pb.t0)
        return [b.source.knot_factor(ctx, b.data) for b in bound]

    def build_qp(self, structure: QPStructure, lin: ProblemLinearization, x0, backoffs,
                 backend=None) -> StageQP:
        """Step 4: the tightened stage-wise QP (:class:`~superr.qp.StageQP`) at ``lin`` from
        the estimate ``x0``, as ``backend`` (when given) reads it: copied into its own
        blocks when it can (``riccati``: no CSC matrices in between), else with its CSC
        rendering made now."""
        dx0 = self.problem.model.state.difference(lin.xs[0], x0)
        if backend is not None:
            try:
                staged = backend.stage(structure, lin, dx0, backoffs)
            except Exception:  # a backend that raises: its solve will answer "failed"
                staged = None
            if staged is not None:
                return staged
        qp = StageQP(structure, lin, dx0, backoffs)
        qp.matrices()  # (the build's time; a bad block raises here)
        return qp

    @staticmethod
    def solve_qp(backend, qp, previous: QPResult | None) -> QPResult:
        """Step 5: solve ``qp`` (a :class:`~superr.qp.StageQP` of :meth:`build_qp`, or
        CSC matrices), warm-started in delta form (zero step, the previous multipliers)."""
        ws = None if previous is None or previous.x is None else QPResult(
            "solved", x=np.zeros(previous.x.shape), y=previous.y, z=previous.z)
        try:
            res = (backend.solve_staged(qp, warm=ws) if type(qp) is StageQP
                   else backend.solve(*qp, warm=ws))
        except Exception as exc:  # a backend that raises is a failed QP (the MPC goes on)
            return QPResult("failed", info=f"{getattr(backend, 'name', '') or backend!r} "
                                           f"raised {type(exc).__name__}: {exc}")
        if not isinstance(res, QPResult):
            return QPResult("failed", info=f"{getattr(backend, 'name', '') or backend!r} "
                                           f"returned {type(res).__name__}, not a QPResult")
        return res

    def merit(self, lin, betas, mu) -> float:
        """ℓ1 merit ``J + μ (Σ|gap| + Σ max(0, g + β))`` at a linearisation, back-offs fixed."""
        gs = tuple([cv.g for cv in lin.cons])
        if len(gs) != len(betas):
            raise ValueError("merit: one back-off array per constraint")
        nb = fast()
        if nb is not None and gs and _hinge_fits(gs, betas):
            viol = nb.hinge_sum(gs, tuple(betas))  # the loop below, to the bit
        else:
            viol = 0
            for g, b in zip(gs, betas, strict=True):  # np.sum is add.reduce(axis=None)
                viol += float(_sum(np.maximum(g + b, 0.0), axis=None))
        if lin.merit_base is None:  # the line search and the next step ask at one lin
            lin.merit_base = (self.problem.cost_value(lin.xs, lin.us),
                              float(_sum(np.abs(lin.gaps), axis=None)))
        J, gaps = lin.merit_base
        return J + mu * (gaps + viol)

    def line_search(self, lin, p, last):
        """Step 6: halve the last step while the merit rose; returns ``(xs, us, lin)``.

        ``last`` is ``(xs, us, dxs, dus, merit, mu, backoffs)`` of the iterate the step left."""
        pxs, pus, pdx, pdu, phi0, mu, pbeta = last
        S, alpha = self.problem.model.state, 1.0
        xs, us = lin.xs, lin.us
        # a relative slack of 1e-8 lets the last, gap-closing steps through (Maratos)
        while self.merit(lin, pbeta, mu) > phi0 + 1e-8 * (1.0 + abs(phi0)) and alpha > 1 / 64:
            alpha *= 0.5
            xs, us = S.integrate_batch(pxs, alpha * pdx), pus + alpha * pdu
            lin = self.linearize(xs, us, p)
        return xs, us, lin

    # -- the loop ---------------------------------------------------------------------------------
    def _uncertain(self, bound, delta) -> bool:
        return bool(bound) and (type(delta) is not float or delta < 0.5
                                or self._constraint_risk)  # (not a float: an allocation)

    def iterate(self, x0, p, bound: list[BoundSource], delta: float, xs, us, *, max_iter: int,
                warm: QPResult | None = None, K=None, feedback: bool | None = None,
                timings: dict | None = None, soft=False, line_search: bool = False) -> Iteration:
        """Up to ``max_iter`` SQP iterations from ``(xs, us)`` (sources already bound and
        prepared); the engine of :meth:`solve` and of the MPC's real-time step."""
        st, backend = (self.soft("state" if soft is True else soft) if soft
                       else (self.structure, self.backend))
        if warm is not None and warm.x is not None and len(warm.x) != st.nz:
            warm = None
        feedback = self.feedback if feedback is None else feedback
        T = timings if timings is not None else dict.fromkeys(PHASES, 0.0)
        uncertain = self._uncertain(bound, delta)
        S = self.problem.model.state
        # (every iteration sets the uncertainty before it can stop: none to make for it)
        out = Iteration(xs, us, "max_iter", 0, warm, None,
                        Uncertainty() if max_iter < 1 else None, K)
        res, prev_beta, last = warm, None, None
        for it in range(1, max_iter + 1):
            out.iterations = it
            t = time.perf_counter()
            lin = self.linearize(xs, us, p)
            if last is not None:
                xs, us, lin = self.line_search(lin, p, last)
            T["derivatives"] += time.perf_counter() - t
            unc = self._timed_uncertainty(lin, bound, delta, res, st, feedback, uncertain, out, T)
            t = time.perf_counter()
            mats = self.build_qp(st, lin, x0, unc.backoffs, backend)
            T["qp_build"] += time.perf_counter() - t
            t = time.perf_counter()
            res = self.solve_qp(backend, mats, res)
            T["qp_solve"] += time.perf_counter() - t
            T["qp_iterations"] = T.get("qp_iterations", 0) + res.iterations  # (a count)
            out.qp, out.lin, out.uncertainty = res, lin, unc
            if not res.ok:  # a QP that stopped early is no solution either
                out.status = "infeasible" if res.status == "infeasible" else "failed"
                break
            dxs, dus, out.slack = st.step_parts(res.x)  # (the hard QP has no slacks: 0)
            if line_search:
                mu = 10.0 * (1.0 + max(float(_max(np.abs(res.y), axis=None, initial=0.0)),
                                       float(_max(np.abs(res.z), axis=None, initial=0.0))))
                last = (xs, us, dxs, dus, self.merit(lin, unc.backoffs, mu), mu, unc.backoffs)
            xs, us = S.integrate_batch(xs, dxs), us + dus
            step = _step_size(S, xs, us, dxs, dus)
            # the back-offs' change only decides once the step is small (then it is computed)
            done = step < self.tol and (not uncertain
                                        or _max_change(unc.backoffs, prev_beta) < self.tol)
            prev_beta = unc.backoffs
            if done:
                out.status = "solved"
                break
        out.xs, out.us = xs, us
        return out

    def _timed_uncertainty(self, lin, bound, delta, res, st, feedback, uncertain, out, T):
        """Steps 2-3 with their timings; zero back-offs when nothing is uncertain."""
        if not uncertain:
            return Uncertainty(backoffs=[np.zeros(cv.g.shape) for cv in lin.cons])
        if feedback:
            t = time.perf_counter()
            out.K = self.gains(lin, res, st)
            T["gains"] += time.perf_counter() - t
        t = time.perf_counter()
        unc = self.uncertainty(lin, bound, delta, out.K)
        T["sensitivities"] += time.perf_counter() - t  # tightening counts here too
        return unc

    # -- public -----------------------------------------------------------------------------------
    def solve(self, x0, p0=None, sources=(), delta: float = 0.5, *, xs=None, us=None,
              max_iter: int | None = None, raise_on_failure: bool = False) -> Plan:
        """Solve D-TO (no sources or δ = 0.5) or SuperR-TO (sources, δ < 0.5); ``delta`` may
        be a :class:`~superr.RiskBudget` (then ``plan.risk`` is its allocation and bound).

        ``xs``/``us`` warm-start the SQP (default: roll out zero inputs / ``u_ref``);
        ``max_iter`` (a positive integer) caps its iterations (default: the solver's). The
        sources are bound for this solve only. A solve that stops at ``max_iter`` before
        converging warns with :class:`~superr.warnings.ConvergenceWarning` (its plan is
        usable: ``status`` "max_iter"). A backend that raises counts as a failed QP
        (its exception in ``plan.reason``). With ``raise_on_failure``, a plan without a
        solution raises :class:`~superr.InfeasibleError` (no QP solution at this δ) or
        :class:`~superr.QPError` (the backend failed), carrying the plan.
        """
        bound = self.bind(sources)
        self.prepare(bound)
        plan = self.solve_bound(x0, p0, bound, delta, xs=xs, us=us, max_iter=max_iter)
        if plan.status == "max_iter":
            warnings.warn(f"the SQP stopped at its cap of {plan.iterations} iterations before "
                          f"converging (tol {self.tol:g}): plan.status is 'max_iter' (raise "
                          "max_iter, or warm-start with xs, us)", ConvergenceWarning,
                          stacklevel=2)
        if raise_on_failure and not plan.feasible:
            cls = InfeasibleError if plan.status == "infeasible" else QPError
            info = getattr(plan.qp, "info", "") if plan.qp is not None else ""
            raise cls(f"no plan: {plan.status} after {plan.iterations} SQP iterations "
                      f"(δ={plan.delta}, backend {self.qp_name}: {info})", status=plan.status,
                      problem=self.problem, result=plan)
        return plan

    def solve_bound(self, x0, p0, bound: list[BoundSource], delta: float = 0.5, *, xs=None,
                    us=None, max_iter: int | None = None) -> Plan:
        """:meth:`solve` with sources already bound and prepared (:meth:`bind`, :meth:`prepare`)."""
        pb, m = self.problem, self.problem.model
        x0 = as_vector("x0", x0, m.nx)
        p = pb.check_p(p0)
        delta = check_risk("delta", delta)
        if isinstance(delta, RiskBudget):  # passes of solves at allocations (superr.risk)
            return solve_budget(self, x0, p, bound, delta, xs=xs, us=us, max_iter=max_iter)
        if us is None:
            us = pb.u_ref
        if xs is None:
            xs = pb.rollout(x0, us, p)
        xs, us = pb.check_trajectory(xs, us)
        T = dict.fromkeys(PHASES, 0.0)
        t = time.perf_counter()
        max_iter = self.max_iter if max_iter is None else _check_count("max_iter", max_iter)
        it = self.iterate(x0, p, bound, delta, xs.copy(), us.copy(), max_iter=max_iter, timings=T,
                          line_search=self.line_search_enabled)
        T["sqp"] = time.perf_counter() - t  # the SQP iterations alone (the phases and the rest)
        unc, status, final = it.uncertainty, it.status, None
        if it.usable and bound:  # covariances at the final trajectory, for reports and plots
            final = self.linearize(it.xs, it.us, p)
            unc = self.uncertainty(final, bound, delta, it.K)
        if status == "failed":
            status = self.classify_failure(it, x0)
        return Plan(xs=it.xs, us=it.us, p=p, delta=getattr(delta, "total", delta), status=status,
                    iterations=it.iterations, cost=pb.cost_value(it.xs, it.us), Sx=unc.Sx,
                    Su=unc.Su, Se=unc.Se, contributions=unc.contributions,
                    backoffs=unc.backoffs, K=it.K, qp=it.qp, timings=T,
                    reason=getattr(it.qp, "info", "") or "",
                    violation=(pb.violation(it.xs, it.us, p) if final is None
                               else pb.violation_at(final)),
                    feasibility_tol=self.feasibility_tol)

    def classify_failure(self, it: Iteration, x0) -> str:
        """``"infeasible"`` or ``"failed"`` for a QP the backend did not solve nor certify:
        its exact-penalty twin (slack on every row, input back-offs capped) at the same
        linearisation is always feasible; if it needs slack, the hard QP had no solution."""
        if it.lin is None:
            return "failed"
        st, be = self.soft("all")
        res = self.solve_qp(be, self.build_qp(st, it.lin, x0, it.uncertainty.backoffs, be), None)
        if res.ok and float(np.max(st.slack(res.x), initial=0.0)) > 1e-6:
            return "infeasible"
        return "failed"
