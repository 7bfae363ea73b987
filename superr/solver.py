"""SQP solver for D-TO and SuperR-TO, with the covariance / back-off fixed point.

Each iteration: linearise the problem at the current trajectory (derivatives), compute
feedback gains (optional), propagate every uncertainty source (sensitivities), tighten the
constraints, assemble the multiple-shooting QP in place and solve it with the chosen
backend, then take the full step on the manifold. Covariances are recomputed at every
iterate, so at convergence plan and back-offs are a fixed point of each other.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from .exceptions import InputError
from .gains import active_input_rows, compute_gains
from .problem import ShootingProblem
from .qp import QPResult, QPStructure, make_backend
from .tightening import constraint_back_offs
from .types import as_vector, check_delta
from .uncertainty.base import PropagationContext, UncertaintySource

PHASES = ("derivatives", "gains", "sensitivities", "qp_build", "qp_solve")


@dataclass
class Plan:
    """A solution: trajectory, covariances, back-offs, gains, status and timings.

    ``status`` is ``"solved"`` (converged), ``"max_iter"`` (usable, not converged),
    ``"infeasible"`` (no QP solution at this δ) or ``"failed"`` (backend failure).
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

    @property
    def feasible(self) -> bool:
        return self.status in ("solved", "max_iter")

    def __repr__(self):
        return (f"Plan(status={self.status!r}, delta={self.delta}, iterations={self.iterations},"
                f" cost={self.cost:.6g})")


def _sum(a, b):
    return b if a is None else (a if b is None else a + b)


class Solver:
    """SQP over the tangent space; QP subproblems through any backend name.

    Parameters
    ----------
    problem : the :class:`~superr.ShootingProblem`.
    qp : backend name (``"piqp"`` default, ``"proxsuite"``, any qpsolvers name) or a
        :class:`~superr.qp.QPBackend`.
    max_iter : SQP iterations of :meth:`solve`.
    tol : convergence tolerance on the step (relative to the variables' size) and on the
        change of the back-offs [constraint units].
    feedback : compute Riccati gains (closed-loop Π, Θ); False is the open-loop plan (K = 0).
    qp_options : passed to the backend unchanged.
    soft_penalty : ℓ1 price of a unit of slack in the soft QPs the MPC falls back on (per
        constraint unit, e.g. per metre of wall violation).
    line_search : backtrack on the ℓ1 merit ``J + μ (Σ|gap| + Σ max(0, g + β))`` (μ above
        the QP multipliers) so full SQP steps cannot cycle; the MPC's real-time iterations
        take full steps.
    """

    def __init__(self, problem: ShootingProblem, qp="piqp", *, max_iter: int = 50,
                 tol: float = 1e-6, feedback: bool = False, qp_options=None,
                 line_search: bool = True, soft_penalty: float = 1e3):
        if not isinstance(problem, ShootingProblem):
            raise InputError("problem", "a ShootingProblem", type(problem).__name__)
        self.problem = problem
        self.backend = make_backend(qp, **(qp_options or {}))
        self.qp_name = qp if isinstance(qp, str) else self.backend.name
        self.structure = QPStructure(problem)
        self.backend.configure(self.structure)
        self._qp_spec = (qp, dict(qp_options or {}))
        self._soft = None
        self.max_iter, self.tol, self.feedback = int(max_iter), float(tol), bool(feedback)
        self.line_search = bool(line_search)
        if not (soft_penalty > 0):
            raise InputError("soft_penalty", "a positive number", repr(soft_penalty))
        self.soft_penalty = float(soft_penalty)

    def merit(self, lin, betas, mu) -> float:
        """ℓ1 merit ``J + μ (Σ|gap| + Σ max(0, g + β))`` at a linearisation, back-offs fixed."""
        viol = sum(float(np.sum(np.maximum(cv.g + b, 0.0))) for cv, b in zip(lin.cons, betas))
        return (self.problem.cost_value(lin.xs, lin.us)
                + mu * (float(np.sum(np.abs(lin.gaps))) + viol))

    def soft(self, kind="state"):
        """The slack twin ``(structure, backend)`` of the QP (``kind`` "state" or "all",
        see :class:`~superr.qp.QPStructure`), built on first use."""
        if self._soft is None:
            self._soft = {}
        if kind not in self._soft:
            qp, opts = self._qp_spec
            st = QPStructure(self.problem, soft=kind, penalty=self.soft_penalty)
            be = make_backend(qp if isinstance(qp, str) else qp.name, **opts)
            be.configure(st)
            self._soft[kind] = (st, be)
        return self._soft[kind]

    # -- checks -------------------------------------------------------------------------------
    def _check_sources(self, sources):
        out = []
        for i, s in enumerate(sources or ()):
            if isinstance(s, str):
                from .uncertainty import get_source

                get_source(s)  # raises UnknownNameError listing what exists
                raise InputError(f"sources[{i}]", "a source instance (sources need a covariance)",
                                 repr(s))
            if not isinstance(s, UncertaintySource):
                raise InputError(f"sources[{i}]", "an UncertaintySource", type(s).__name__)
            s.validate(self.problem)
            out.append(s)
        return out

    # -- covariance pipeline ---------------------------------------------------------------------
    def propagate(self, lin, sources, K=None, timings=None):
        """Sum every source's contribution at linearisation ``lin``: (Sx, Su, Se, per-source)."""
        t = time.perf_counter()
        ctx = PropagationContext(self.problem, lin.xs, lin.us, lin.p, lin.Fx, lin.Fu, lin.Fp, K,
                                 t0=self.problem.t0)
        Sx = Su = None
        Se, per = {}, {}
        for s in sources:
            c = s.contribute(ctx)
            key = s.name or type(s).__name__
            if key in per:  # two sources of one class: keep both
                key = f"{key}#{sum(k.split('#')[0] == key for k in per) + 1}"
            per[key] = c
            Sx, Su = _sum(Sx, c.Sx), _sum(Su, c.Su)
            for con, S in c.Se.items():
                Se[con] = S if con not in Se else Se[con] + S
        if timings is not None:
            timings["sensitivities"] += time.perf_counter() - t
        return Sx, Su, Se, per

    def iterate(self, x0, p, sources, delta, xs, us, *, max_iter, warm=None, K=None,
                feedback=None, timings=None, soft=False, line_search=False):
        """Run up to ``max_iter`` SQP iterations from ``(xs, us)``; the engine of solve and MPC.

        Returns ``(xs, us, status, iterations, last QPResult, extras)`` where extras holds the
        covariances, back-offs and gains of the last linearisation.
        """
        pb, S = self.problem, self.problem.model.state
        st, backend = (self.soft("state" if soft is True else soft) if soft
                       else (self.structure, self.backend))
        if warm is not None and warm.x is not None and len(warm.x) != st.nz:
            warm = None
        feedback = self.feedback if feedback is None else feedback
        T = timings if timings is not None else dict.fromkeys(PHASES, 0.0)
        uncertain = bool(sources) and (delta < 0.5 or any(
            c.delta is not None and c.delta < 0.5 for c in pb.constraints))
        status, res, prev_beta = "max_iter", warm, None
        extras = dict(Sx=None, Su=None, Se={}, per={}, betas=None, K=K, lin=None)
        it, prev = 0, None
        for it in range(1, max_iter + 1):
            t = time.perf_counter()
            lin = pb.linearize(xs, us, p)
            if prev is not None:  # backtrack while the merit rose (the step was taken)
                pxs, pus, pdx, pdu, phi0, mu, pbeta = prev
                alpha = 1.0
                # a relative slack of 1e-8 lets the last, gap-closing steps through (Maratos)
                while (self.merit(lin, pbeta, mu) > phi0 + 1e-8 * (1.0 + abs(phi0))
                       and alpha > 1.0 / 64):
                    alpha *= 0.5
                    xs, us = S.integrate_batch(pxs, alpha * pdx), pus + alpha * pdu
                    lin = pb.linearize(xs, us, p)
            T["derivatives"] += time.perf_counter() - t
            if uncertain:
                if feedback:
                    t = time.perf_counter()
                    duals = (st.constraint_duals(res.z) if res is not None and res.ok
                             else [None] * len(pb.constraints))
                    K = compute_gains(lin.Fx, lin.Fu, lin.Hxx, lin.Huu,
                                      active_input_rows(pb, lin, duals))
                    T["gains"] += time.perf_counter() - t
                Sx, Su, Se, per = self.propagate(lin, sources, K, T)
                t = time.perf_counter()
                betas = constraint_back_offs(lin.cons, pb.knots, pb.constraints, Sx, Su, Se, delta)
                T["sensitivities"] += time.perf_counter() - t  # tightening counts here too
                extras.update(Sx=Sx, Su=Su, Se=Se, per=per, K=K)
            else:
                betas = [np.zeros_like(cv.g) for cv in lin.cons]
            extras["betas"] = betas
            extras["lin"] = lin
            t = time.perf_counter()
            mats = st.fill(lin, S.difference(xs[0], x0), betas)
            T["qp_build"] += time.perf_counter() - t
            t = time.perf_counter()
            # delta form: the step goes to zero, the multipliers to their optimum
            ws = None if res is None or res.x is None else QPResult(
                "solved", x=np.zeros_like(res.x), y=res.y, z=res.z)
            res = backend.solve(*mats, warm=ws)
            T["qp_solve"] += time.perf_counter() - t
            if not res.ok:  # a QP that stopped early is no solution either
                status = "infeasible" if res.status == "infeasible" else "failed"
                break
            dxs, dus = st.split(res.x)
            if line_search:
                mu = 10.0 * (1.0 + max(float(np.max(np.abs(res.y), initial=0.0)),
                                       float(np.max(np.abs(res.z), initial=0.0))))
                prev = (xs, us, dxs, dus, self.merit(lin, betas, mu), mu, betas)
            xs = S.integrate_batch(xs, dxs)
            us = us + dus
            step = max(np.max(np.abs(dxs) / (1.0 + np.abs(xs[:, : S.ndx] if S.nx == S.ndx
                                                           else 0.0)), initial=0.0),
                       np.max(np.abs(dus) / (1.0 + np.abs(us)), initial=0.0))
            dbeta = (0.0 if prev_beta is None else
                     max((float(np.max(np.abs(a - b), initial=0.0))
                          for a, b in zip(betas, prev_beta)), default=0.0))
            prev_beta = betas
            if step < self.tol and (not uncertain or dbeta < self.tol):
                status = "solved"
                break
        return xs, us, status, it, res, extras

    # -- public -----------------------------------------------------------------------------------
    def solve(self, x0, p0=None, sources=(), delta: float = 0.5, *, xs=None, us=None,
              max_iter: int | None = None) -> Plan:
        """Solve D-TO (no sources or δ = 0.5) or SuperR-TO (sources, δ < 0.5).

        ``xs``/``us`` warm-start the SQP (default: roll out zero inputs / ``u_ref``).
        """
        pb, m = self.problem, self.problem.model
        x0 = as_vector("x0", x0, m.nx)
        p = pb.check_p(p0)
        delta = check_delta("delta", delta)
        sources = self._check_sources(sources)
        if us is None:
            us = pb.cost.u_ref.copy()
        if xs is None:
            xs = pb.rollout(x0, us, p)
        xs, us = pb.check_trajectory(xs, us)
        T = dict.fromkeys(PHASES, 0.0)
        xs, us, status, it, res, ex = self.iterate(
            x0, p, sources, delta, xs.copy(), us.copy(), max_iter=max_iter or self.max_iter,
            timings=T, line_search=self.line_search)
        if status in ("solved", "max_iter") and sources:
            # covariances at the final trajectory, for reports and plots
            lin = pb.linearize(xs, us, p)
            Sx, Su, Se, per = self.propagate(lin, sources, ex["K"])
            ex.update(Sx=Sx, Su=Su, Se=Se, per=per)
            ex["betas"] = constraint_back_offs(lin.cons, pb.knots, pb.constraints, Sx, Su, Se,
                                               delta)
        return Plan(xs=xs, us=us, p=p, delta=delta, status=status, iterations=it,
                    cost=pb.cost_value(xs, us), Sx=ex["Sx"], Su=ex["Su"], Se=ex["Se"],
                    contributions=ex["per"], backoffs=ex["betas"] or [], K=ex["K"], qp=res,
                    timings=T)
