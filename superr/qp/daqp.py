"""DAQP (dual active set, dense) on the condensed multiple-shooting QP, scaled, warm-started.

Through ``qpsolvers`` DAQP got the full QP (372 variables on the racetrack, the 252 dynamics
rows as equalities) and failed on the exact-penalty (slack) QP with exit flag -2 (cycling)
or 4: the slack columns have a Hessian of 1e-8 beside a price of 1e3 and the rotor speeds
are in rpm (Huu ≈ 2e-6), so the active set's factorisations pivot on near-zero numbers.
Here:

- the states are eliminated through the dynamics (condensing): DAQP sees the inputs and
  slacks only (120 variables, no equality rows), the equality multipliers are recovered
  from stationarity afterwards. The condensed QP is a rendering of the stage-wise QP
  (:class:`~superr.qp.condensed.StageCondensing`, the dynamics recursion from ``δx_0``
  stage by stage), made at the solver's QP build (:meth:`DaqpBackend.stage`); CSC matrices
  of the configured structure handed to :meth:`DaqpBackend.solve` are condensed from the
  sparse matrices (:class:`~superr.qp.condensed.CscCondensing`, the same QP to rounding);
- the variables are scaled (:func:`~superr.qp.base.column_scaling`: inputs by ``1/√Huu``,
  slacks to a price of 0.1) and DAQP's proximal regularisation (``eps_prox``, negative =
  automatic) handles the remaining near-singular directions;
- the previous inequality multipliers warm-start the active set.

Measured on 110 racetrack QPs (N 20): all solved, 8 ms median (the full dense QP: 35–80 ms).
Without a structure (a QP given by hand) the full QP is solved, equalities as ``sense`` 5.
"""

from __future__ import annotations

import time

import numpy as np
import scipy.sparse as sp

from ..exceptions import InputError
from .base import QPBackend, QPResult, column_scaling, full_symmetric
from .condensed import CscCondensing, StageCondensing
from .stagewise import StageQP

#: DAQP's exit flags (daqp/include/constants.h) -> (our status, DAQP's name)
EXIT_FLAGS = {1: ("solved", "EXIT_OPTIMAL"), 2: ("solved", "EXIT_SOFT_OPTIMAL"),
              -1: ("infeasible", "EXIT_INFEASIBLE"), -2: ("failed", "EXIT_CYCLE"),
              -3: ("failed", "EXIT_UNBOUNDED"), -4: ("max_iter", "EXIT_ITERLIMIT"),
              -5: ("failed", "EXIT_NONCONVEX"), -6: ("failed", "EXIT_OVERDETERMINED_INITIAL")}

DEFAULTS = {"primal_tol": 1e-8, "iter_limit": 2000, "eps_prox": -1e-6}


class DaqpBackend(QPBackend):
    """DAQP on the condensed QP (see the module docstring); options go to ``daqp.solve``."""

    name = "daqp"
    persistent = False

    def __init__(self, **options):
        super().__init__(**{**DEFAULTS, **options})
        import daqp

        self._daqp = daqp
        self._structure = None
        self._D = None
        self._staged = (None, None)  # the StageQP stage() condensed, and its condensing

    def configure(self, structure):
        """Keep the structure: state columns to condense, inputs and slacks to scale."""
        self._structure = structure

    def reset(self):
        """Forget the set-up (the next solve starts afresh)."""
        self._D = None
        self._staged = (None, None)

    def stage(self, structure, lin, dx0, backoffs):
        """The :class:`~superr.qp.stagewise.StageQP` at ``lin``, condensed now (the solver's
        QP build), without a CSC rendering; None when a block has another shape."""
        qp = StageQP(structure, lin, dx0, backoffs)
        cond = StageCondensing.of(qp)
        self._staged = (qp, cond)
        return None if cond is None else qp

    def solve_staged(self, staged, warm=None) -> QPResult:
        """The condensed rendering of ``staged``
        (:class:`~superr.qp.condensed.StageCondensing`) solved."""
        t = time.perf_counter()
        qp, cond = self._staged
        self._staged = (None, None)
        if qp is not staged or cond is None:
            cond = StageCondensing.of(staged)
            if cond is None:  # blocks of other shapes: the CSC rendering says what is wrong
                return self.solve(*staged.matrices(), warm=warm)
        st = staged.structure
        if self._D is None or self._D.size != st.nz:
            d = np.zeros(st.nz)  # the scaling reads P's diagonal at the inputs, q at slacks
            d[st.iu[:, None] + np.arange(st.nu)] = np.diagonal(staged.lin.Huu, 0, 1, 2)
            q = np.zeros(st.nz)
            q[st.slack_cols] = staged.layout.penalty
            self._D = column_scaling(st, sp.diags(d).tocsc(), q)
        return self._solve_condensed(cond, warm, t)

    def solve(self, P, q, A, b, G, h, warm=None) -> QPResult:
        """Condensed (:class:`~superr.qp.condensed.CscCondensing`) when these are the configured
        structure's
        matrices, else the full QP."""
        t = time.perf_counter()
        cond = CscCondensing.of(self._structure, P, q, A, b, G, h)
        if self._D is None or self._D.size != P.shape[0]:
            D = column_scaling(self._structure, P, q)
            self._D = np.ones(P.shape[0]) if D is None else D
        if cond is None:
            return self._solve_full(P, q, A, b, G, h, warm, t)
        return self._solve_condensed(cond, warm, t)

    def _call(self, H, f, C, bu, bl, sense, dual_start):
        kw = {} if dual_start is None else {"dual_start": dual_start}
        try:
            return self._daqp.solve(np.ascontiguousarray(H), f, np.ascontiguousarray(C), bu, bl,
                                    sense, **kw, **self.options)
        except TypeError as exc:
            raise InputError("qp options", "daqp settings", str(exc)) from exc

    @staticmethod
    def _verdict(flag, info):
        flag = int(flag)
        status, word = EXIT_FLAGS.get(flag, ("failed", "unknown exit flag"))
        it = int(info.get("iterations", 0))
        return status, it, f"daqp: exit flag {flag} ({word}) after {it} iterations"

    def _solve_condensed(self, cond, warm, t):
        """DAQP on a condensing's QP, scaled, in the inputs and slacks only (racetrack: 120
        of 372 variables, and no equality rows)."""
        D = self._D[cond.free]
        nin = cond.h.size
        ds = np.asarray(warm.z) if warm is not None and warm.z is not None else None
        out = self._run(t, D, cond.H * D[:, None] * D[None, :], cond.f * D, cond.C * D[None, :],
                        cond.h, np.full(nin, -1e30), np.zeros(nin, dtype=np.int32), ds)
        if isinstance(out, QPResult):
            return out
        v, info, it, reason = out
        lam = np.maximum(np.asarray(info["lam"]), 0.0)
        z, y = cond.recover(v, lam)
        return QPResult("solved", x=z, y=y, z=lam, iterations=it,
                        solve_time=time.perf_counter() - t, info=reason + " (condensed)")
    def _solve_full(self, P, q, A, b, G, h, warm, t):
        """The QP as given, equalities as DAQP equality rows (``sense`` 5)."""
        D = self._D
        neq, nin = A.shape[0], G.shape[0]
        H = full_symmetric(P).toarray() * D[:, None] * D[None, :]
        C = np.vstack([A.toarray(), G.toarray()]) * D[None, :]
        sense = np.r_[np.full(neq, 5), np.zeros(nin)].astype(np.int32)
        ds = (np.r_[warm.y, warm.z] if warm is not None and warm.y is not None
              and warm.z is not None else None)
        out = self._run(t, D, H, q * D, C, np.r_[b, h], np.r_[b, np.full(nin, -1e30)], sense,
                        ds)
        if isinstance(out, QPResult):
            return out
        x, info, it, reason = out
        lam = np.asarray(info["lam"])
        return QPResult("solved", x=x, y=lam[:neq].copy(), z=np.maximum(lam[neq:], 0.0),
                        iterations=it, solve_time=time.perf_counter() - t, info=reason)

    def _run(self, t, D, H, f, C, bu, bl, sense, ds):
        """DAQP on the scaled QP: ``(x unscaled, info, iterations, reason)``, or the
        :class:`QPResult` of a solve that gave no finite solution."""
        x, _, flag, info = self._call(H, f, C, bu, bl, sense, ds)
        status, it, reason = self._verdict(flag, info)
        x = np.asarray(x) * D
        if status != "solved" or not np.all(np.isfinite(x)):
            return QPResult(status if status != "solved" else "failed", iterations=it,
                            solve_time=time.perf_counter() - t, info=reason)
        return x, info, it, reason
