"""Any ``qpsolvers`` backend by name (``qpsolvers.available_solvers``).

Each solve builds a :class:`qpsolvers.Problem` from the in-place-filled matrices and calls
:func:`qpsolvers.solve_problem`; dense-only solvers get dense arrays. Slower than the
persistent fast paths, but it works for every installed solver, with options unchanged.
"""

from __future__ import annotations

import time
import warnings

import numpy as np

from .base import QPBackend, QPResult, full_symmetric


#: accuracy defaults for first-order solvers, so every backend reaches the same optimum;
#: user options override them
TIGHT_DEFAULTS = {
    "osqp": {"eps_abs": 1e-4, "eps_rel": 1e-4, "eps_prim_inf": 1e-12, "eps_dual_inf": 1e-12,
             "max_iter": 100000, "polishing": True},
    "proxqp": {"eps_abs": 1e-9, "eps_rel": 0.0},
}


class QpsolversBackend(QPBackend):
    """``qpsolvers.solve_problem(problem, solver=name, **options)``."""

    def __init__(self, solver: str, **options):
        super().__init__(**{**TIGHT_DEFAULTS.get(solver, {}), **options})
        import qpsolvers

        self.name = solver
        self._qps = qpsolvers
        self.dense = solver not in qpsolvers.sparse_solvers

    def solve(self, P, q, A, b, G, h, warm=None) -> QPResult:
        qps = self._qps
        Pf = full_symmetric(P)
        mats = (Pf, A, G)
        if self.dense:
            mats = tuple(m.toarray() for m in mats)
        Pm, Am, Gm = mats
        has_g = G.shape[0] > 0
        prob = qps.Problem(Pm, q, Gm if has_g else None, h if has_g else None, Am, b)
        init = warm.x if (warm is not None and warm.x is not None) else None
        t = time.perf_counter()
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                sol = qps.solve_problem(prob, solver=self.name, initvals=init, **self.options)
        except Exception as exc:  # a backend crash is a failed solve, not a crash
            return QPResult("failed", info=repr(exc), solve_time=time.perf_counter() - t)
        dt = time.perf_counter() - t
        if not sol.found or sol.x is None or not np.all(np.isfinite(sol.x)):
            status = "failed"  # qpsolvers does not say whether infeasible or stopped
            return QPResult(status, solve_time=dt, info=str(getattr(sol, "extras", ""))[:200])
        z = sol.z if (has_g and sol.z is not None) else np.zeros(G.shape[0])
        y = sol.y if sol.y is not None else np.zeros(A.shape[0])
        return QPResult("solved", x=np.asarray(sol.x), y=np.asarray(y), z=np.maximum(z, 0.0),
                        solve_time=dt)
