"""The multiple-shooting QP of one SQP iteration: its declaration, and its CSC rendering with
a fixed sparsity pattern.

:class:`QPStructure` declares, once per problem, every knot's columns and every
constraint's rows and their kinds (hard, ℓ1-slacked, slack capped by the back-off): the
stage-wise form (:attr:`QPStructure.stages`, :mod:`superr.qp.stagewise`) and the CSC form
below are two views of that declaration.

Variables ``z = [δx_0, δu_0, δx_1, δu_1, …, δx_N]``;

.. math::
    \\min_z \\tfrac12 z^T P z + q^T z \\ \\text{s.t.}\\ A z = b,\\ G z \\le h

with ``δx_0 = x̂_0 ⊖ x̄_0``, ``δx_{k+1} = F_x δx_k + F_u δu_k + gap_k`` and the tightened
constraint rows ``G_x δx_k + G_u δu_k ≤ −g_k − β_k``. The pattern is built once per problem;
each solve only writes values into the CSC ``data`` arrays through precomputed
permutations, so assembly costs a few array copies. ``P`` holds its upper triangle.

With the compiled kernels active (:mod:`superr.kernels`), :meth:`QPStructure.fill` scatters
the blocks straight into the matrices' ``data`` through maps composed once from the same
permutations (:meth:`QPStructure._scatter_maps`); the NumPy path is the reference and both
leave identical matrices.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from ..kernels import as_c, fast
from .stagewise import SLACK_HESSIAN, StageLayout

_max = np.maximum.reduce


class _Pattern:
    """COO blocks collected in order, converted once to CSC with a value permutation."""

    def __init__(self, shape):
        self.shape = shape
        self.rows, self.cols, self.slices = [], [], {}
        self.n = 0

    def add(self, tag, rows, cols):
        rows, cols = np.asarray(rows).ravel(), np.asarray(cols).ravel()
        self.rows.append(rows)
        self.cols.append(cols)
        self.slices[tag] = slice(self.n, self.n + rows.size)
        self.n += rows.size

    def finish(self):
        r = np.concatenate(self.rows) if self.rows else np.zeros(0, int)
        c = np.concatenate(self.cols) if self.cols else np.zeros(0, int)
        self.perm = np.lexsort((r, c))
        indptr = np.zeros(self.shape[1] + 1, dtype=np.int64)
        np.add.at(indptr, c + 1, 1)
        self.matrix = sp.csc_matrix(
            (np.zeros(r.size), r[self.perm].astype(np.int32), np.cumsum(indptr).astype(np.int32)),
            shape=self.shape)
        self.values = np.zeros(r.size)
        return self

    def commit(self):
        self.matrix.data[:] = self.values[self.perm]
        return self.matrix

    def data_index(self, tag) -> np.ndarray:
        """Positions in ``matrix.data`` of the values of block ``tag``, in ``add`` order."""
        inv = getattr(self, "_inv", None)
        if inv is None:
            inv = self._inv = np.empty(self.perm.size, dtype=np.int64)
            inv[self.perm] = np.arange(self.perm.size)
        return inv[self.slices[tag]]


def _block(r0, c0, nr, nc):
    rr, cc = np.meshgrid(np.arange(nr), np.arange(nc), indexing="ij")
    return r0 + rr, c0 + cc


class QPStructure:
    """Index bookkeeping and in-place assembly for a :class:`~superr.ShootingProblem`.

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
        cursor = self._layout(cons)
        rows = self._inequalities(cons, cursor)
        self._hessian()
        self._dynamics()
        self.q = np.zeros(self.nz)
        self.q[self.slack_cols] = penalty
        self.b = np.zeros(self.neq)
        self.h = np.zeros(rows)
        self.stages = StageLayout(self)  # the same QP, by stage (superr.qp.stagewise)
        self.rendered = None  # the StageQP the matrices hold (StageQP.matrices)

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

    def _inequalities(self, cons, cursor) -> int:
        """G: one block per constraint and knot on its state support, then the slack rows.
        Returns the number of inequality rows."""
        nu = self.nu
        self.con_rows, self.supports = [], []
        self.con_slacks = []  # per constraint: its rows' slack columns (K, m), or None
        self.knots = [np.asarray(ks, dtype=np.int64) for _, ks, _ in cons]
        self.uses_input = [bool(c.uses_input) for c, _, _ in cons]
        G = _Pattern((0, self.nz))
        row = 0
        srows, scols, caps = [], [], []
        for ci, (c, ks, d) in enumerate(cons):
            sup = np.asarray(d.support, dtype=int)
            self.supports.append(sup)
            mrows, K = d.nrows, len(ks)
            rows = row + np.arange(K * mrows).reshape(K, mrows)
            self.con_rows.append(rows)
            if sup.size:
                G.add(("x", ci), np.repeat(rows[:, :, None], sup.size, 2),
                      self.ix[ks][:, None, None] + sup[None, None, :] + 0 * rows[:, :, None])
            if c.uses_input:
                G.add(("u", ci), np.repeat(rows[:, :, None], nu, 2),
                      self.iu[ks][:, None, None] + np.arange(nu)[None, None, :]
                      + 0 * rows[:, :, None])
            row += K * mrows
            kind = self._slack_kind(c)
            self.con_slacks.append(None)
            if kind:
                cols = cursor[ks][:, None] + np.arange(mrows)[None]
                self.con_slacks[ci] = cols
                cursor[ks] += mrows
                srows.append(rows.ravel())
                scols.append(cols.ravel())
                if kind == "cap":
                    caps.append((ci, cols.ravel()))
        self.nin = row
        self.slack_cols = np.concatenate(scols) if scols else np.zeros(0, dtype=int)
        row = self._slack_rows(G, row, srows, caps)
        G.shape = (row, self.nz)
        self.G = G.finish()
        if "slack" in self.G.slices:
            self.G.values[self.G.slices["slack"]] = -1.0
            self.G.values[self.G.slices["slack_pos"]] = -1.0
            if "slack_cap" in self.G.slices:
                self.G.values[self.G.slices["slack_cap"]] = 1.0
        return row

    def _slack_rows(self, G, row, srows, caps) -> int:
        """``G z − s ≤ h``, then ``−s ≤ 0``, then ``s ≤ β`` (inputs); returns the row count."""
        self._caps = []
        if not (self.soft and self.slack_cols.size):
            return row
        ns = self.slack_cols.size
        G.add("slack", np.concatenate(srows), self.slack_cols)
        G.add("slack_pos", row + np.arange(ns), self.slack_cols)
        row += ns
        if caps:
            ccols = np.concatenate([c for _, c in caps])
            G.add("slack_cap", row + np.arange(ccols.size), ccols)
            for ci, c in caps:
                self._caps.append((ci, row + np.arange(c.size)))
                row += c.size
        return row

    def _hessian(self) -> None:
        """P: upper triangles of Hxx_k (k=0..N), Huu_k (k=0..N-1), a tiny slack diagonal."""
        ndx, nu = self.ndx, self.nu
        P = _Pattern((self.nz, self.nz))
        tx, tu = np.triu_indices(ndx), np.triu_indices(nu)
        self._tx, self._tu = tx, tu
        P.add("xx", self.ix[:, None] + tx[0][None], self.ix[:, None] + tx[1][None])
        P.add("uu", self.iu[:, None] + tu[0][None], self.iu[:, None] + tu[1][None])
        if self.slack_cols.size:
            P.add("ss", self.slack_cols, self.slack_cols)
        self.P = P.finish()
        if self.slack_cols.size:
            self.P.values[self.P.slices["ss"]] = SLACK_HESSIAN

    def _dynamics(self) -> None:
        """A: identity blocks, then -Fx, -Fu."""
        N, ndx, nu = self.N, self.ndx, self.nu
        A = _Pattern((self.neq, self.nz))
        eye_r = np.arange(N + 1)[:, None] * ndx + np.arange(ndx)[None]
        A.add("I", eye_r, self.ix[:, None] + np.arange(ndx)[None])
        r, c = zip(*[_block((k + 1) * ndx, self.ix[k], ndx, ndx) for k in range(N)], strict=True)
        A.add("Fx", np.stack(r), np.stack(c))
        r, c = zip(*[_block((k + 1) * ndx, self.iu[k], ndx, nu) for k in range(N)], strict=True)
        A.add("Fu", np.stack(r), np.stack(c))
        self.A = A.finish()
        self.A.values[self.A.slices["I"]] = 1.0

    # -- assembly ---------------------------------------------------------------------------
    def fill(self, lin, dx0, backoffs, reg: float = 0.0):
        """Write values of the QP at linearisation ``lin`` with initial error ``dx0`` and
        back-offs (one (K_c, m_c) array per constraint). Returns ``(P, q, A, b, G, h)``."""
        self.rendered = None
        nb = fast()
        if nb is not None and self._fits(lin, backoffs):
            return self._fill_compiled(nb, lin, dx0, backoffs, reg)
        P, A, G = self.P, self.A, self.G
        Hxx = lin.Hxx
        if reg:
            Hxx = Hxx + reg * np.eye(self.ndx)
        P.values[P.slices["xx"]] = Hxx[:, self._tx[0], self._tx[1]].ravel()
        P.values[P.slices["uu"]] = lin.Huu[:, self._tu[0], self._tu[1]].ravel()
        A.values[A.slices["Fx"]] = -lin.Fx.ravel()
        A.values[A.slices["Fu"]] = -lin.Fu.ravel()
        q = self.q
        q[self.ix[:, None] + np.arange(self.ndx)] = lin.gx
        q[self.iu[:, None] + np.arange(self.nu)] = lin.gu
        self.b[: self.ndx] = dx0
        self.b[self.ndx:] = lin.gaps.ravel()
        for ci, (cv, beta) in enumerate(zip(lin.cons, backoffs, strict=False)):
            sl = G.slices.get(("x", ci))
            if sl is not None:
                G.values[sl] = cv.Gx[:, :, self.supports[ci]].ravel()
            sl = G.slices.get(("u", ci))
            if sl is not None:
                G.values[sl] = cv.Gu.ravel()
            self.h[self.con_rows[ci].ravel()] = (-cv.g - beta).ravel()
        for ci, rows in self._caps:
            self.h[rows] = backoffs[ci].ravel()
        return P.commit(), q, A.commit(), self.b, G.commit(), self.h

    def _scatter_maps(self):
        """Index maps of the compiled fill, made once: for each variable block the
        positions in its matrix's ``data`` and the (k, i, j) of the source entries."""
        P, A, G = self.P, self.A, self.G
        for M in (P, A, G):  # the constant entries (identities, slack signs), once
            M.commit()
        maps = {}

        def src(shape):  # every (k, i, j) of a (K, a, b) block, C order
            return [np.ascontiguousarray(a.ravel(), dtype=np.int64)
                    for a in np.indices(shape)]

        tx, tu, N = self._tx, self._tu, self.N
        kx = np.repeat(np.arange(N + 1), len(tx[0]))
        maps["xx"] = (P.data_index("xx"), kx, np.tile(tx[0], N + 1), np.tile(tx[1], N + 1))
        ku = np.repeat(np.arange(N), len(tu[0]))
        maps["uu"] = (P.data_index("uu"), ku, np.tile(tu[0], N), np.tile(tu[1], N))
        maps["Fx"] = (A.data_index("Fx"), *src((N, self.ndx, self.ndx)))
        maps["Fu"] = (A.data_index("Fu"), *src((N, self.ndx, self.nu)))
        for ci, rows in enumerate(self.con_rows):
            K, m = rows.shape
            if ("x", ci) in G.slices:
                k, i, j = src((K, m, self.supports[ci].size))
                maps["x", ci] = (G.data_index(("x", ci)), k, i,
                                 self.supports[ci].astype(np.int64)[j])
            if ("u", ci) in G.slices:
                maps["u", ci] = (G.data_index(("u", ci)), *src((K, m, self.nu)))
        shapes = {"xx": (N + 1, self.ndx, self.ndx), "uu": (N, self.nu, self.nu),
                  "Fx": (N, self.ndx, self.ndx), "Fu": (N, self.ndx, self.nu)}
        for ci, rows in enumerate(self.con_rows):
            shapes["x", ci] = rows.shape + (self.ndx,)
            shapes["u", ci] = rows.shape + (self.nu,)
        for key, (d, k, i, j) in list(maps.items()):  # (2, n): data position, raveled source
            flat = np.ravel_multi_index((k, i, j), shapes[key])
            maps[key] = np.ascontiguousarray(np.stack([d, flat]), dtype=np.int64)
        # the constant entries (identities, slack signs): rewritten at every fill, as the
        # reference does, so nothing a backend might do to the matrices can stick
        maps["const"] = []
        for M, keys in ((P, ("xx", "uu")), (A, ("Fx", "Fu")), (G, ("x", "u"))):
            var = np.zeros(M.matrix.data.size, dtype=bool)
            for key, v in maps.items():
                if key in keys or (isinstance(key, tuple) and key[0] in keys):
                    var[v[0]] = True
            idx = np.flatnonzero(~var).astype(np.int64)
            maps["const"].append((M.matrix, idx, M.matrix.data[idx].copy()))
        maps["consts"] = tuple(a for _, idx, vals in maps["const"] for a in (idx, vals))
        maps["qx"] = (self.ix[:, None] + np.arange(self.ndx)).astype(np.int64)
        maps["qu"] = (self.iu[:, None] + np.arange(self.nu)).astype(np.int64)
        maps["h"] = [np.ascontiguousarray(r, dtype=np.int64) for r in self.con_rows]
        # per constraint, in order: its Gx map, Gu map (None: not in the pattern), rhs rows
        maps["cons"] = [(maps.get(("x", ci)), maps.get(("u", ci)), maps["h"][ci])
                        for ci in range(len(self.con_rows))]
        self._maps = maps
        return maps

    def _fits(self, lin, backoffs) -> bool:
        """Blocks of the shapes the pattern was built for (else NumPy runs, and raises)."""
        N, ndx, nu = self.N, self.ndx, self.nu
        try:  # attribute reads, not np.shape: this runs at every SQP iteration
            if (lin.Hxx.shape != (N + 1, ndx, ndx) or lin.Huu.shape != (N, nu, nu)
                    or lin.Fx.shape != (N, ndx, ndx) or lin.Fu.shape != (N, ndx, nu)
                    or lin.gx.shape != (N + 1, ndx) or lin.gu.shape != (N, nu)
                    or len(lin.cons) != len(self.con_rows)
                    or len(backoffs) != len(self.con_rows)):
                return False
            for rows, cv, beta in zip(self.con_rows, lin.cons, backoffs, strict=False):
                K, m = rows.shape
                if cv.g.shape != (K, m) or beta.shape != (K, m) or cv.Gx.shape != (K, m, ndx):
                    return False
                if cv.Gu is not None and cv.Gu.shape != (K, m, nu):
                    return False
        except AttributeError:  # not arrays: the NumPy path converts or raises
            return False
        return True

    def _fill_compiled(self, nb, lin, dx0, backoffs, reg):
        """:meth:`fill` through :mod:`superr.kernels.linalg` scatters (same matrices)."""
        maps = getattr(self, "_maps", None) or self._scatter_maps()
        P, A, G = self.P.matrix, self.A.matrix, self.G.matrix
        Hxx = lin.Hxx
        if reg:
            Hxx = Hxx + reg * np.eye(self.ndx)
        q = self.q
        nb.fill_stages(P.data, A.data, G.data, q, self.b, maps["consts"], maps["xx"], as_c(Hxx),
                       maps["uu"], as_c(lin.Huu), maps["Fx"], as_c(lin.Fx), maps["Fu"],
                       as_c(lin.Fu), maps["qx"], as_c(lin.gx), maps["qu"], as_c(lin.gu),
                       as_c(dx0), as_c(lin.gaps))
        h, Gd = self.h, G.data
        for (mx, mu, rows), cv, beta in zip(maps["cons"], lin.cons, backoffs, strict=False):
            if mx is not None:
                nb.scatter_flat(Gd, mx, as_c(cv.Gx).reshape(-1), 1.0)
            if mu is not None:
                nb.scatter_flat(Gd, mu, as_c(cv.Gu).reshape(-1), 1.0)
            nb.scatter_rhs(h, rows, as_c(cv.g), as_c(beta))
        for ci, rows in self._caps:
            h[rows] = backoffs[ci].ravel()
        return P, q, A, self.b, G, h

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
