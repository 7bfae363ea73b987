"""Persistent PIQP sparse solver: set up once, then ``update`` values in place.

PIQP is an interior-point method, so it takes no primal warm start; reusing its symbolic
factorisation and preconditioner across MPC steps is what saves time. The QP's variables are
ordered knot by knot (slacks included), so PIQP's multistage KKT solver is the default for
stages of 8 or more variables. Options are set on
``solver.settings`` by name (e.g. ``eps_abs=1e-7``, ``kkt_solver=piqp.sparse_multistage``).
"""

from __future__ import annotations

import time

import numpy as np

from ..exceptions import InputError
from .base import QPBackend, QPResult


class PiqpBackend(QPBackend):
    """PIQP's sparse interior-point solver, set up once and updated in place per solve."""

    name = "piqp"
    persistent = True

    def __init__(self, **options):
        super().__init__(**options)
        import piqp

        self._piqp = piqp
        self._solver = None
        self._multistage = True

    def configure(self, structure):
        """Use the multistage KKT solver when a stage has 8 or more variables."""
        # multistage pays off from stages of ~8 variables (quadrotor: 16; the toy's 4: slower)
        self._multistage = structure.ndx + structure.nu >= 8

    def reset(self):
        """Drop the solver: the next solve sets it up again."""
        self._solver = None

    def _setup(self, P, q, A, b, G, h):
        piqp = self._piqp
        s = piqp.SparseSolver()
        s.settings.verbose = False
        # the QP is block-banded by knot (slacks included): the multistage KKT solver halves
        # the quadrotor's solve time (measured: 1.43 -> 0.77 ms at N 20, 5.98 -> 3.68 ms at
        # N 80) but slows tiny stages down (the toy's 2 + 2 variables)
        ms = getattr(getattr(piqp, "KKTSolver", None), "sparse_multistage", None)
        if ms is not None and self._multistage and "kkt_solver" not in self.options:
            s.settings.kkt_solver = ms
        for k, v in self.options.items():
            if not hasattr(s.settings, k):
                raise InputError(f"qp option {k!r}", "a piqp setting", "an unknown name")
            setattr(s.settings, k, v)
        hl = np.full(G.shape[0], -np.inf)
        s.setup(P, q, A, b, G if G.shape[0] else None, hl if G.shape[0] else None,
                h if G.shape[0] else None)
        self._solver, self._nin = s, G.shape[0]

    def solve(self, P, q, A, b, G, h, warm=None) -> QPResult:
        """Solve (setting up on the first call, else updating values); ``warm`` is unused."""
        t = time.perf_counter()
        if self._solver is None:
            self._setup(P, q, A, b, G, h)
        else:
            if self._nin:
                self._solver.update(P=P, c=q, A=A, b=b, G=G, h_u=h)
            else:
                self._solver.update(P=P, c=q, A=A, b=b)
        st = self._solver.solve()
        dt = time.perf_counter() - t
        P_ = self._piqp
        r = self._solver.result
        if st == P_.PIQP_SOLVED:
            z = np.array(r.z_u) if self._nin else np.zeros(0)
            return QPResult("solved", x=np.array(r.x), y=np.array(r.y), z=z,
                            iterations=int(r.info.iter), solve_time=dt)
        status = {P_.PIQP_PRIMAL_INFEASIBLE: "infeasible",
                  P_.PIQP_MAX_ITER_REACHED: "max_iter"}.get(st, "failed")
        # a failed factorisation can poison the persistent state: set up afresh next time
        self._solver = None
        word = str(st).split(".")[-1]
        return QPResult(status, iterations=int(r.info.iter), solve_time=dt,
                        info=f"piqp: {word} after {int(r.info.iter)} iterations")
