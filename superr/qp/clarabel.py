"""Clarabel (interior point, sparse) through its own API: scaled, with its status words kept.

Clarabel solves ``min ½ zᵀPz + qᵀz  s.t.  C z + s = d, s ∈ K`` with ``C = [A; G]``,
``d = [b; h]`` and ``K = {0}^neq × ℝ₊^nin``. Through ``qpsolvers`` every unsolved QP came back
as "failed" (the reason only in ``extras``); here ``SolverStatus.PrimalInfeasible`` becomes
"infeasible", ``MaxIterations``/``MaxTime`` "max_iter", and the rest "failed", with
Clarabel's word in ``info``. On the racetrack's exact-penalty QP (rpm inputs, slack Hessian
1e-8 beside a price 1e3) Clarabel stopped with ``InsufficientProgress`` on ~6 % of steps;
the variables are scaled first (:func:`~superr.qp.base.column_scaling`).
Interior point: no warm start; the solver object is rebuilt every call (its data update
keeps neither symbolic factorisation nor iterate across a new right-hand side).
"""

from __future__ import annotations

import time

import numpy as np
import scipy.sparse as sp

from ..exceptions import InputError
from .base import QPBackend, QPResult, StackedPattern, column_scaling, scaled_values

#: Clarabel status -> ours ("AlmostSolved": reduced tolerances met, still a solution)
STATUS = {"Solved": "solved", "AlmostSolved": "solved",
          "PrimalInfeasible": "infeasible", "AlmostPrimalInfeasible": "infeasible",
          "MaxIterations": "max_iter", "MaxTime": "max_iter"}


class ClarabelBackend(QPBackend):
    """Clarabel's ``DefaultSolver`` (see the module docstring); options are its settings."""

    name = "clarabel"
    persistent = False

    def __init__(self, **options):
        super().__init__(**{"verbose": False, **options})
        import clarabel

        self._cl = clarabel
        self._structure = None
        self._stack = None

    def configure(self, structure):
        """Keep the structure: it tells inputs and slacks apart for the variable scaling."""
        self._structure = structure

    def reset(self):
        """Forget the set-up (the next solve starts afresh)."""
        self._stack = None

    def _settings(self):
        s = self._cl.DefaultSettings()
        for k, v in self.options.items():
            if not hasattr(s, k):
                raise InputError(f"qp option {k!r}", "a clarabel setting", "an unknown name")
            setattr(s, k, v)
        return s

    def solve(self, P, q, A, b, G, h, warm=None) -> QPResult:
        """Build and solve (interior point: ``warm`` is not used)."""
        t = time.perf_counter()
        cl = self._cl
        neq, nin = A.shape[0], G.shape[0]
        if self._stack is None or not self._stack.matches(A, G):
            self._stack = StackedPattern(A, G)
            D = column_scaling(self._structure, P, q)
            self._D = np.ones(P.shape[0]) if D is None else D
        D = self._D
        C = self._stack.matrix(A, G)
        C.data *= scaled_values(C, None, D)
        Ps = sp.csc_matrix((P.data * scaled_values(P, D, D), P.indices, P.indptr), P.shape)
        cones = [cl.ZeroConeT(neq)] + ([cl.NonnegativeConeT(nin)] if nin else [])
        try:
            solver = cl.DefaultSolver(Ps, q * D, C, np.r_[b, h], cones, self._settings())
            sol = solver.solve()
        except Exception as exc:  # a backend crash is a failed solve, not a crash
            return QPResult("failed", solve_time=time.perf_counter() - t,
                            info=f"clarabel: {exc!r}")
        dt = time.perf_counter() - t
        word = str(sol.status).split(".")[-1]
        status = STATUS.get(word, "failed")
        reason = f"clarabel: {word} after {sol.iterations} iterations"
        x = np.asarray(sol.x) * D
        if status != "solved" or not np.all(np.isfinite(x)):
            return QPResult(status if status != "solved" else "failed",
                            iterations=int(sol.iterations), solve_time=dt, info=reason)
        zz = np.asarray(sol.z)
        return QPResult("solved", x=x, y=zz[:neq].copy(), z=np.maximum(zz[neq:], 0.0),
                        iterations=int(sol.iterations), solve_time=dt, info=reason)
