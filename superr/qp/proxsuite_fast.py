"""Persistent ProxQP (proxsuite) sparse solver with primal-dual warm start (the paper's solver)."""

from __future__ import annotations

import time

import numpy as np

from ..exceptions import InputError
from .base import QPBackend, QPResult, full_symmetric


class ProxsuiteBackend(QPBackend):
    name = "proxsuite"
    persistent = True

    def __init__(self, **options):
        super().__init__(**{"eps_abs": 1e-9, "eps_rel": 0.0, "max_iter": 1000, **options})
        import proxsuite

        self._ps = proxsuite
        self._qp = None

    def reset(self):
        self._qp = None

    def solve(self, P, q, A, b, G, h, warm=None) -> QPResult:
        ps = self._ps
        t = time.perf_counter()
        H = full_symmetric(P)
        nin = G.shape[0]
        lo = np.full(nin, -1e20)
        if self._qp is None:
            qp = ps.proxqp.sparse.QP(P.shape[0], A.shape[0], nin)
            qp.settings.verbose = False
            for k, v in self.options.items():
                if not hasattr(qp.settings, k):
                    raise InputError(f"qp option {k!r}", "a proxsuite setting", "an unknown name")
                setattr(qp.settings, k, v)
            qp.settings.initial_guess = ps.proxqp.InitialGuess.WARM_START
            qp.init(H, q, A, b, G, lo, h)
            self._qp = qp
        else:
            # SQP Jacobians change between solves: rescale, or ProxQP can stall for minutes
            self._qp.update(H=H, g=q, A=A, b=b, C=G, l=lo, u=h, update_preconditioner=True)
        qp = self._qp
        if warm is not None and warm.x is not None and warm.y is not None:
            qp.solve(warm.x, warm.y, warm.z if warm.z is not None else np.zeros(nin))
        else:
            qp.solve()
        dt = time.perf_counter() - t
        r = qp.results
        st = r.info.status
        S = ps.proxqp.QPSolverOutput
        if st == S.PROXQP_SOLVED:
            return QPResult("solved", x=np.array(r.x), y=np.array(r.y),
                            z=np.maximum(np.array(r.z), 0.0), iterations=int(r.info.iter),
                            solve_time=dt)
        status = {S.PROXQP_PRIMAL_INFEASIBLE: "infeasible",
                  S.PROXQP_MAX_ITER_REACHED: "max_iter"}.get(st, "failed")
        self._qp = None
        return QPResult(status, iterations=int(r.info.iter), solve_time=dt, info=str(st))
