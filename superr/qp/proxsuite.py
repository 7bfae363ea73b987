"""Persistent ProxQP (proxsuite) sparse solver with primal-dual warm start (the paper's solver).

Three things made it fall back on 55–82 of 500 racetrack steps and put the toy's lowest
feasible δ at 0.0536 (0.049 with every other backend):

- the full Hessian went through sparse addition, which drops entries that are zero at this
  iterate, so the pattern changed between solves and ``update`` (which assumes the pattern of
  ``init``) solved a different QP: objectives 3.2 below the true optimum on the racetrack.
  :class:`~superr.qp.base.SymmetricPattern` keeps the pattern fixed;
- rotor speeds in rpm (Huu ≈ 2e-6) and ℓ1 slacks (price 1e3, Hessian 1e-8) made the
  proximal ALM take ~1200 iterations and hit ``max_iter`` 1000; the variables are scaled
  (:func:`~superr.qp.base.column_scaling`): 11 iterations;
- warm multipliers from the previous SQP iterate stall it near the feasibility boundary:
  a warm solve that does not converge is retried once, cold (``info`` says so).
"""

from __future__ import annotations

import time

import numpy as np
import scipy.sparse as sp

from ..exceptions import InputError
from .base import QPBackend, QPResult, SymmetricPattern, column_scaling, scaled_values


class ProxsuiteBackend(QPBackend):
    """ProxQP's sparse solver on the column-scaled QP, warm started from the last result."""

    name = "proxsuite"
    persistent = True

    def __init__(self, **options):
        super().__init__(**{"eps_abs": 1e-9, "eps_rel": 0.0, "max_iter": 1000, **options})
        import proxsuite

        self._ps = proxsuite
        self._qp = None
        self._structure = None

    def configure(self, structure):
        """Keep the structure: it tells inputs and slacks apart for the variable scaling."""
        self._structure = structure

    def reset(self):
        """Drop the solver: the next solve sets it up again."""
        self._qp = None

    def _new_qp(self, H, q, A, b, G, lo, h):
        """A ProxQP sparse solver with the options set, initialised on the scaled QP."""
        ps = self._ps
        qp = ps.proxqp.sparse.QP(H.shape[0], A.shape[0], G.shape[0])
        qp.settings.verbose = False
        for k, v in self.options.items():
            if not hasattr(qp.settings, k):
                raise InputError(f"qp option {k!r}", "a proxsuite setting", "an unknown name")
            setattr(qp.settings, k, v)
        qp.settings.initial_guess = ps.proxqp.InitialGuess.WARM_START
        qp.init(H, q, A, b, G, lo, h)
        return qp

    def solve(self, P, q, A, b, G, h, warm=None) -> QPResult:
        """Solve, warm started from ``warm`` (a previous :class:`QPResult` with ``x`` and ``y``).

        The solver is set up again when ``P``'s pattern changes; a warm solve that does not
        converge is retried once cold.
        """
        ps = self._ps
        t = time.perf_counter()
        nin = G.shape[0]
        lo = np.full(nin, -1e20)
        if self._qp is not None and not self._sym.matches(P):
            self._qp = None
        if self._qp is None:
            # fixed patterns (explicit zeros kept): ProxQP's sparse update assumes them
            D = column_scaling(self._structure, P, q)
            self._D = np.ones(P.shape[0]) if D is None else D
            self._sym = SymmetricPattern(P)
            self._f = (scaled_values(P, self._D, self._D), scaled_values(A, None, self._D),
                       scaled_values(G, None, self._D))
        fP, fA, fG = self._f
        H = self._sym.matrix(P, fP)
        q = q * self._D
        A = sp.csc_matrix((A.data * fA, A.indices, A.indptr), A.shape)
        G = sp.csc_matrix((G.data * fG, G.indices, G.indptr), G.shape)
        if self._qp is None:
            self._qp = self._new_qp(H, q, A, b, G, lo, h)
        else:
            # SQP Jacobians change between solves: rescale, or ProxQP can stall for minutes
            self._qp.update(H=H, g=q, A=A, b=b, C=G, l=lo, u=h, update_preconditioner=True)
        qp = self._qp
        S = ps.proxqp.QPSolverOutput
        note = ""
        if warm is not None and warm.x is not None and warm.y is not None:
            qp.solve(warm.x / self._D, warm.y, warm.z if warm.z is not None else np.zeros(nin))
            if qp.results.info.status != S.PROXQP_SOLVED:
                # warm multipliers of the previous SQP iterate can stall the proximal ALM
                # near the feasibility boundary (the toy at δ 0.049: 1133 iterations, then
                # max_iter; cold: 7 SQP iterations to the optimum): retry once, cold
                note = (f" (warm start stalled: {str(qp.results.info.status).split('.')[-1]}"
                        f" after {int(qp.results.info.iter)} iterations; retried cold)")
                qp.settings.initial_guess = ps.proxqp.InitialGuess.NO_INITIAL_GUESS
                qp.solve()
                qp.settings.initial_guess = ps.proxqp.InitialGuess.WARM_START
        else:
            qp.solve()
        dt = time.perf_counter() - t
        r = qp.results
        st = r.info.status
        if st == S.PROXQP_SOLVED:
            return QPResult("solved", x=np.array(r.x) * self._D, y=np.array(r.y),
                            z=np.maximum(np.array(r.z), 0.0), iterations=int(r.info.iter),
                            solve_time=dt, info=f"proxqp: PROXQP_SOLVED{note}")
        status = {S.PROXQP_PRIMAL_INFEASIBLE: "infeasible",
                  S.PROXQP_MAX_ITER_REACHED: "max_iter"}.get(st, "failed")
        self._qp = None
        word = str(st).split(".")[-1]
        return QPResult(status, iterations=int(r.info.iter), solve_time=dt,
                        info=f"proxqp: {word} after {int(r.info.iter)} iterations{note}")
