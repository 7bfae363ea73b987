"""The stage-wise QP: per knot the cost, dynamics and constraint blocks, declared.

Stage ``k`` holds ``w_k = [δx_k, δu_k, the slacks of its rows]`` (HPIPM's ``d_ocp_qp``):

.. math::
    \\min \\sum_k \\tfrac12 w_k^T H_k w_k + g_k^T w_k \\ \\text{s.t.}\\
    δx_0 = x̂_0 ⊖ x̄_0,\\ δx_{k+1} = F_{x,k} δx_k + F_{u,k} δu_k + c_k,\\
    G_{x,k} δx_k + G_{u,k} δu_k - s_k \\le -g_k - β_k

with ``H_k = diag(H_xx, H_uu, 1e-8 I)``, ``g_k = [g_x, g_u, penalty]``. What each row is — a
general row on its state support and the inputs, with or without an ℓ1 slack ``s ≥ 0``, a
slack capped by the row's back-off (``0 ≤ s ≤ β``) — is *declared* by the
:class:`~superr.qp.QPStructure` that builds the QP (:class:`StageRows`, one per
constraint), never read off a sparsity pattern. :class:`StageLayout` places every row and
column in its stage; :class:`StageQP` is one SQP iteration's QP: the linearisation's own
blocks, the initial error and the back-offs, the one thing the solver hands every backend:
``riccati`` copies it straight into its interior point's stage arrays; sparse backends read
its CSC rendering (:meth:`StageQP.matrices`, :class:`superr.qp.csc.CSCRendering`, made on
first use); DAQP its condensed one (:class:`superr.qp.condensed.StageCondensing`).

The stage numbering is the structure's declaration, which the CSC rendering follows too:
stage ``k``'s columns are the QP vector's ``ix[k] … ix[k+1]`` in order, and the rows of a
stage are the QP's inequality rows that lie in it, in the declared order (so both forms
give the same answer, to the bit).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ..kernels import _F8

#: the Hessian of a slack column (a tiny diagonal keeps the QP strictly convex)
SLACK_HESSIAN = 1e-8

_NONE = np.zeros((0, 0), dtype=np.int64)  # the floor / cap rows of a hard constraint
_EMPTY = np.zeros((0, 0, 0))  # the Gx / Gu block of a constraint that reads none


class StageRows(NamedTuple):
    """One constraint's rows, as the stages hold them (declared by the structure).

    ``kind`` is ``"hard"``, ``"soft"`` (an ℓ1 slack ``s ≥ 0`` per row) or ``"capped"``
    (``0 ≤ s ≤ β``). Row ``r`` of the constraint at ``knots[a]`` is stage row
    ``rows[a, r]`` of that knot; its entries are ``Gx`` on ``support`` (ascending), then
    ``Gu`` (``uses_input``), then ``−1`` on its slack; ``floor`` / ``cap`` are the stage rows
    of ``−s ≤ 0`` / ``s ≤ β`` (empty for a hard constraint / one without a cap)."""

    knots: np.ndarray     # (K,) int64
    support: np.ndarray   # (ns,) int64, ascending: the state columns Gx is read on
    uses_input: bool
    rows: np.ndarray      # (K, m) int64
    kind: str
    floor: np.ndarray     # (K, m) int64, or (0, 0)
    cap: np.ndarray       # (K, m) int64, or (0, 0)


def _i8(a) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=np.int64)


class StageLayout:
    """Where every column and row of a structure's QP sits in its stage (made once per
    structure, from what it declared).

    ``nw``: the stages' common width (``δx``, ``δu``, slacks; narrower stages padded);
    ``col`` / ``row``: the flat stage position (``k·nw + j``, ``k·rmax + r``) of each QP
    column and inequality row; ``nr``, ``Dn``, ``Dc``: each stage's row count, each row's
    entry count and local columns; ``cons``: one :class:`StageRows` per constraint;
    ``slack_at`` (2, n_s): the (stage, local column) of each slack, ``penalty`` its price.
    """

    def __init__(self, st):
        N1, nx, nu, nz = st.N + 1, st.ndx, st.nu, st.nz
        self.N1, self.nx, self.nu = N1, nx, nu
        starts = np.r_[st.ix, nz]
        stage = np.repeat(np.arange(N1), np.diff(starts))
        local = np.arange(nz) - starts[stage]
        self.width = np.diff(starts)
        self.nw = nw = nx + int(max(self.width.max() - nx, 0))
        self.col = _i8(stage * nw + local)
        self.nab = min(nx + nu, nw)  # the columns [F_x F_u] fill
        rstage, floors, caps = self._row_stages(st)
        order = np.argsort(rstage, kind="stable")
        m = rstage.size
        self.nr = _i8(np.bincount(rstage, minlength=N1))
        lrow = np.empty(m, dtype=np.int64)
        lrow[order] = np.arange(m) - np.r_[0, np.cumsum(self.nr)[:-1]][rstage[order]]
        self.rmax = rmax = max(int(self.nr.max()) if m else 0, 1)
        self.row = _i8(rstage * rmax + lrow)
        self.cons = []
        for ci, ks in enumerate(st.knots):
            sup = np.asarray(st.supports[ci], dtype=np.int64)
            if np.unique(sup).size != sup.size:
                raise ValueError(f"constraint {ci}'s support repeats a column")
            self.cons.append(StageRows(
                _i8(ks), _i8(np.sort(sup)), bool(st.uses_input[ci]),
                _i8(lrow[st.con_rows[ci]]), ("hard" if ci not in floors else
                                             "capped" if ci in caps else "soft"),
                _i8(lrow[floors[ci]]) if ci in floors else _NONE,
                _i8(lrow[caps[ci]]) if ci in caps else _NONE))
        self._entries(st, starts, stage, local, rstage, lrow)

    @staticmethod
    def _row_stages(st):
        """The stage of every inequality row (its knot's), and per soft constraint the QP
        rows of its ``−s ≤ 0`` and ``s ≤ β`` rows, each shaped as its rows."""
        rstage = np.empty(st.nineq, dtype=np.int64)
        floors, caps = {}, {}
        row = st.nin
        for ci, rows in enumerate(st.con_rows):
            rstage[rows] = st.knots[ci][:, None]
            cols = st.con_slacks[ci]
            if cols is not None:  # (the slack rows follow every constraint's, in this order)
                floors[ci] = row + np.arange(cols.size).reshape(cols.shape)
                rstage[floors[ci]] = st.knots[ci][:, None]
                row += cols.size
        for ci, rows in st._caps:
            caps[ci] = rows.reshape(st.con_rows[ci].shape)
            rstage[caps[ci]] = st.knots[ci][:, None]
        return rstage, floors, caps

    def _entries(self, st, starts, stage, local, rstage, lrow):
        """``Dn``, ``Dc`` (every row's entries in column order) and the slacks' places."""
        nx, nu, N1, rmax = self.nx, self.nu, self.N1, self.rmax
        ents = {}  # flat stage row -> its local columns
        for c, cols in zip(self.cons, st.con_slacks, strict=True):
            for a, k in enumerate(c.knots):
                for r in range(c.rows.shape[1]):
                    e = list(c.support) + (list(range(nx, nx + nu)) if c.uses_input else [])
                    if cols is not None:
                        s = int(cols[a, r] - starts[k])
                        e.append(s)
                        ents[k * rmax + c.floor[a, r]] = [s]
                        if c.cap.size:
                            ents[k * rmax + c.cap[a, r]] = [s]
                    ents[k * rmax + c.rows[a, r]] = e
        cmax = max([len(e) for e in ents.values()] + [1])
        self.Dn = np.zeros((N1, rmax), dtype=np.int64)
        self.Dc = np.zeros((N1, rmax, cmax), dtype=np.int64)
        for f, e in ents.items():
            self.Dn.reshape(-1)[f] = len(e)
            self.Dc.reshape(-1, cmax)[f, :len(e)] = e
        sc = np.asarray(st.slack_cols, dtype=np.int64)
        self.slack_at = _i8(np.stack([stage[sc], local[sc]]))
        self.penalty = np.full(sc.size, st.penalty, dtype=np.float64)
        # the shape of every block a StageQP reads, in StageQP.blocks' order
        N = N1 - 1
        self.shapes = [(N1, nx, nx), (N, nu, nu), (N, nx, nx), (N, nx, nu), (N1, nx), (N, nu),
                       (nx,), (N, nx)]
        for c in self.cons:
            m = c.rows.shape
            self.shapes += [m + (nx,) if c.support.size else (0, 0, 0),
                            m + (nu,) if c.uses_input else (0, 0, 0), m, m]
        # Hessian coupling by (stage, local column): the full blocks H_xx, H_uu
        self.coupled = np.zeros((N1, self.nw), dtype=bool)
        self.coupled[:, :nx] = nx > 1
        self.coupled[:-1, nx:nx + nu] = nu > 1


class StageQP:
    """One SQP iteration's QP in stage form: the blocks of the linearisation ``lin``
    (``Hxx``, ``Huu``, ``gx``, ``gu``, ``Fx``, ``Fu``, the gaps ``c_k``, each constraint's
    ``Gx``, ``Gu``, ``g``), the initial error ``dx0`` and the back-offs, on the layout its
    ``structure`` declared (:attr:`layout`). Read, never copied: the arrays are the
    linearisation's. Every backend takes it (:meth:`~superr.qp.QPBackend.solve_staged`);
    :meth:`matrices` renders its CSC form for those that read that."""

    __slots__ = ("structure", "lin", "dx0", "backoffs", "_mats")

    def __init__(self, structure, lin, dx0, backoffs):
        self.structure, self.lin, self.dx0, self.backoffs = structure, lin, dx0, backoffs
        self._mats = None

    @property
    def layout(self) -> StageLayout:
        """Where the stages hold every row and column (the structure's)."""
        return self.structure.stages

    def matrices(self):
        """``(P, q, A, b, G, h)``: the CSC rendering (:meth:`superr.qp.QPStructure.fill`,
        into the arrays of the structure's :class:`~superr.qp.csc.CSCRendering`, built on
        the first call), made again only when the structure rendered another QP since."""
        st = self.structure
        if self._mats is None or st.rendered is not self:
            self._mats = st.fill(self.lin, self.dx0, self.backoffs)
            st.rendered = self
        return self._mats

    def blocks(self):
        """``((Hxx, Huu, Fx, Fu, gx, gu, dx0, gaps), cons)``, ``cons`` one ``(Gx, Gu, g, β)``
        per constraint (``Gx`` empty on an empty support, ``Gu`` without inputs), each a
        float64 C array of the layout's shape (converted only where it is not one), or None
        when a block has another shape (the CSC rendering then says what is wrong)."""
        lay, lin = self.structure.stages, self.lin
        cons, betas = lin.cons, self.backoffs
        if len(cons) != len(lay.cons) or len(betas) != len(lay.cons):
            return None
        try:
            out = (lin.Hxx, lin.Huu, lin.Fx, lin.Fu, lin.gx, lin.gu, self.dx0, lin.gaps)
            rows = [(cv.Gx if c.support.size else _EMPTY, cv.Gu if c.uses_input else _EMPTY,
                     cv.g, beta) for c, cv, beta in zip(lay.cons, cons, betas, strict=True)]
        except AttributeError:
            return None
        shapes = iter(lay.shapes)
        for a in (*out, *(a for r in rows for a in r)):
            if not (type(a) is np.ndarray and a.shape == next(shapes) and a.dtype is _F8
                    and a.flags.c_contiguous):
                return self._converted(out, rows)
        return out, rows

    def _converted(self, out, rows):
        """:meth:`blocks` where some block is not a float64 C array of its shape."""
        shapes = iter(self.structure.stages.shapes)
        try:
            out = tuple(_plain(a, next(shapes)) for a in out)
            rows = [tuple(_plain(a, next(shapes)) for a in r) for r in rows]
        except (TypeError, ValueError):  # not arrays of numbers
            return None
        if any(a is None for a in out) or any(a is None for r in rows for a in r):
            return None
        return out, rows


def _plain(a, shape):
    """``a`` as a float64 C array (itself when it is one) if it has ``shape``, else None."""
    if not (type(a) is np.ndarray and a.dtype is _F8 and a.flags.c_contiguous):
        a = np.ascontiguousarray(a, dtype=np.float64)
    return a if a.shape == shape else None
