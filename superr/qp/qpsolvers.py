"""Any ``qpsolvers`` backend by name (``qpsolvers.available_solvers``).

Each solve builds a :class:`qpsolvers.Problem` from the in-place-filled matrices and calls
:func:`qpsolvers.solve_problem`; dense-only solvers get dense arrays. Slower than the
persistent fast paths, but it works for every installed solver, with options unchanged.

An unsolved QP is classified from the solver's own words, which qpsolvers keeps in
``Solution.extras`` (``"status"``, or an ``"info"`` object with a ``status``): a primal
infeasibility certificate is "infeasible", an iteration or time limit "max_iter", anything
else "failed"; the words go to :attr:`QPResult.info`. A solver whose qpsolvers interface
keeps no status (DAQP's drops its exit flag) can only say "failed".
"""

from __future__ import annotations

import re
import time
import warnings

import numpy as np
import scipy.sparse as sp

from .base import QPBackend, QPResult, column_scaling, full_symmetric

#: accuracy defaults for first-order solvers, so every backend reaches the same optimum;
#: user options override them
TIGHT_DEFAULTS = {
    "osqp": {"eps_abs": 1e-5, "eps_rel": 1e-5, "max_iter": 10000, "polishing": True},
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
        self._structure = None

    def configure(self, structure):
        """Keep the structure: it tells inputs and slacks apart for the variable scaling."""
        self._structure = structure

    def twin(self) -> QpsolversBackend:
        """The same solver with the same options."""
        return QpsolversBackend(self.name, **self.options)

    def solve(self, P, q, A, b, G, h, warm=None) -> QPResult:
        """One ``qpsolvers.solve_problem`` call on the scaled QP."""
        qps = self._qps
        # the same variable scaling as the dedicated paths (rpm inputs, ℓ1 slacks)
        D = column_scaling(self._structure, P, q)
        D = np.ones(P.shape[0]) if D is None else D
        Dm = sp.diags(D)
        Pf = (Dm @ full_symmetric(P) @ Dm).tocsc()
        q = q * D
        mats = (Pf, (A @ Dm).tocsc(), (G @ Dm).tocsc())
        if self.dense:
            mats = tuple(m.toarray() for m in mats)
        Pm, Am, Gm = mats
        has_g = G.shape[0] > 0
        prob = qps.Problem(Pm, q, Gm if has_g else None, h if has_g else None, Am, b)
        init = warm.x / D if (warm is not None and warm.x is not None) else None
        t = time.perf_counter()
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                sol = qps.solve_problem(prob, solver=self.name, initvals=init, **self.options)
        except Exception as exc:  # a backend crash is a failed solve, not a crash
            return QPResult("failed", info=repr(exc), solve_time=time.perf_counter() - t)
        dt = time.perf_counter() - t
        if not sol.found or sol.x is None or not np.all(np.isfinite(sol.x)):
            status, word = classify(getattr(sol, "extras", None))
            return QPResult(status, solve_time=dt, info=f"{self.name} (qpsolvers): {word}")
        z = sol.z if (has_g and sol.z is not None) else np.zeros(G.shape[0])
        y = sol.y if sol.y is not None else np.zeros(A.shape[0])
        return QPResult("solved", x=np.asarray(sol.x) * D, y=np.asarray(y),
                        z=np.maximum(z, 0.0), solve_time=dt,
                        info=f"{self.name} (qpsolvers): solved")


def solver_word(extras) -> str:
    """The solver's own status word from ``qpsolvers.Solution.extras`` ("" if none)."""
    if not isinstance(extras, dict):
        return ""
    st = extras.get("status")
    if st is None and extras.get("info") is not None:
        st = getattr(extras["info"], "status", None)
    return "" if st is None else str(st).split(".")[-1]


def classify(extras) -> tuple[str, str]:
    """``(status, word)`` of an unsolved QP from its solver's words (see module docstring)."""
    word = solver_word(extras)
    # "PrimalInfeasible", "PROXQP_PRIMAL_INFEASIBLE", "primal infeasible" -> words
    w = re.sub(r"(?<=[a-z])(?=[A-Z])", " ", word).lower().replace("_", " ")
    if "infeasible" in w and "dual" not in w:
        status = "infeasible"
    elif "iter" in w or "time" in w:
        status = "max_iter"
    else:
        status = "failed"
    return status, word or "no status kept by the qpsolvers interface"
