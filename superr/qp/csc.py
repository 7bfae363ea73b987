"""The CSC rendering of the stage-wise QP, for sparse solvers (PIQP, OSQP, Clarabel, ProxQP,
every ``qpsolvers`` solver).

Variables ``z = [δx_0, δu_0, slacks of knot 0, δx_1, …, δx_N]`` (the columns a
:class:`~superr.qp.QPStructure` declared);

.. math::
    \\min_z \\tfrac12 z^T P z + q^T z \\ \\text{s.t.}\\ A z = b,\\ G z \\le h

with ``δx_0 = x̂_0 ⊖ x̄_0``, ``δx_{k+1} = F_x δx_k + F_u δu_k + gap_k`` and the tightened
constraint rows ``G_x δx_k + G_u δu_k − s ≤ −g_k − β_k`` in the declared order, then
``−s ≤ 0`` for every slack and ``s ≤ β`` for the capped ones. ``P`` holds its upper
triangle.

:class:`CSCRendering` builds the sparsity pattern once per structure, from its declaration,
the first time a backend asks for matrices (a structure whose QPs only ever go stage-wise,
``riccati``'s, never builds one); each :meth:`CSCRendering.fill` only writes values into
the CSC ``data`` arrays through precomputed permutations, so assembly costs a few array
copies. With the compiled kernels active (:mod:`superr.kernels`) the blocks are scattered
straight into ``data`` through maps composed once from the same permutations
(:meth:`CSCRendering._scatter_maps`); the NumPy path is the reference and both leave
identical matrices.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from ..kernels import as_c, fast
from .stagewise import SLACK_HESSIAN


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


class CSCRendering:
    """The fixed CSC patterns ``P``, ``A``, ``G`` of a :class:`~superr.qp.QPStructure`'s QP
    (each a ``_Pattern``: the matrix, its value permutation, its blocks' slices) and the
    vectors ``q``, ``b``, ``h`` that :meth:`fill` writes in place."""

    def __init__(self, structure):
        st = self.structure = structure
        self.N, self.ndx, self.nu = st.N, st.ndx, st.nu
        self._inequalities(st)
        self._hessian(st)
        self._dynamics(st)
        self.q = np.zeros(st.nz)
        self.q[st.slack_cols] = st.penalty
        self.b = np.zeros(st.neq)
        self.h = np.zeros(st.nineq)

    def _inequalities(self, st) -> None:
        """G: one block per constraint and knot on its state support (then its inputs), in
        the declared rows; then ``−1`` on every slack in its row, in its ``−s ≤ 0`` row, and
        ``+1`` in its cap row."""
        nu = self.nu
        G = _Pattern((st.nineq, st.nz))
        for ci, rows in enumerate(st.con_rows):
            ks, sup = st.knots[ci], st.supports[ci]
            if sup.size:
                G.add(("x", ci), np.repeat(rows[:, :, None], sup.size, 2),
                      st.ix[ks][:, None, None] + sup[None, None, :] + 0 * rows[:, :, None])
            if st.uses_input[ci]:
                G.add(("u", ci), np.repeat(rows[:, :, None], nu, 2),
                      st.iu[ks][:, None, None] + np.arange(nu)[None, None, :]
                      + 0 * rows[:, :, None])
        ns = st.slack_cols.size
        if ns:
            soft = [ci for ci, cols in enumerate(st.con_slacks) if cols is not None]
            G.add("slack", np.concatenate([st.con_rows[ci].ravel() for ci in soft]),
                  st.slack_cols)
            G.add("slack_pos", st.nin + np.arange(ns), st.slack_cols)
            if st._caps:
                G.add("slack_cap", np.concatenate([rows for _, rows in st._caps]),
                      np.concatenate([st.con_slacks[ci].ravel() for ci, _ in st._caps]))
        self.G = G.finish()
        if ns:
            self.G.values[self.G.slices["slack"]] = -1.0
            self.G.values[self.G.slices["slack_pos"]] = -1.0
            if "slack_cap" in self.G.slices:
                self.G.values[self.G.slices["slack_cap"]] = 1.0

    def _hessian(self, st) -> None:
        """P: upper triangles of Hxx_k (k=0..N), Huu_k (k=0..N-1), a tiny slack diagonal."""
        P = _Pattern((st.nz, st.nz))
        tx, tu = np.triu_indices(self.ndx), np.triu_indices(self.nu)
        self._tx, self._tu = tx, tu
        P.add("xx", st.ix[:, None] + tx[0][None], st.ix[:, None] + tx[1][None])
        P.add("uu", st.iu[:, None] + tu[0][None], st.iu[:, None] + tu[1][None])
        if st.slack_cols.size:
            P.add("ss", st.slack_cols, st.slack_cols)
        self.P = P.finish()
        if st.slack_cols.size:
            self.P.values[self.P.slices["ss"]] = SLACK_HESSIAN

    def _dynamics(self, st) -> None:
        """A: identity blocks, then -Fx, -Fu."""
        N, ndx, nu = self.N, self.ndx, self.nu
        A = _Pattern((st.neq, st.nz))
        eye_r = np.arange(N + 1)[:, None] * ndx + np.arange(ndx)[None]
        A.add("I", eye_r, st.ix[:, None] + np.arange(ndx)[None])
        r, c = zip(*[_block((k + 1) * ndx, st.ix[k], ndx, ndx) for k in range(N)], strict=True)
        A.add("Fx", np.stack(r), np.stack(c))
        r, c = zip(*[_block((k + 1) * ndx, st.iu[k], ndx, nu) for k in range(N)], strict=True)
        A.add("Fu", np.stack(r), np.stack(c))
        self.A = A.finish()
        self.A.values[self.A.slices["I"]] = 1.0

    # -- assembly ---------------------------------------------------------------------------
    def fill(self, lin, dx0, backoffs, reg: float = 0.0):
        """Write values of the QP at linearisation ``lin`` with initial error ``dx0`` and
        back-offs (one (K_c, m_c) array per constraint). Returns ``(P, q, A, b, G, h)``,
        this rendering's own matrices and vectors (written again at the next fill)."""
        nb = fast()
        if nb is not None and self._fits(lin, backoffs):
            return self._fill_compiled(nb, lin, dx0, backoffs, reg)
        st, P, A, G = self.structure, self.P, self.A, self.G
        Hxx = lin.Hxx
        if reg:
            Hxx = Hxx + reg * np.eye(self.ndx)
        P.values[P.slices["xx"]] = Hxx[:, self._tx[0], self._tx[1]].ravel()
        P.values[P.slices["uu"]] = lin.Huu[:, self._tu[0], self._tu[1]].ravel()
        A.values[A.slices["Fx"]] = -lin.Fx.ravel()
        A.values[A.slices["Fu"]] = -lin.Fu.ravel()
        q = self.q
        q[st.ix[:, None] + np.arange(self.ndx)] = lin.gx
        q[st.iu[:, None] + np.arange(self.nu)] = lin.gu
        self.b[: self.ndx] = dx0
        self.b[self.ndx:] = lin.gaps.ravel()
        for ci, (cv, beta) in enumerate(zip(lin.cons, backoffs, strict=False)):
            sl = G.slices.get(("x", ci))
            if sl is not None:
                G.values[sl] = cv.Gx[:, :, st.supports[ci]].ravel()
            sl = G.slices.get(("u", ci))
            if sl is not None:
                G.values[sl] = cv.Gu.ravel()
            self.h[st.con_rows[ci].ravel()] = (-cv.g - beta).ravel()
        for ci, rows in st._caps:
            self.h[rows] = backoffs[ci].ravel()
        return P.commit(), q, A.commit(), self.b, G.commit(), self.h

    def _scatter_maps(self):
        """Index maps of the compiled fill, made once: for each variable block the
        positions in its matrix's ``data`` and the (k, i, j) of the source entries."""
        st, P, A, G = self.structure, self.P, self.A, self.G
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
        for ci, rows in enumerate(st.con_rows):
            K, m = rows.shape
            if ("x", ci) in G.slices:
                k, i, j = src((K, m, st.supports[ci].size))
                maps["x", ci] = (G.data_index(("x", ci)), k, i,
                                 st.supports[ci].astype(np.int64)[j])
            if ("u", ci) in G.slices:
                maps["u", ci] = (G.data_index(("u", ci)), *src((K, m, self.nu)))
        shapes = {"xx": (N + 1, self.ndx, self.ndx), "uu": (N, self.nu, self.nu),
                  "Fx": (N, self.ndx, self.ndx), "Fu": (N, self.ndx, self.nu)}
        for ci, rows in enumerate(st.con_rows):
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
        maps["qx"] = (st.ix[:, None] + np.arange(self.ndx)).astype(np.int64)
        maps["qu"] = (st.iu[:, None] + np.arange(self.nu)).astype(np.int64)
        maps["h"] = [np.ascontiguousarray(r, dtype=np.int64) for r in st.con_rows]
        # per constraint, in order: its Gx map, Gu map (None: not in the pattern), rhs rows
        maps["cons"] = [(maps.get(("x", ci)), maps.get(("u", ci)), maps["h"][ci])
                        for ci in range(len(st.con_rows))]
        self._maps = maps
        return maps

    def _fits(self, lin, backoffs) -> bool:
        """Blocks of the shapes the pattern was built for (else NumPy runs, and raises)."""
        N, ndx, nu, con_rows = self.N, self.ndx, self.nu, self.structure.con_rows
        try:  # attribute reads, not np.shape: this runs at every SQP iteration
            if (lin.Hxx.shape != (N + 1, ndx, ndx) or lin.Huu.shape != (N, nu, nu)
                    or lin.Fx.shape != (N, ndx, ndx) or lin.Fu.shape != (N, ndx, nu)
                    or lin.gx.shape != (N + 1, ndx) or lin.gu.shape != (N, nu)
                    or len(lin.cons) != len(con_rows)
                    or len(backoffs) != len(con_rows)):
                return False
            for rows, cv, beta in zip(con_rows, lin.cons, backoffs, strict=False):
                K, m = rows.shape
                if cv.g.shape != (K, m) or beta.shape != (K, m) or cv.Gx.shape != (K, m, ndx):
                    return False
                if cv.Gu is not None and cv.Gu.shape != (K, m, nu):
                    return False
        except AttributeError:  # not arrays: the NumPy path converts or raises
            return False
        return True

    def _fill_compiled(self, nb, lin, dx0, backoffs, reg):
        """:meth:`fill` through :mod:`superr.kernels.qp_fill` scatters (same matrices)."""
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
        for ci, rows in self.structure._caps:
            h[rows] = backoffs[ci].ravel()
        return P, q, A, self.b, G, h
