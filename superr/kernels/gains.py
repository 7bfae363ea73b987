"""The compiled twin of :mod:`superr.gains`: the backward Riccati recursion with active
input rows (:func:`compute_gains`) and the multipliers' peaks (:func:`dual_peaks`).

Blocks of up to 16 columns (``ndx + nu ≤ 16``) run in the padded rows of
:mod:`superr.kernels._dense`, larger ones through BLAS; the KKT system of an active knot is
solved by LU, or by the reference's least squares when it is (nearly) singular.
"""

from __future__ import annotations

import math

import numpy as np

from ._dense import _RW, _dot, _lu_solve, _rows16, _transpose
from ._jit import jit


@jit
def compute_gains(Fx, Fu, Hxx, Huu, reg, ptr, Cx, Cu, K):
    """Backward Riccati recursion (superr.gains.compute_gains) into K (N, nu, ndx).

    Knot k keeps active input rows ``Cx[ptr[k]:ptr[k+1]]``, ``Cu[...]`` (none if equal).
    Arrays C-contiguous; blocks of up to 16 columns (``ndx + nu ≤ 16``) in padded rows
    (:func:`_riccati16`), larger ones through BLAS (:func:`_riccati_blas`).
    """
    if Fu.shape[1] + Fu.shape[2] <= _RW:
        _riccati16(Fx, Fu, Hxx, Huu, reg, ptr, Cx, Cu, K)
    else:
        _riccati_blas(Fx, Fu, Hxx, Huu, reg, ptr, Cx, Cu, K)


# compute_gains' scratch (16-wide rows): V, [A B], V [A B], Q = [A B]ᵀ V [A B], the gain's
# right-hand side / gain (with the multipliers below it on an active knot), Quu's LU, a zero
# row; an active knot's KKT matrix and its LU over V [A B] (used by then), Qux + Quu K over
# Quu's LU (unused there; finite, as _rows16 needs of the rows below nu)
_QV, _QAB, _QVAB, _QQ, _QX, _QLU, _QZ, _QEND = 0, 256, 512, 768, 1024, 1280, 1536, 1552
_QK, _QG = _QVAB, _QLU


@jit(inline=True)
def _lu16(w, lu, x, n, floor) -> bool:
    """``X = A⁻¹ X`` in place for ``A`` (n, n) at ``w[lu]`` and ``X`` (n, 16) at ``w[x]``
    (rows 16 apart, ``A`` overwritten by its LU): :func:`_lu_solve`'s pivoting and operations
    in its order, the right-hand sides 16 wide. With ``floor ≥ 0`` it gives up (False, ``X``
    unfinished) on a pivot not above ``floor``, as :func:`_lu_solve` with its ``rtol``
    (``floor`` = rtol × the largest entry of ``A``); with ``floor < 0`` it never does."""
    for c in range(n):
        p, best = c, abs(w[lu + 16 * c + c])
        for i in range(c + 1, n):
            if abs(w[lu + 16 * i + c]) > best:
                p, best = i, abs(w[lu + 16 * i + c])
        if floor >= 0.0 and not best > floor:
            return False
        if p != c:
            for j in range(n):
                t = w[lu + 16 * c + j]
                w[lu + 16 * c + j] = w[lu + 16 * p + j]
                w[lu + 16 * p + j] = t
            for j in range(16):
                t = w[x + 16 * c + j]
                w[x + 16 * c + j] = w[x + 16 * p + j]
                w[x + 16 * p + j] = t
        d = w[lu + 16 * c + c]
        for i in range(c + 1, n):
            w[lu + 16 * i + c] /= d
            f = w[lu + 16 * i + c]
            if f != 0.0:
                for j in range(c + 1, n):
                    w[lu + 16 * i + j] -= f * w[lu + 16 * c + j]
                for j in range(16):
                    w[x + 16 * i + j] -= f * w[x + 16 * c + j]
    for c in range(n - 1, -1, -1):
        d = w[lu + 16 * c + c]
        for q in range(c + 1, n):
            f = w[lu + 16 * c + q]
            for j in range(16):
                w[x + 16 * c + j] -= f * w[x + 16 * q + j]
        for j in range(16):
            w[x + 16 * c + j] /= d
    return True


@jit
def _active16(w, n, nu, lo, a, Cx, Cu):
    """An active knot of :func:`_riccati16` (``nu + a ≤ 16``), in its scratch: ``Q`` at
    ``_QQ`` with ``Quu`` (``Huu`` and ``reg`` added) in its lower-right block. The KKT system
    ``[[Quu, Cuᵀ], [Cu, 0]] [K; M] = −[Qux; Cx]`` by :func:`_lu16` (rtol 1e-9, the
    pivoting of :func:`_lu_solve`), else the least-squares answer (a rank-deficient set);
    ``K`` to ``_QX`` (rows below ``nu`` zeroed after), ``V = Qxx + Quxᵀ K + Kᵀ (Qux + Quu K)``
    to ``_QV``."""
    m = nu + a
    qu = _QQ + 16 * n  # Qux's rows, Quu at column n
    floor = 0.0  # the largest |entry|, in _lu_solve's order (its zeros left out: the same max)
    for r in range(m):
        o = _QK + 16 * r
        x = _QX + 16 * r
        if r < nu:
            for c in range(nu):
                v = w[qu + 16 * r + n + c]
                w[o + c] = v
                floor = max(floor, abs(v))
            for c in range(a):
                v = Cu[lo + c, r]
                w[o + nu + c] = v
                floor = max(floor, abs(v))
            for j in range(16):
                w[x + j] = -w[qu + 16 * r + j] if j < n else 0.0
        else:
            for c in range(nu):
                v = Cu[lo + r - nu, c]
                w[o + c] = v
                floor = max(floor, abs(v))
            for c in range(a):
                w[o + nu + c] = 0.0
            for j in range(16):
                w[x + j] = -Cx[lo + r - nu, j] if j < n else 0.0
    if not _lu16(w, _QK, _QX, m, floor * 1e-9):
        KKT = np.zeros((m, m))  # rare: the reference's least squares (it allocates)
        rhs = np.empty((m, n))
        for r in range(m):
            for c in range(m):
                KKT[r, c] = (w[qu + 16 * r + n + c] if c < nu else Cu[lo + c - nu, r]) \
                    if r < nu else (Cu[lo + r - nu, c] if c < nu else 0.0)
            for j in range(n):
                rhs[r, j] = -w[qu + 16 * r + j] if r < nu else -Cx[lo + r - nu, j]
        sol = np.linalg.lstsq(KKT, rhs, 2.220446049250313e-16 * m)[0]
        for r in range(nu):
            for j in range(n):
                w[_QX + 16 * r + j] = sol[r, j]
            for j in range(n, 16):
                w[_QX + 16 * r + j] = 0.0
    for r in range(nu, m):  # the multipliers: _rows16 reads K's rows below nu (times 0)
        for j in range(16):
            w[_QX + 16 * r + j] = 0.0
    _rows16(w, _QG, qu, 16, w, qu + n, 16, 1, nu, _QX, nu)  # Qux + Quu K
    _rows16(w, _QV, _QQ, 16, w, qu, 1, 16, nu, _QX, n)  # V = Qxx + Quxᵀ K
    _rows16(w, _QV, _QV, 16, w, _QX, 1, 16, nu, _QG, n)  # V += Kᵀ (Qux + Quu K)


@jit
def _riccati16(Fx, Fu, Hxx, Huu, reg, ptr, Cx, Cu, K):
    """:func:`compute_gains` for ``ndx + nu ≤ 16``: ``Q``'s blocks as two padded-row products,
    the unconstrained gain by :func:`_lu16`, an active knot's by :func:`_active16` (more
    than ``16 − nu`` rows: :func:`_active_gain`), the next ``V`` written over the old one
    (its products are done), only its upper triangle kept and mirrored."""
    N, n, nu = Fu.shape[0], Fu.shape[1], Fu.shape[2]
    w = np.zeros(_QEND)
    for i in range(n):
        for j in range(n):
            w[_QV + 16 * i + j] = Hxx[N, i, j]
    for k in range(N - 1, -1, -1):
        for i in range(n):
            o = _QAB + 16 * i
            for j in range(n):
                w[o + j] = Fx[k, i, j]
            for j in range(nu):
                w[o + n + j] = Fu[k, i, j]
        _rows16(w, _QVAB, _QZ, 0, w, _QV, 16, 1, n, _QAB, n)  # V [A B]
        _rows16(w, _QQ, _QZ, 0, w, _QAB, 1, 16, n, _QVAB, n + nu)  # [A B]ᵀ (V [A B])
        for i in range(n):
            o = _QQ + 16 * i
            for j in range(n):
                w[o + j] = Hxx[k, i, j] + w[o + j]  # Qxx
        a = ptr[k + 1] - ptr[k]
        if a == 0:
            for r in range(nu):
                o = _QQ + 16 * (n + r)
                for c in range(nu):
                    w[_QLU + 16 * r + c] = Huu[k, r, c] + w[o + n + c]
                w[_QLU + 17 * r] += reg
                for j in range(16):
                    w[_QX + 16 * r + j] = -w[o + j] if j < n else 0.0
            _lu16(w, _QLU, _QX, nu, -1.0)  # K = Quu⁻¹ (−Qux)
            # V = Qxx + Quxᵀ K (Quu K + Qux = 0 at the unconstrained optimum)
            _rows16(w, _QV, _QQ, 16, w, _QQ + 16 * n, 1, 16, nu, _QX, n)
            for r in range(nu):
                for j in range(n):
                    K[k, r, j] = w[_QX + 16 * r + j]
        elif nu + a <= _RW:
            for r in range(nu):
                o = _QQ + 16 * (n + r) + n
                for c in range(nu):
                    w[o + c] = Huu[k, r, c] + w[o + c]  # Quu, in Q
                w[o + r] += reg
            _active16(w, n, nu, ptr[k], a, Cx, Cu)
            for r in range(nu):
                for j in range(n):
                    K[k, r, j] = w[_QX + 16 * r + j]
        else:  # more than 16 − nu rows (rare: _active_gain allocates anyway)
            Qxx, V = np.empty((n, n)), np.empty((n, n))
            Quu, Qux, Kk = np.empty((nu, nu)), np.empty((nu, n)), np.empty((nu, n))
            for i in range(n):
                for j in range(n):
                    Qxx[i, j] = w[_QQ + 16 * i + j]
            for r in range(nu):
                o = _QQ + 16 * (n + r)
                for c in range(nu):
                    Quu[r, c] = Huu[k, r, c] + w[o + n + c]
                Quu[r, r] += reg
                for j in range(n):
                    Qux[r, j] = w[o + j]
            _active_gain(Qxx, Quu, Qux, ptr[k], a, Cx, Cu, Kk, V)
            for r in range(nu):
                for j in range(n):
                    K[k, r, j] = Kk[r, j]
            for i in range(n):
                for j in range(i, n):
                    w[_QV + 16 * i + j] = V[i, j]
        for i in range(n):  # V's upper triangle mirrored
            for j in range(i + 1, n):
                w[_QV + 16 * j + i] = w[_QV + 16 * i + j]


@jit
def _active_gain(Qxx, Quu, Qux, lo, a, Cx, Cu, Kk, V):
    """The gain ``Kk`` and the (unsymmetrised) ``V`` of a knot with the ``a`` active rows
    ``Cx[lo:lo+a]``, ``Cu[lo:lo+a]`` kept: the KKT system by LU, or the least-squares answer
    of the reference when it is (nearly) singular (a rank-deficient active set)."""
    n, nu = Qxx.shape[0], Quu.shape[0]
    m = nu + a
    KKT = np.zeros((m, m))
    rhs = np.empty((m, n))
    for i in range(nu):
        for j in range(nu):
            KKT[i, j] = Quu[i, j]
        for j in range(n):
            rhs[i, j] = -Qux[i, j]
    for r in range(a):
        for j in range(nu):
            KKT[nu + r, j] = Cu[lo + r, j]
            KKT[j, nu + r] = Cu[lo + r, j]
        for j in range(n):
            rhs[nu + r, j] = -Cx[lo + r, j]
    # a nonsingular KKT (the usual case: distinct bounds at their limit) by LU, else
    # the least-squares answer of the reference (a rank-deficient active set)
    sol = np.empty((m, n))
    if not _lu_solve(KKT, rhs, np.empty((m, m)), np.empty(m, dtype=np.int64), sol, 1e-9):
        sol = np.linalg.lstsq(KKT, rhs, 2.220446049250313e-16 * m)[0]
    for i in range(nu):
        for j in range(n):
            Kk[i, j] = sol[i, j]
    # V = Qxx + Quxᵀ K + Kᵀ Qux + Kᵀ Quu K
    T1 = np.empty((n, n))
    T2 = np.empty((nu, n))
    _dot(Qux.T, Kk, T1)
    for i in range(n):
        for j in range(n):
            V[i, j] = Qxx[i, j] + T1[i, j]
    _dot(Kk.T, Qux, T1)
    for i in range(n):
        for j in range(n):
            V[i, j] += T1[i, j]
    _dot(Quu, Kk, T2)
    _dot(Kk.T, T2, T1)
    for i in range(n):
        for j in range(n):
            V[i, j] += T1[i, j]


@jit
def _riccati_blas(Fx, Fu, Hxx, Huu, reg, ptr, Cx, Cu, K):
    """:func:`compute_gains` for large blocks: the products through BLAS (``np.dot`` with
    ``out``)."""
    N, n, nu = Fu.shape[0], Fu.shape[1], Fu.shape[2]
    w = n + nu
    V = np.empty((n, n))
    V[:, :] = Hxx[N]
    AB = np.empty((n, w))  # [A B]: the three blocks of Q in two products
    ABt = np.empty((w, n))
    VAB = np.empty((n, w))
    Q = np.empty((w, w))
    Qxx = np.empty((n, n))
    Quu = np.empty((nu, nu))
    Qux = np.empty((nu, n))
    Kk = np.empty((nu, n))
    LU = np.empty((nu, nu))
    piv = np.empty(nu, dtype=np.int64)
    T1 = np.empty((n, n))
    for k in range(N - 1, -1, -1):
        for i in range(n):
            for j in range(n):
                AB[i, j] = Fx[k, i, j]
            for j in range(nu):
                AB[i, n + j] = Fu[k, i, j]
        _dot(V, AB, VAB)
        _transpose(AB, ABt)
        _dot(ABt, VAB, Q)  # [Aᵀ V A, Aᵀ V B; Bᵀ V A, Bᵀ V B]
        for i in range(n):
            for j in range(n):
                Qxx[i, j] = Hxx[k, i, j] + Q[i, j]
        for i in range(nu):
            for j in range(nu):
                Quu[i, j] = Huu[k, i, j] + Q[n + i, n + j]
            Quu[i, i] += reg
            for j in range(n):
                Qux[i, j] = Q[n + i, j]
        a = ptr[k + 1] - ptr[k]
        if a == 0:
            _lu_solve(Quu, Qux, LU, piv, Kk)
            for i in range(nu):
                for j in range(n):
                    Kk[i, j] = -Kk[i, j]
            _dot(Qux.T, Kk, T1)  # Quxᵀ K
            for i in range(n):
                for j in range(n):
                    V[i, j] = Qxx[i, j] + T1[i, j]
        else:
            _active_gain(Qxx, Quu, Qux, ptr[k], a, Cx, Cu, Kk, V)
        for i in range(nu):
            for j in range(n):
                K[k, i, j] = Kk[i, j]
        for i in range(n):
            for j in range(i, n):
                s = 0.5 * (V[i, j] + V[j, i])
                V[i, j] = s
                V[j, i] = s


@jit
def dual_peaks(z):
    """``(max |z|, max z)`` of a C-ordered float array, NaN when any entry is (as
    ``np.maximum.reduce``; superr.gains.active_input_rows)."""
    zf = z.reshape(-1)
    top_abs, top = -math.inf, -math.inf
    for i in range(zf.size):
        v = zf[i]
        if v != v:
            return math.nan, math.nan
        top_abs = max(top_abs, abs(v))
        top = max(top, v)
    return top_abs, top
