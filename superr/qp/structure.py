"""The multiple-shooting QP of one SQP iteration, declared: every knot's columns, every
constraint's rows and their kinds (hard, ℓ1-slacked, slack capped by the back-off).

:class:`QPStructure` declares, once per problem, the QP vector
``z = [δx_0, δu_0, slacks of knot 0, δx_1, …, δx_N]`` (knot ``k`` owns ``ix[k] … ix[k+1]``:
the QP stays block-banded) and the inequality rows: every constraint's rows at its knots
(``con_rows``, the first ``nin``), then ``−s ≤ 0`` for every slack, then ``s ≤ β`` for the
capped ones (``nineq`` in all). Both forms of the QP are views of that declaration, with
one numbering: the stage-wise form (:attr:`QPStructure.stages`,
:mod:`superr.qp.stagewise`), which every backend is handed, and the CSC rendering
(:attr:`QPStructure.csc`, :mod:`superr.qp.csc`), built on first use for the backends that
read matrices. It also reads a QP solution back (:meth:`QPStructure.split`,
:meth:`QPStructure.step_parts`, :meth:`QPStructure.constraint_duals`).
"""

from __future__ import annotations

import numpy as np

from .csc import CSCRendering
from .stagewise import StageLayout

_max = np.maximum.reduce


class QPStructure:
    """The declared QP of a :class:`~superr.ShootingProblem`: its columns (``ix``, ``iu``,
    ``slack_cols``, ``nz``), rows (``con_rows``, ``con_slacks``, ``nin``, ``nineq``) and
    row kinds, the stage layout, and the CSC rendering on first use (:attr:`csc`).

    ``soft="state"`` (or True) adds one slack ``s ≥ 0`` per state-constraint row
    (``G z − s ≤ h``) with the exact ℓ1 penalty ``penalty · Σ s``: the QP is then feasible
    whatever the back-offs, and equals the hard one whenever that is feasible and
    ``penalty`` exceeds its multipliers. ``soft="all"`` also gives input-constraint rows a
    slack capped by their back-off (``0 ≤ s ≤ β``): the chance tightening of the inputs may
    be given up, the physical limits never.
    """

    def __init__(self, problem, soft=False, penalty: float = 1e3):
        m, N = problem.model, problem.N
        self.N, self.ndx, self.nu = N, m.ndx, m.nu
        self.soft = "state" if soft is True else (soft or None)
        pairs = zip(problem.constraints, problem.constraint_data, strict=True)
        cons = [(c, d.knots, d) for c, d in pairs]
        self.penalty = penalty  # the price of a slack
        self._inequalities(cons, self._layout(cons))
        self.stages = StageLayout(self)  # the same QP, by stage (superr.qp.stagewise)
        self._csc = None  # the CSC rendering, made on first use (csc)
        self.rendered = None  # the StageQP the CSC matrices hold (StageQP.matrices)

    def _slack_kind(self, c):
        if self.soft and not c.uses_input:
            return "state"
        return "cap" if self.soft == "all" else None

    def _layout(self, cons):
        """Knot k owns [δx_k, δu_k, slacks of its rows]: the QP stays block-banded."""
        N, ndx, nu = self.N, self.ndx, self.nu
        cnt = np.zeros(N + 1, dtype=int)
        for c, ks, d in cons:
            if self._slack_kind(c):
                np.add.at(cnt, ks, d.nrows)
        nus = np.r_[np.full(N, nu), 0]
        sizes = ndx + nus + cnt
        base = np.r_[0, np.cumsum(sizes)[:-1]]
        self.ix, self.iu = base, base[:-1] + ndx
        # column indices of every δx_k and δu_k (split/merge run at every SQP iteration)
        self._xcols = self.ix[:, None] + np.arange(ndx)[None]
        self._ucols = self.iu[:, None] + np.arange(nu)[None]
        self.nz = int(sizes.sum())
        self.neq = (N + 1) * ndx
        return base + ndx + nus  # next free slack column of each knot

    def _inequalities(self, cons, cursor) -> None:
        """Every constraint's rows (knot by knot, constraint after constraint), its slack
        columns and kind; then the slack rows: ``−s ≤ 0`` for every slack, in the slack
        columns' order, and ``s ≤ β`` for the capped ones, constraint by constraint."""
        self.con_rows, self.supports = [], []
        self.con_slacks = []  # per constraint: its rows' slack columns (K, m), or None
        self.knots = [np.asarray(ks, dtype=np.int64) for _, ks, _ in cons]
        self.uses_input = [bool(c.uses_input) for c, _, _ in cons]
        row, scols, capped = 0, [], []
        for ci, (c, ks, d) in enumerate(cons):
            self.supports.append(np.asarray(d.support, dtype=int))
            mrows, K = d.nrows, len(ks)
            self.con_rows.append(row + np.arange(K * mrows).reshape(K, mrows))
            row += K * mrows
            kind = self._slack_kind(c)
            self.con_slacks.append(None)
            if kind:
                cols = cursor[ks][:, None] + np.arange(mrows)[None]
                self.con_slacks[ci] = cols
                cursor[ks] += mrows
                scols.append(cols.ravel())
                if kind == "cap":
                    capped.append(ci)
        self.nin = row
        self.slack_cols = np.concatenate(scols) if scols else np.zeros(0, dtype=int)
        row += self.slack_cols.size
        self._caps = []  # (constraint, its cap rows) of the capped slacks
        for ci in capped:
            self._caps.append((ci, row + np.arange(self.con_slacks[ci].size)))
            row += self.con_slacks[ci].size
        self.nineq = row

    # -- the CSC rendering (superr.qp.csc), made on first use --------------------------------
    @property
    def csc(self) -> CSCRendering:
        """The QP's CSC rendering (patterns and their fill), built the first time a backend
        asks for matrices: a structure whose QPs go stage-wise only never builds one."""
        if self._csc is None:
            self._csc = CSCRendering(self)
        return self._csc

    def fill(self, lin, dx0, backoffs, reg: float = 0.0):
        """Write values of the QP at linearisation ``lin`` with initial error ``dx0`` and
        back-offs (one (K_c, m_c) array per constraint) into its CSC rendering
        (:meth:`superr.qp.csc.CSCRendering.fill`). Returns ``(P, q, A, b, G, h)``."""
        self.rendered = None
        return self.csc.fill(lin, dx0, backoffs, reg)

    def split(self, z):
        """``(dxs (N+1, ndx), dus (N, nu))`` from a QP solution vector."""
        return z[self._xcols], z[self._ucols]

    def merge(self, dxs, dus):
        """QP vector ``z`` (nz,) from ``dxs`` (N+1, ndx) and ``dus`` (N, nu); slacks zero."""
        z = np.zeros(self.nz)
        z[self._xcols] = dxs
        z[self._ucols] = dus
        return z

    def slack(self, z):
        """Slack values (zero-length without ``soft``): how far state rows were relaxed."""
        return z[self.slack_cols]

    def step_parts(self, z):
        """``(dxs, dus, largest slack or 0)`` of a QP solution: :meth:`split` and
        :meth:`slack` in one gather (the SQP step reads all three)."""
        parts = getattr(self, "_parts", None)
        if parts is None:
            parts = self._parts = (np.concatenate([self._xcols.ravel(), self._ucols.ravel(),
                                                   self.slack_cols]).astype(np.int64),
                                   self._xcols.size, self._xcols.size + self._ucols.size)
        idx, a, b = parts
        v = z[idx]
        dxs, dus = v[:a].reshape(self._xcols.shape), v[a:b].reshape(self._ucols.shape)
        return dxs, dus, (float(_max(v[b:], axis=None, initial=0.0)) if b < v.size else 0.0)

    def constraint_duals(self, zdual):
        """Per-constraint dual arrays (K_c, m_c) from the inequality multipliers."""
        return [zdual[r] for r in self.con_rows]
