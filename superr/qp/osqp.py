"""Persistent OSQP path: ``setup`` once, then ``update(Px, Ax, q, l, u)`` and warm start.

OSQP solves ``min ½ zᵀPz + qᵀz  s.t.  l ≤ C z ≤ u`` with ``C = [A; G]``, ``l = [b; -∞]``,
``u = [b; h]``. The stacked pattern is built once (``C``'s values are the concatenated
``A``/``G`` values through a fixed permutation), so an MPC step copies arrays and reuses
OSQP's factorisation pattern and scaling.

Why the generic path took seconds (measured on the racetrack QP, N 20, 372 variables): it
re-ran ``setup`` (Ruiz scaling, symbolic + numeric LDLᵀ) on every call, never warm-started,
and asked for ``eps 1e-4`` with ``eps_prim_inf 1e-12`` and ``max_iter 100000``: the rotor
speeds in rpm give Hessian entries of 2e-6 next to 36, ADMM crawls, and the 1e-12 certificate
tolerance means an infeasible QP is never certified, only iterated 100000 times. Here the
tolerances are an MPC's (``eps_abs 1e-4``, relative 1e-4; 1e-5 makes the toy's last SQP
iterations hit the cap), the certificate tolerances OSQP's
own defaults, iterations capped at 10000, polishing on (an exact KKT solve on the active set,
so the optimum matches the interior-point backends), and the step size ``rho`` adapts.
"""

from __future__ import annotations

import time

import numpy as np
import scipy.sparse as sp

from ..exceptions import InputError
from .base import QPBackend, QPResult, StackedPattern, column_scaling, kkt_residuals, scaled_values

#: MPC defaults; user options override them
DEFAULTS = {"eps_abs": 1e-4, "eps_rel": 1e-4, "max_iter": 10000, "polishing": True,
            "polish_refine_iter": 5, "adaptive_rho": True, "warm_starting": True,
            "check_termination": 10, "verbose": False}

#: relative KKT residuals (primal, stationarity, complementarity) under which a polished
#: iterate that stopped at ``max_iter`` counts as solved
KKT_ACCEPT = 1e-5


class OsqpBackend(QPBackend):
    """OSQP kept between solves (see the module docstring); options go to ``setup``."""

    name = "osqp"
    persistent = True

    def __init__(self, **options):
        super().__init__(**{**DEFAULTS, **options})
        import osqp

        self._osqp = osqp
        self._solver = None
        self._structure = None

    def configure(self, structure):
        """Keep the structure: it tells inputs and slacks apart for the variable scaling."""
        self._structure = structure

    def reset(self):
        """Forget the set-up (the next solve starts afresh)."""
        self._solver = None

    def _setup(self, P, q, A, b, G, h):
        self._stack = StackedPattern(A, G)
        C = self._stack.matrix(A, G)
        D = column_scaling(self._structure, P, q)
        self._D = np.ones(P.shape[0]) if D is None else D
        self._fP = scaled_values(P, self._D, self._D)
        self._fC = scaled_values(C, None, self._D)
        C.data *= self._fC
        lo, up = np.r_[b, np.full(G.shape[0], -np.inf)], np.r_[b, h]
        s = self._osqp.OSQP()
        try:
            s.setup(P=sp.csc_matrix((P.data * self._fP, P.indices, P.indptr), P.shape),
                    q=q * self._D, A=C, l=lo, u=up, **self.options)
        except (TypeError, ValueError) as exc:
            raise InputError("qp options", "osqp settings", str(exc)) from exc
        self._solver, self._pattern = s, (P.indptr.copy(), P.indices.copy())

    def _same_pattern(self, P, A, G):
        ip, ix = self._pattern
        return (np.array_equal(P.indptr, ip) and np.array_equal(P.indices, ix)
                and self._stack.matches(A, G))

    def solve(self, P, q, A, b, G, h, warm=None) -> QPResult:
        """Update values in place (set up on the first call or a new pattern), warm start
        from ``warm`` (zero step and its multipliers), solve."""
        t = time.perf_counter()
        neq = A.shape[0]
        if self._solver is None or not self._same_pattern(P, A, G):
            self._setup(P, q, A, b, G, h)
        else:
            self._solver.update(q=q * self._D, l=np.r_[b, np.full(G.shape[0], -np.inf)],
                                u=np.r_[b, h], Px=P.data * self._fP,
                                Ax=self._stack.values(A, G) * self._fC)
        s = self._solver
        if warm is not None and warm.x is not None:
            y = np.r_[warm.y if warm.y is not None else np.zeros(neq),
                      warm.z if warm.z is not None else np.zeros(G.shape[0])]
            s.warm_start(x=warm.x / self._D, y=y)
        else:
            s.warm_start(x=np.zeros(P.shape[0]), y=np.zeros(neq + G.shape[0]))
        r = s.solve(raise_error=False)
        dt = time.perf_counter() - t
        S = self._osqp.SolverStatus
        st, it = r.info.status_val, int(r.info.iter)
        reason = f"osqp: {r.info.status} after {it} iterations (polish {r.info.status_polish})"
        if st in (S.OSQP_SOLVED, S.OSQP_SOLVED_INACCURATE) and np.all(np.isfinite(r.x)):
            # "solved inaccurate" met the tolerances ×10: a solution, and ``info`` says so
            return QPResult("solved", x=np.array(r.x) * self._D, y=np.array(r.y[:neq]),
                            z=np.maximum(np.array(r.y[neq:]), 0.0), iterations=it,
                            solve_time=dt, info=reason)
        if st == S.OSQP_MAX_ITER_REACHED and r.info.status_polish == 1 and r.x is not None:
            # the polished iterate (an exact KKT solve on the guessed active set) is often
            # a solution although ADMM's own residuals have not met eps: check it on the
            # original QP and keep it if its KKT residuals are small
            x, y = np.array(r.x) * self._D, np.array(r.y[:neq])
            z = np.maximum(np.array(r.y[neq:]), 0.0)
            res = kkt_residuals(P, q, A, b, G, h, x, y, z)
            if np.all(np.isfinite(x)) and max(res) <= KKT_ACCEPT:
                return QPResult("solved", x=x, y=y, z=z, iterations=it, solve_time=dt,
                                info=reason + "; polished iterate accepted, KKT residuals "
                                + "/".join(f"{v:.1e}" for v in res))
        status = {S.OSQP_PRIMAL_INFEASIBLE: "infeasible",
                  S.OSQP_PRIMAL_INFEASIBLE_INACCURATE: "infeasible",
                  S.OSQP_MAX_ITER_REACHED: "max_iter",
                  S.OSQP_TIME_LIMIT_REACHED: "max_iter"}.get(st, "failed")
        return QPResult(status, iterations=it, solve_time=dt, info=reason)
