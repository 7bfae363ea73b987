"""DAQP (dual active set, dense) on the full multiple-shooting QP, scaled and warm-started.

DAQP takes ``blower ≤ C z ≤ bupper`` with ``sense = 5`` marking the dynamics rows as
equalities. Through ``qpsolvers`` it failed on the exact-penalty (slack) QP of the
racetrack with exit flag -2 (cycling) or 4: the slack columns have a Hessian of 1e-8 next to
a price of 1e3 and the rotor speeds are in rpm (Huu ≈ 2e-6), so the active-set's
factorisations pivot on near-zero numbers. Here the variables are scaled first
(:func:`~superr.qp.base.column_scaling`: inputs by ``1/√Huu``, slacks to a price of 0.1) and
DAQP's proximal regularisation (``eps_prox``, negative = automatic) handles the
remaining near-singular directions. The previous multipliers warm-start the active set.

Dense: each solve costs O(n²) memory and an O(n³) factorisation of the active set, fine up
to a few hundred variables (the racetrack QP has 372).
"""

from __future__ import annotations

import time

import numpy as np

from ..exceptions import InputError
from .base import QPBackend, QPResult, column_scaling, full_symmetric

#: DAQP's exit flags (daqp/include/constants.h) -> (our status, DAQP's name)
EXIT_FLAGS = {1: ("solved", "EXIT_OPTIMAL"), 2: ("solved", "EXIT_SOFT_OPTIMAL"),
              -1: ("infeasible", "EXIT_INFEASIBLE"), -2: ("failed", "EXIT_CYCLE"),
              -3: ("failed", "EXIT_UNBOUNDED"), -4: ("max_iter", "EXIT_ITERLIMIT"),
              -5: ("failed", "EXIT_NONCONVEX"), -6: ("failed", "EXIT_OVERDETERMINED_INITIAL")}

DEFAULTS = {"primal_tol": 1e-8, "iter_limit": 2000, "eps_prox": -1e-6}


class DaqpBackend(QPBackend):
    name = "daqp"
    persistent = False

    def __init__(self, **options):
        super().__init__(**{**DEFAULTS, **options})
        import daqp

        self._daqp = daqp
        self._structure = None
        self._D = None

    def configure(self, structure):
        self._structure = structure

    def reset(self):
        self._D = None

    def solve(self, P, q, A, b, G, h, warm=None) -> QPResult:
        t = time.perf_counter()
        neq, nin = A.shape[0], G.shape[0]
        if self._D is None or self._D.size != P.shape[0]:
            D = column_scaling(self._structure, P, q)
            self._D = np.ones(P.shape[0]) if D is None else D
        D = self._D
        H = full_symmetric(P).toarray() * D[:, None] * D[None, :]
        C = np.vstack([A.toarray(), G.toarray()]) * D[None, :]
        bu = np.r_[b, h]
        bl = np.r_[b, np.full(nin, -1e30)]
        sense = np.r_[np.full(neq, 5), np.zeros(nin)].astype(np.int32)
        kw = {}
        if warm is not None and warm.y is not None and warm.z is not None:
            kw["dual_start"] = np.r_[warm.y, warm.z]
        try:
            x, _, flag, info = self._daqp.solve(np.ascontiguousarray(H), q * D,
                                                np.ascontiguousarray(C), bu, bl, sense,
                                                **kw, **self.options)
        except TypeError as exc:
            raise InputError("qp options", "daqp settings", str(exc)) from exc
        dt = time.perf_counter() - t
        flag = int(flag)
        status, word = EXIT_FLAGS.get(flag, ("failed", "unknown exit flag"))
        it = int(info.get("iterations", 0))
        reason = f"daqp: exit flag {flag} ({word}) after {it} iterations"
        x = np.asarray(x) * D
        if status != "solved" or not np.all(np.isfinite(x)):
            return QPResult(status if status != "solved" else "failed", iterations=it,
                            solve_time=dt, info=reason)
        lam = np.asarray(info["lam"])
        return QPResult("solved", x=x, y=lam[:neq].copy(), z=np.maximum(lam[neq:], 0.0),
                        iterations=it, solve_time=dt, info=reason)
