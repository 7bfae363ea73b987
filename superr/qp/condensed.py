"""The condensed rendering of the stage-wise QP, for dense solvers (DAQP).

The states are eliminated through the dynamics: from ``δx_0`` the recursion
``δx_{k+1} = F_{x,k} δx_k + F_{u,k} δu_k + c_k`` gives, stage by stage, ``δx_k = T_k + M_k v``
in the inputs and slacks ``v``, and the QP becomes

.. math::
    \\min_v \\tfrac12 v^T H v + f^T v \\ \\text{s.t.}\\ C v \\le h,

with ``H = Σ_k M_kᵀ H_{xx,k} M_k`` plus the input and slack blocks, ``f = Σ_k M_kᵀ (g_{x,k} +
H_{xx,k} T_k)`` plus their prices, and every inequality row of the QP (its rows, in the CSC
rendering's order) on ``T + M v``. No equality rows remain; the dynamics' multipliers come
back from stationarity in the states (:meth:`StageCondensing.recover`).

:class:`StageCondensing` renders a :class:`~superr.qp.stagewise.StageQP` so, from its
blocks; :class:`CscCondensing` makes the same QP (to rounding) from CSC matrices, for a QP
handed to a backend as matrices (``QPBackend.solve``). Both order ``v`` as the QP vector
does (``u_0``, the slacks of knot 0, ``u_1``, …) and keep the inequality rows' order, so
their multipliers are the QP's.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from .base import full_symmetric
from .stagewise import SLACK_HESSIAN


def _columns(st):
    """``(xs, free, fpos)``: the state columns of ``st``'s QP vector, the others (inputs and
    slacks, in the vector's order: the condensed variables ``v``) and each column's place
    in ``v`` (-1 for a state)."""
    xs = (st.ix[:, None] + np.arange(st.ndx)[None]).ravel()
    free = np.setdiff1d(np.arange(st.nz), xs)
    fpos = np.full(st.nz, -1, dtype=np.int64)
    fpos[free] = np.arange(free.size)
    return xs, free, fpos


def _symmetric(H):
    """The symmetric blocks whose upper triangles ``H`` (K, n, n) holds (what P reads)."""
    return np.triu(H) + np.swapaxes(np.triu(H, 1), 1, 2)


def _states(Fx, Fu, dx0, gaps):
    """``(M, T)``: every stage's state ``δx_k = T_k + M_k u`` in the inputs ``u = [δu_0, …,
    δu_{N−1}]``, by the dynamics recursion ``δx_{k+1} = F_{x,k} δx_k + F_{u,k} δu_k + c_k``
    from ``δx_0`` (``M_k`` reads the inputs before ``k`` only)."""
    N, nx, nu = Fu.shape[0], dx0.size, Fu.shape[2]
    M, T = np.zeros((N + 1, nx, N * nu)), np.empty((N + 1, nx))
    T[0] = dx0
    for k in range(N):
        M[k + 1][:, :k * nu] = Fx[k] @ M[k][:, :k * nu]
        M[k + 1][:, k * nu:(k + 1) * nu] = Fu[k]
        T[k + 1] = Fx[k] @ T[k] + gaps[k]
    return M, T


class StageCondensing:
    """The condensed QP ``min ½vᵀHv + fᵀv, Cv ≤ h`` of a
    :class:`~superr.qp.stagewise.StageQP`, over its inputs and slacks ``v`` (columns
    ``free`` of the QP vector, rows the QP's inequality rows in order): the states are
    ``δx_k = T_k + M_k u`` in the inputs ``u`` (``v[ucols]``) by the dynamics recursion from
    ``δx_0`` (``_states``); the slacks enter no state.

    Made from the stage blocks (:meth:`~superr.qp.stagewise.StageQP.blocks`); :meth:`of`
    gives None when a block has another shape than the layout's."""

    def __init__(self, staged, blocks):
        st, lay = staged.structure, staged.layout
        (Hxx, Huu, Fx, Fu, gx, gu, dx0, gaps), cons = blocks
        self.xs, self.free, fpos = _columns(st)
        self.nz, nf, nu = st.nz, self.free.size, st.nu
        self.ucols = uc = fpos[st.iu[:, None] + np.arange(nu)[None]].ravel()  # u's place in v
        self.M, self.T = M, T = _states(Fx, Fu, dx0, gaps)
        self.Fx, self.gx = Fx, gx
        self.Hs = Hs = _symmetric(Hxx)
        # Σ_k M_kᵀ H_xx,k M_k as a stack of small products: one (N nu × N nx) product is
        # large enough for threaded BLAS, which waits 10-20 ms for cores on a loaded machine
        Hc = np.matmul(np.swapaxes(M, 1, 2), Hs @ M).sum(axis=0)
        for k, Hu in enumerate(_symmetric(Huu)):
            Hc[k * nu:(k + 1) * nu, k * nu:(k + 1) * nu] += Hu
        H, f = np.zeros((nf, nf)), np.zeros(nf)
        H[np.ix_(uc, uc)] = 0.5 * (Hc + Hc.T)
        f[uc] = np.einsum("kia,ki->a", M, gx + np.einsum("kij,kj->ki", Hs, T)) + gu.ravel()
        sv = fpos[st.slack_cols]
        H[sv, sv] = SLACK_HESSIAN
        f[sv] = lay.penalty
        self.H, self.f = H, f
        self._rows(st, lay, cons, fpos)

    @classmethod
    def of(cls, staged):
        """The condensing of ``staged``, or None when its blocks are not the layout's."""
        blocks = staged.blocks()
        return None if blocks is None else cls(staged, blocks)

    def _rows(self, st, lay, cons, fpos):
        """``C``, ``h``: every constraint's rows on the states ``T + M u``, the inputs and
        its slack, then the slack rows ``−s ≤ 0`` and the caps ``s ≤ β``."""
        M, T, nf, nu = self.M, self.T, self.free.size, st.nu
        C, h = np.zeros((st.nineq, nf)), np.zeros(st.nineq)
        self._state_rows = []  # (rows, knots, support, Gx on it): for the multipliers
        for ci, (c, (Gx, Gu, g, beta)) in enumerate(zip(lay.cons, cons, strict=True)):
            rows, ks, sup = st.con_rows[ci], c.knots, c.support
            K, m = rows.shape
            a, r = np.arange(K)[:, None], np.arange(m)[None, :]
            bu, rhs = np.zeros((K, m, M.shape[2])), -g - beta  # the rows on u
            if sup.size:
                Gs = Gx[:, :, sup]
                bu += Gs @ M[ks][:, sup]
                rhs = rhs - np.einsum("arj,aj->ar", Gs, T[ks][:, sup])
                self._state_rows.append((rows, ks, sup, Gs))
            if c.uses_input:
                bu[a[..., None], r[..., None], (ks[:, None] * nu + np.arange(nu))[:, None]] += Gu
            blk = np.zeros((K, m, nf))
            blk[:, :, self.ucols] = bu
            if st.con_slacks[ci] is not None:
                blk[a, r, fpos[st.con_slacks[ci]]] = -1.0
            C[rows.ravel()], h[rows.ravel()] = blk.reshape(K * m, nf), rhs.ravel()
        ns = st.slack_cols.size
        C[st.nin + np.arange(ns), fpos[st.slack_cols]] = -1.0
        for ci, rows in st._caps:
            C[rows, fpos[st.con_slacks[ci].ravel()]] = 1.0
            h[rows] = cons[ci][3].ravel()
        self.C, self.h = C, h

    def recover(self, v, lam):
        """``(z, y)``: the QP vector of the condensed solution ``v`` and the dynamics'
        multipliers, from stationarity in the states, backwards: ``y_N = −r_N``,
        ``y_k = −r_k + F_{x,k}ᵀ y_{k+1}`` with ``r_k = H_xx δx_k + g_x + (Gᵀλ)_{δx_k}``."""
        dxs = self.T + self.M @ v[self.ucols]
        z = np.empty(self.nz)
        z[self.free], z[self.xs] = v, dxs.ravel()
        r = np.einsum("kij,kj->ki", self.Hs, dxs) + self.gx
        for rows, ks, sup, Gs in self._state_rows:
            np.add.at(r, (ks[:, None], sup[None, :]), np.einsum("ar,arj->aj", lam[rows], Gs))
        y = np.empty_like(r)
        y[-1] = -r[-1]
        for k in range(len(r) - 2, -1, -1):
            y[k] = self.Fx[k].T @ y[k + 1] - r[k]
        return z, y.ravel()


class CscCondensing:
    """:class:`StageCondensing`'s QP made from the CSC rendering ``(P, q, A, b, G, h)`` of
    ``structure`` (a QP handed to :meth:`superr.qp.daqp.DaqpBackend.solve`):
    ``z_x = t − M' z_f`` with ``M' = A_x⁻¹ A_f`` (the dynamics' block-bidiagonal ``A_x`` is
    always invertible)."""

    def __init__(self, structure, P, q, A, b, G, h):
        from scipy.sparse.linalg import splu

        xs, free, _ = _columns(structure)
        self.xs, self.free = xs, free
        self.nz, self.q = P.shape[0], q
        self.Pf = Pf = full_symmetric(P)
        self.lu = lu = splu(A[:, xs].tocsc())
        self.M = M = lu.solve(A[:, free].toarray())
        self.t = t = lu.solve(b)
        Px = Pf[xs]
        Pxx, Pxf, Pff = Px[:, xs], Px[:, free], Pf[free][:, free]
        # M is block lower-triangular (a third non-zero): sparse products, not BLAS (a dense
        # 120×252×120 product took 13-30 ms on a loaded machine, the sparse one 2 ms)
        Ms = sp.csc_matrix(M)
        H = (Ms.T @ (Pxx @ Ms)).toarray() + Pff.toarray()
        if Pxf.nnz:
            PxfM = (Pxf.T @ Ms).toarray()
            H -= PxfM + PxfM.T
        self.H = 0.5 * (H + H.T)
        self.f = q[free] + Pxf.T @ t - M.T @ (q[xs] + Pxx @ t)
        self.Gx = Gx = G[:, xs]
        self.C = G[:, free].toarray() - Gx @ M
        self.h = h - Gx @ t

    @classmethod
    def of(cls, structure, P, q, A, b, G, h):
        """The condensing, or None when the matrices are not ``structure``'s QP's."""
        if (structure is None or P.shape[0] != structure.nz
                or A.shape[0] != (structure.N + 1) * structure.ndx):
            return None
        return cls(structure, P, q, A, b, G, h)

    def recover(self, v, lam):
        """``(z, y)``: the QP vector and the equality multipliers (stationarity in the
        state columns, ``A_xᵀ y = −(P z + q + Gᵀλ)_x``)."""
        z = np.empty(self.nz)
        z[self.free], z[self.xs] = v, self.t - self.M @ v
        rhs = (self.Pf[self.xs] @ z) + self.q[self.xs] + self.Gx.T @ lam
        return z, -self.lu.solve(rhs, trans="T")
