"""numba kernels of the small dense algebra along a horizon: Riccati gains, the Γ recursion
(Ψ, Π, Θ), process-noise propagation, sandwiches, back-off row variances and the scatter
that fills the QP's fixed pattern.

The NumPy references are :mod:`superr.gains`, :mod:`superr.sensitivity`,
:mod:`superr.tightening` and :meth:`superr.qp.QPStructure.fill`; the kernels run the same
products in the same association (``(A B) C``), written as loops over knots so that a
horizon costs one call and allocates nothing but a few scratch blocks.
"""

from __future__ import annotations

import math

import numpy as np

from ._jit import jit


# -- small dense helpers ---------------------------------------------------------------------------
@jit
def _dot(A, B, out):
    """``out = A @ B`` (2-D): BLAS for 12×12-sized blocks, a plain loop for small ones
    (a BLAS call costs more than a 2×2 product)."""
    n, m, p = A.shape[0], A.shape[1], B.shape[1]
    if n * m * p > 400:
        np.dot(A, B, out)
        return
    for i in range(n):
        for j in range(p):
            s = 0.0
            for q in range(m):
                s += A[i, q] * B[q, j]
            out[i, j] = s


@jit
def _lu_solve(A, B, LU, piv, X, rtol=-1.0) -> bool:
    """``X = A⁻¹ B`` by LU with partial pivoting (LAPACK gesv's algorithm); A is kept.
    With ``rtol >= 0`` it gives up (False, X unfinished) on a pivot at most ``rtol`` times
    the largest entry of ``A``: singular, or nearly (the caller decides what then)."""
    n = A.shape[0]
    LU[:, :] = A
    X[:, :] = B
    floor = -1.0
    if rtol >= 0.0:
        floor = 0.0
        for i in range(n):
            for j in range(n):
                floor = max(floor, abs(A[i, j]))
        floor *= rtol
    for c in range(n):
        p, best = c, abs(LU[c, c])
        for i in range(c + 1, n):
            if abs(LU[i, c]) > best:
                p, best = i, abs(LU[i, c])
        if floor >= 0.0 and not best > floor:
            return False
        piv[c] = p
        if p != c:
            for j in range(n):
                LU[c, j], LU[p, j] = LU[p, j], LU[c, j]
            for j in range(X.shape[1]):
                X[c, j], X[p, j] = X[p, j], X[c, j]
        d = LU[c, c]
        for i in range(c + 1, n):
            LU[i, c] /= d
            f = LU[i, c]
            if f != 0.0:
                for j in range(c + 1, n):
                    LU[i, j] -= f * LU[c, j]
                for j in range(X.shape[1]):
                    X[i, j] -= f * X[c, j]
    for c in range(n - 1, -1, -1):
        d = LU[c, c]
        for j in range(X.shape[1]):
            s = X[c, j]
            for q in range(c + 1, n):
                s -= LU[c, q] * X[q, j]
            X[c, j] = s / d
    return True


# -- 16-wide padded rows --------------------------------------------------------------------------
# The horizon kernels keep their blocks (up to 16 × 16) in one flat scratch ``w`` at fixed offsets,
# every row 16 wide and zero-padded. A product is then, per output row, one loop over 16 columns
# whose body holds the whole reduction (_rows16), which LLVM vectorises: numba runs no SLP
# vectoriser, and a BLAS call on a 12×12 block costs several times such a loop. Larger blocks
# take the BLAS paths (_dot).
_RW = 16


@jit(inline=True)
def _rows16(w, c, d, rd, A, a, ra, sa, nq, b, nr):
    """Rows ``i < nr`` of a product in 16-wide padded rows of ``w``: ``w[c + 16 i + j] =
    w[d + rd i + j] + Σ_{q<nq} A[a + ra i + sa q] · w[b + 16 q + j]`` for ``j < 16``
    (``nq ≤ 16``; the rows of ``B`` up to ``max(nq, 5)`` rounded up to a multiple of 4 must
    be finite: zero pads). The terms go in blocks of four, each summed pairwise, the blocks
    added in order (short dependency chains); each row is one loop over ``j`` holding the
    whole reduction, which LLVM vectorises (numba runs no SLP vectoriser)."""
    t = max((nq + 3) // 4, 2)  # a 4-term loop would be unrolled, not vectorised
    for i in range(nr):
        o = a + ra * i
        e = d + rd * i
        r = c + 16 * i
        a0 = A[o] if nq > 0 else 0.0
        a1 = A[o + sa * 1] if nq > 1 else 0.0
        a2 = A[o + sa * 2] if nq > 2 else 0.0
        a3 = A[o + sa * 3] if nq > 3 else 0.0
        a4 = A[o + sa * 4] if nq > 4 else 0.0
        a5 = A[o + sa * 5] if nq > 5 else 0.0
        a6 = A[o + sa * 6] if nq > 6 else 0.0
        a7 = A[o + sa * 7] if nq > 7 else 0.0
        a8 = A[o + sa * 8] if nq > 8 else 0.0
        a9 = A[o + sa * 9] if nq > 9 else 0.0
        a10 = A[o + sa * 10] if nq > 10 else 0.0
        a11 = A[o + sa * 11] if nq > 11 else 0.0
        a12 = A[o + sa * 12] if nq > 12 else 0.0
        a13 = A[o + sa * 13] if nq > 13 else 0.0
        a14 = A[o + sa * 14] if nq > 14 else 0.0
        a15 = A[o + sa * 15] if nq > 15 else 0.0
        if t == 2:
            for j in range(16):
                p0 = (a0 * w[b + j] + a1 * w[b + 16 + j])
                p0 += (a2 * w[b + 32 + j] + a3 * w[b + 48 + j])
                p1 = (a4 * w[b + 64 + j] + a5 * w[b + 80 + j])
                p1 += (a6 * w[b + 96 + j] + a7 * w[b + 112 + j])
                w[r + j] = w[e + j] + p0 + p1
        elif t == 3:
            for j in range(16):
                p0 = (a0 * w[b + j] + a1 * w[b + 16 + j])
                p0 += (a2 * w[b + 32 + j] + a3 * w[b + 48 + j])
                p1 = (a4 * w[b + 64 + j] + a5 * w[b + 80 + j])
                p1 += (a6 * w[b + 96 + j] + a7 * w[b + 112 + j])
                p2 = (a8 * w[b + 128 + j] + a9 * w[b + 144 + j])
                p2 += (a10 * w[b + 160 + j] + a11 * w[b + 176 + j])
                w[r + j] = w[e + j] + p0 + p1 + p2
        else:
            for j in range(16):
                p0 = (a0 * w[b + j] + a1 * w[b + 16 + j])
                p0 += (a2 * w[b + 32 + j] + a3 * w[b + 48 + j])
                p1 = (a4 * w[b + 64 + j] + a5 * w[b + 80 + j])
                p1 += (a6 * w[b + 96 + j] + a7 * w[b + 112 + j])
                p2 = (a8 * w[b + 128 + j] + a9 * w[b + 144 + j])
                p2 += (a10 * w[b + 160 + j] + a11 * w[b + 176 + j])
                p3 = (a12 * w[b + 192 + j] + a13 * w[b + 208 + j])
                p3 += (a14 * w[b + 224 + j] + a15 * w[b + 240 + j])
                w[r + j] = w[e + j] + p0 + p1 + p2 + p3


# -- gains.py ------------------------------------------------------------------------------------
@jit
def riccati(Fx, Fu, Hxx, Huu, reg, ptr, Cx, Cu, K):
    """Backward Riccati recursion (superr.gains.compute_gains) into K (N, nu, ndx).

    Knot k keeps active input rows ``Cx[ptr[k]:ptr[k+1]]``, ``Cu[...]`` (none if equal).
    Arrays C-contiguous; blocks of up to 16 columns (``ndx + nu ≤ 16``) in padded rows
    (:func:`_riccati16`), larger ones through BLAS (:func:`_riccati_blas`).
    """
    if Fu.shape[1] + Fu.shape[2] <= _RW:
        _riccati16(Fx, Fu, Hxx, Huu, reg, ptr, Cx, Cu, K)
    else:
        _riccati_blas(Fx, Fu, Hxx, Huu, reg, ptr, Cx, Cu, K)


# riccati's scratch (16-wide rows): V, [A B], V [A B], Q = [A B]ᵀ V [A B], the gain's right-hand
# side / gain (with the multipliers below it on an active knot), Quu's LU, a zero row; an active
# knot's KKT matrix and its LU over V [A B] (used by then), Qux + Quu K over Quu's LU (unused
# there; finite, as _rows16 needs of the rows below nu)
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
    """:func:`riccati` for ``ndx + nu ≤ 16``: ``Q``'s blocks as two padded-row products,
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
    """:func:`riccati` for large blocks: the products through BLAS (``np.dot`` with ``out``)."""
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


# -- actions/linear.py ---------------------------------------------------------------------------
@jit
def toy_euler(xs, us, At, Bt, dt, Fx0, Fu0, xnext, Fx, Fu, Fp, jac):
    """The toy's Euler step ``x + dt (x Aᵀ + u Bᵀ)`` row-wise into ``xnext`` and, if ``jac``,
    the constant ``Fx0``, ``Fu0`` and ``Fp`` (``∂/∂p``: ``dt u_1`` on the diagonal) at every
    row (superr.actions.linear.LinearToyModel.calc_diff_batch)."""
    n, nx, nu = xs.shape[0], xs.shape[1], us.shape[1]
    for k in range(n):
        for j in range(nx):
            a = 0.0
            for i in range(nx):
                a += xs[k, i] * At[i, j]
            b = 0.0
            for i in range(nu):
                b += us[k, i] * Bt[i, j]
            xnext[k, j] = xs[k, j] + dt * (a + b)
        if jac:
            for i in range(nx):
                for j in range(nx):
                    Fx[k, i, j] = Fx0[i, j]
                for j in range(nu):
                    Fu[k, i, j] = Fu0[i, j]
                for j in range(Fp.shape[2]):
                    Fp[k, i, j] = 0.0
            Fp[k, 0, 0] = dt * us[k, 1]
            Fp[k, 1, 1] = Fp[k, 0, 0]


# -- sensitivity.py ------------------------------------------------------------------------------
# gamma's and sandwich's scratch (16-wide rows): Γ_k, F_x Γ_k, Γ^u_k, Γ_{k+1}, a zero row;
# sandwich's: S, M_kᵀ, M_k S, the product; lyapunov's: F_xᵀ, Σ_k, F_x Σ_k
_GG, _GX, _GU, _GN, _GZ, _GEND = 0, 256, 512, 768, 1024, 1040
_SS, _SMT, _ST, _SO, _SZ, _SEND = 0, 256, 512, 768, 1024, 1040
_LFT, _LS, _LT, _LZ, _LEND = 0, 256, 512, 768, 784


@jit
def gamma(Fx, forcing, held, Fu, K, closed, G, Gu):
    """The Γ recursion (superr.sensitivity._recursion); ``G[0]`` is set.

    ``forcing`` (N or 1, ndx, m) with ``held`` (one matrix for every knot), or (0, ndx, m)
    for none; ``closed`` uses ``Fu``, ``K`` and fills ``Gu``. Arrays C-contiguous; blocks of
    up to 16 rows and columns in padded rows (:func:`_gamma16`), larger ones through BLAS.
    """
    n, m = G.shape[1], G.shape[2]
    if n <= _RW and m <= _RW and (not closed or K.shape[1] <= _RW):
        _gamma16(Fx, forcing, held, Fu, K, closed, G, Gu)
        return
    N = Fx.shape[0]
    nf = forcing.shape[0]
    tmp = np.empty((n, m))
    for k in range(N):
        _dot(Fx[k], G[k], G[k + 1])
        if closed:
            _dot(K[k], G[k], Gu[k])
            _dot(Fu[k], Gu[k], tmp)
            for i in range(n):
                for j in range(m):
                    G[k + 1, i, j] += tmp[i, j]
        if nf > 0:
            f = forcing[0] if held else forcing[k]
            for i in range(n):
                for j in range(m):
                    G[k + 1, i, j] += f[i, j]


@jit
def _gamma16(Fx, forcing, held, Fu, K, closed, G, Gu):
    """:func:`gamma` in padded rows: ``Γ_{k+1} = (F_x Γ_k + F_u (K Γ_k)) + forcing``."""
    N, n, m = Fx.shape[0], G.shape[1], G.shape[2]
    nu = K.shape[1] if closed else 0
    nf = forcing.shape[0]
    w = np.zeros(_GEND)
    F = Fx.reshape(-1)
    Kf = K.reshape(-1)
    Bf = Fu.reshape(-1)
    for i in range(n):
        for j in range(m):
            w[_GG + 16 * i + j] = G[0, i, j]
    for k in range(N):
        if closed:
            _rows16(w, _GX, _GZ, 0, F, k * n * n, n, 1, n, _GG, n)  # F_x Γ
            _rows16(w, _GU, _GZ, 0, Kf, k * nu * n, n, 1, n, _GG, nu)  # Γ^u = K Γ
            _rows16(w, _GG, _GX, 16, Bf, k * n * nu, nu, 1, nu, _GU, n)  # + F_u Γ^u
            for r in range(nu):
                for j in range(m):
                    Gu[k, r, j] = w[_GU + 16 * r + j]
        else:
            _rows16(w, _GN, _GZ, 0, F, k * n * n, n, 1, n, _GG, n)
            for i in range(n):
                for j in range(m):
                    w[_GG + 16 * i + j] = w[_GN + 16 * i + j]
        if nf > 0:
            kf = 0 if held else k
            for i in range(n):
                for j in range(m):
                    w[_GG + 16 * i + j] += forcing[kf, i, j]
        for i in range(n):
            for j in range(m):
                G[k + 1, i, j] = w[_GG + 16 * i + j]


@jit
def _transpose(A, out):
    """``out = Aᵀ`` (contiguous: BLAS then multiplies without a transposed operand)."""
    for i in range(A.shape[0]):
        for j in range(A.shape[1]):
            out[j, i] = A[i, j]


@jit
def lyapunov(Fx, SQ, add, out):
    """``Σ_{k+1} = (F_x Σ_k) F_xᵀ`` (``+ Σ^Q`` if ``add``) from the ``Σ_0`` in ``out[0]``
    (superr.sensitivity.propagate_covariance, propagate_noise); up to 16 states in padded
    rows, more through BLAS."""
    N, n = Fx.shape[0], Fx.shape[1]
    if n <= _RW:
        _lyapunov16(Fx, SQ, add, out)
        return
    T = np.empty((n, n))
    Ft = np.empty((n, n))
    for k in range(N):
        _dot(Fx[k], out[k], T)
        _transpose(Fx[k], Ft)
        _dot(T, Ft, out[k + 1])
        if add:
            for i in range(n):
                for j in range(n):
                    out[k + 1, i, j] += SQ[i, j]


@jit
def _lyapunov16(Fx, SQ, add, out):
    """:func:`lyapunov` in padded rows: ``F Σ`` with ``F``'s rows as coefficients, then
    ``(F Σ) Fᵀ`` against ``Fᵀ``'s rows."""
    N, n = Fx.shape[0], Fx.shape[1]
    w = np.zeros(_LEND)
    F = Fx.reshape(-1)
    for i in range(n):
        for j in range(n):
            w[_LS + 16 * i + j] = out[0, i, j]
    for k in range(N):
        for i in range(n):
            for j in range(n):
                w[_LFT + 16 * j + i] = Fx[k, i, j]
        _rows16(w, _LT, _LZ, 0, F, k * n * n, n, 1, n, _LS, n)  # F Σ
        _rows16(w, _LS, _LZ, 0, w, _LT, 16, 1, n, _LFT, n)  # (F Σ) Fᵀ
        if add:
            for i in range(n):
                for j in range(n):
                    w[_LS + 16 * i + j] += SQ[i, j]
        for i in range(n):
            for j in range(n):
                out[k + 1, i, j] = w[_LS + 16 * i + j]


@jit
def sandwich(M, S, out):
    """``out_k = (M_k S) M_kᵀ`` (superr.sensitivity.sandwich). Small blocks: the first
    products of every knot as one (K·a, b) × (b, b) product, then the upper triangle
    mirrored (the reference is symmetric to rounding); larger ones up to 16 rows and columns
    in padded rows (:func:`_sandwich16`), else per knot BLAS."""
    K, a, b = M.shape[0], M.shape[1], M.shape[2]
    if a * a * b > 400 and a <= _RW and b <= _RW:
        _sandwich16(M, S, out)
        return
    T = np.dot(M.reshape(K * a, b), S)
    if a * a * b > 400:
        Mt = np.empty((b, a))
        for k in range(K):
            _transpose(M[k], Mt)
            _dot(T[k * a:(k + 1) * a], Mt, out[k])
        return
    for k in range(K):
        o = k * a
        for i in range(a):
            for j in range(i, a):
                s = 0.0
                for q in range(b):
                    s += T[o + i, q] * M[k, j, q]
                out[k, i, j] = s
                out[k, j, i] = s


@jit
def _sandwich16(M, S, out):
    """:func:`sandwich` for ``a, b ≤ 16``: ``M_k S`` with ``M_k``'s rows as coefficients,
    then against ``M_kᵀ``'s rows (every entry: ``S`` need not be symmetric)."""
    K, a, b = M.shape[0], M.shape[1], M.shape[2]
    w = np.zeros(_SEND)
    Mf = M.reshape(-1)
    for i in range(b):
        for j in range(b):
            w[_SS + 16 * i + j] = S[i, j]
    for k in range(K):
        for i in range(a):
            for j in range(b):
                w[_SMT + 16 * j + i] = M[k, i, j]
        _rows16(w, _ST, _SZ, 0, Mf, k * a * b, b, 1, b, _SS, a)  # M S
        _rows16(w, _SO, _SZ, 0, w, _ST, 16, 1, b, _SMT, a)  # (M S) Mᵀ
        for i in range(a):
            for j in range(a):
                out[k, i, j] = w[_SO + 16 * i + j]


@jit
def pi_theta_covariance(Fx, Fu, Fp, K, closed, Sp, Pi, Theta, Sx, Su):
    """Π, Θ (the Γ recursion with ``forcing=Fp`` from ``Π_0 = 0``; Θ zero without
    ``closed``) and their sandwiches ``Sx_k = Π_k Σ^p Π_kᵀ``, ``Su_k = Θ_k Σ^p Θ_kᵀ`` in one
    call, every output written (the Parameters source:
    superr.sensitivity.pi_theta_covariance)."""
    Pi[0, :, :] = 0.0
    if not closed:
        Theta[:, :, :] = 0.0
    gamma(Fx, Fp, False, Fu, K, closed, Pi, Theta)
    sandwich(Pi, Sp, Sx)
    sandwich(Theta, Sp, Su)


@jit
def paper_sources(which, Fx, Fu, Fp, K, closed, S0, est, Sp, Sxp, Sup, SQ, noise, last, Sx):
    """The paper's three sources (Sec. IV) in one call, each as its own kernel does it:
    ``which & 1`` the state estimate's ``Ψ_k Σ_0 Ψ_kᵀ`` into ``est`` (:func:`lyapunov`
    from ``est[0] = S0``), ``which & 2`` the parameters' sandwiches ``Π Σ^p Πᵀ``,
    ``Θ Σ^p Θᵀ`` into ``Sxp``, ``Sup`` (:func:`pi_theta_covariance`; Π, Θ are scratch
    here), ``which & 4`` the process noise's accumulated ``Σ^Q`` into ``noise``
    (:func:`lyapunov` with ``SQ`` added, from ``noise[0] = 0``). With ``last`` (the kind,
    1, 2 or 4, of the term to add last) ``Sx`` is the sum of the state terms:
    ``(a + b) + last`` for three, ``a + b`` for two (IEEE additions in the order the
    solver's loop makes them: ``a + b`` is ``b + a``). Returns whether every term is finite
    with a non-negative diagonal (:func:`first_failing`'s test) (superr.Solver.uncertainty)."""
    ok = True
    if which & 1:
        est[0, :, :] = S0
        lyapunov(Fx, SQ, False, est)
        ok = _passes(est)
    if which & 2:
        N, n, npar = Fx.shape[0], Fx.shape[1], Fp.shape[2]
        Pi, Theta = np.empty((N + 1, n, npar)), np.empty((N, Fu.shape[2], npar))
        pi_theta_covariance(Fx, Fu, Fp, K, closed, Sp, Pi, Theta, Sxp, Sup)
        ok = ok and _passes(Sxp) and _passes(Sup)
    if which & 4:
        noise[0, :, :] = 0.0
        lyapunov(Fx, SQ, True, noise)
        ok = ok and _passes(noise)
    if last & which and which & (which - 1):  # ``last`` one of two or three terms
        # the others in kind order, then ``last`` (absent terms are empty arrays)
        a, b, c = (Sxp, noise, est) if last == 1 else (est, noise, Sxp) if last == 2 else \
            (est, Sxp, noise)
        x, y, z = a.reshape(-1), b.reshape(-1), c.reshape(-1)
        s = Sx.reshape(-1)
        if which == 7:
            for i in range(s.shape[0]):
                s[i] = (x[i] + y[i]) + z[i]
        else:
            if not x.shape[0]:
                x = y
            for i in range(s.shape[0]):
                s[i] = x[i] + z[i]
    return ok


# -- solver.py -----------------------------------------------------------------------------------
@jit
def diagonal_range(S):
    """``(min(0, min diag), max(0, max diag), all finite)`` of a C-ordered stack (K, n, n)
    (superr.solver.diagonal_range). Finiteness from the bits: an entry is NaN or ±inf
    exactly when its exponent bits are all set (an integer max, which vectorises)."""
    lo, hi = 0.0, 0.0
    for k in range(S.shape[0]):
        for i in range(S.shape[1]):
            d = S[k, i, i]
            if d < lo:
                lo = d
            if d > hi:
                hi = d
    bits = S.reshape(-1).view(np.int64)
    top = np.int64(0)
    for i in range(bits.size):
        top = max(top, bits[i] & 0x7FF0000000000000)
    return lo, hi, top != 0x7FF0000000000000


@jit
def first_failing(stacks):
    """Index of the first stack of a tuple that is not finite or has a diagonal below
    ``-1e-12 max(1, largest diagonal, |smallest|)``, or -1 (superr.solver._check_values)."""
    for t in range(len(stacks)):
        if not _passes(stacks[t]):
            return t
    return -1


@jit
def _passes(S):
    """A C-ordered stack (K, n, n) is finite with no diagonal entry below
    ``-1e-12 max(1, largest diagonal, |smallest|)`` (:func:`first_failing`'s test)."""
    lo, hi, ok = diagonal_range(S)
    return ok and not (lo < 0.0 and lo < -1e-12 * max(1.0, hi, -lo))


@jit
def step_size(xs, us, dxs, dus, relative):
    """``max(|dx| (/ (1 + |x|) when ``relative``), |du| / (1 + |u|), 0)`` over the knots
    (superr.solver._step_size; ``xs`` (N+1, ≥ ndx), ``dxs`` (N+1, ndx))."""
    top = 0.0
    for k in range(dxs.shape[0]):
        for i in range(dxs.shape[1]):
            a = abs(dxs[k, i])
            if relative:
                a /= 1.0 + abs(xs[k, i])
            if a > top:
                top = a
    for k in range(dus.shape[0]):
        for i in range(dus.shape[1]):
            a = abs(dus[k, i]) / (1.0 + abs(us[k, i]))
            if a > top:
                top = a
    return top


@jit
def _pairwise_block(a, lo, n):
    """``a[lo:lo+n]`` for ``n ≤ 128`` summed as NumPy's ``add.reduce`` does (eight
    accumulators from eight elements on)."""
    if n < 8:
        s = a[lo] if n > 0 else 0.0
        for i in range(lo + 1, lo + n):
            s += a[i]
        return s
    r0, r1, r2, r3 = a[lo], a[lo + 1], a[lo + 2], a[lo + 3]
    r4, r5, r6, r7 = a[lo + 4], a[lo + 5], a[lo + 6], a[lo + 7]
    i = 8
    stop = n - n % 8
    while i < stop:
        j = lo + i
        r0 += a[j]
        r1 += a[j + 1]
        r2 += a[j + 2]
        r3 += a[j + 3]
        r4 += a[j + 4]
        r5 += a[j + 5]
        r6 += a[j + 6]
        r7 += a[j + 7]
        i += 8
    res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < n:
        res += a[lo + i]
        i += 1
    return res


@jit
def _pairwise(a, lo, n):
    """``a[lo:lo+n]`` summed as NumPy's ``add.reduce`` does, to the bit: blocks of at most
    128 (:func:`_pairwise_block`), larger ranges split in halves (multiples of 8) and their
    sums added, left + right. Walked with an explicit stack: numba's on-disk cache does not
    survive recursion."""
    if n <= 128:
        return _pairwise_block(a, lo, n)
    slo = np.empty(64, dtype=np.int64)
    sn = np.empty(64, dtype=np.int64)
    side = np.empty(64, dtype=np.int64)  # 0: left half pending, 1: right half pending
    left = np.empty(64)
    top = 0
    slo[0], sn[0], side[0] = lo, n, 0
    while True:
        m = sn[top]
        if m > 128:  # descend into the left half
            h = m // 2
            h -= h % 8
            slo[top + 1], sn[top + 1], side[top + 1] = slo[top], h, 0
            top += 1
            continue
        val = _pairwise_block(a, slo[top], m)
        top -= 1
        while top >= 0:  # hand the sum up: a left half waits for its right one
            if side[top] == 0:
                left[top] = val
                side[top] = 1
                h = sn[top] // 2
                h -= h % 8
                slo[top + 1], sn[top + 1], side[top + 1] = slo[top] + h, sn[top] - h, 0
                top += 1
                break
            val = left[top] + val
            top -= 1
        if top < 0:
            return val


@jit
def hinge_sum(gs, betas):
    """``Σ_c Σ max(g_c + β_c, 0)`` over a tuple of constraints' C-ordered (K, m) values and
    back-offs (superr.solver.Solver.merit: each constraint's sum as NumPy's, added in
    order; NaN propagates)."""
    n = 0
    for c in range(len(gs)):
        n = max(n, gs[c].size)
    work = np.empty(n)
    total = 0.0
    for c in range(len(gs)):
        g = gs[c].reshape(-1)
        b = betas[c].reshape(-1)
        for i in range(g.shape[0]):
            v = g[i] + b[i]
            work[i] = v if (v > 0.0 or v != v) else 0.0
        total += _pairwise(work, 0, g.shape[0])
    return total


# -- tightening.py -------------------------------------------------------------------------------
@jit
def row_variance_add(G, S, ks, var):
    """``var[k, r] += G[k, r] S[ks[k]] G[k, r]ᵀ`` (superr.tightening.row_variance), summed
    in the reference's order; zero entries of ``G`` are skipped (they add exact zeros)."""
    K, m, n = G.shape[0], G.shape[1], G.shape[2]
    nz = np.empty(n, dtype=np.int64)
    for k in range(K):
        if ks[k] < 0 or ks[k] >= S.shape[0]:
            raise IndexError("knot index out of range of the covariances")
        Sk = S[ks[k]]
        for r in range(m):
            c = 0
            for i in range(n):
                if G[k, r, i] != 0.0:
                    nz[c] = i
                    c += 1
            if c == n:  # dense row
                s = 0.0
                for j in range(n):
                    t = 0.0
                    for i in range(n):
                        t += G[k, r, i] * Sk[i, j]
                    s += t * G[k, r, j]
            else:
                s = 0.0
                for b in range(c):
                    j = nz[b]
                    t = 0.0
                    for a in range(c):
                        i = nz[a]
                        t += G[k, r, i] * Sk[i, j]
                    s += t * G[k, r, j]
            var[k, r] += s


@jit
def back_off(Gx, Sx, Gu, Su, Ge, Se, ks, factor, out):
    """One constraint's back-offs ``factor · sqrt(max(var, 0))`` into ``out`` (K, m), with
    ``var`` the row variances under ``Sx`` then ``Su`` then ``Se`` (each skipped when it
    has no knots: a (0, ·, ·) array)."""
    for k in range(out.shape[0]):
        for r in range(out.shape[1]):
            out[k, r] = 0.0
    if Sx.shape[0] > 0:
        row_variance_add(Gx, Sx, ks, out)
    if Su.shape[0] > 0:
        row_variance_add(Gu, Su, ks, out)
    if Se.shape[0] > 0:
        row_variance_add(Ge, Se, ks, out)
    for k in range(out.shape[0]):
        for r in range(out.shape[1]):
            out[k, r] = factor * math.sqrt(max(out[k, r], 0.0))


# -- qp/structure.py -----------------------------------------------------------------------------
@jit
def scatter_flat(dst, idx, src, scale):
    """``dst[idx[0, t]] = scale · src[idx[1, t]]`` (``src`` a raveled C-ordered block)."""
    for t in range(idx.shape[1]):
        dst[idx[0, t]] = scale * src[idx[1, t]]


@jit
def fill_stages(Pd, Ad, Gd, q, b, consts, xx, Hxx, uu, Huu, fx, Fx, fu, Fu, qx, gx, qu, gu,
                dx0, gaps):
    """The stage part of :meth:`superr.qp.QPStructure.fill` in one call: the constant
    entries ``consts = (P idx, P vals, A idx, A vals, G idx, G vals)``, the Hessian blocks
    into ``Pd``, ``-Fx``, ``-Fu`` into ``Ad``, ``gx``, ``gu`` into ``q``, ``[dx0, gaps]``
    into ``b`` (every block C-ordered; the maps as for :func:`scatter_flat`)."""
    scatter1(Pd, consts[0], consts[1])
    scatter1(Ad, consts[2], consts[3])
    scatter1(Gd, consts[4], consts[5])
    scatter_flat(Pd, xx, Hxx.reshape(-1), 1.0)
    scatter_flat(Pd, uu, Huu.reshape(-1), 1.0)
    scatter_flat(Ad, fx, Fx.reshape(-1), -1.0)
    scatter_flat(Ad, fu, Fu.reshape(-1), -1.0)
    scatter2(q, qx, gx)
    scatter2(q, qu, gu)
    n = dx0.shape[0]
    for i in range(n):
        b[i] = dx0[i]
    g = gaps.reshape(-1)
    for i in range(g.shape[0]):
        b[n + i] = g[i]


@jit
def scatter1(dst, idx, vals):
    """``dst[idx[t]] = vals[t]``."""
    for t in range(idx.shape[0]):
        dst[idx[t]] = vals[t]


@jit
def scatter2(dst, dst_idx, src):
    """``dst[dst_idx[k, i]] = src[k, i]``."""
    for k in range(src.shape[0]):
        for i in range(src.shape[1]):
            dst[dst_idx[k, i]] = src[k, i]


@jit
def scatter_rhs(dst, rows, g, beta):
    """``dst[rows[k, r]] = −g[k, r] − β[k, r]`` (the tightened right-hand side)."""
    for k in range(rows.shape[0]):
        for r in range(rows.shape[1]):
            dst[rows[k, r]] = -g[k, r] - beta[k, r]


# -- costs.py ------------------------------------------------------------------------------------
@jit
def cost_value(r, du, Q, R, QT):
    """``Σ_k r_kᵀ Q r_k + du_kᵀ R du_k`` over the stages plus ``r_Nᵀ Q_T r_N``
    (superr.costs.QuadraticCost.value)."""
    N = du.shape[0]
    return _quad_sum(r, 0, N, Q) + _quad_sum(du, 0, N, R) + _quad_sum(r, N, N + 1, QT)


@jit(inline=True)
def _quad_sum(x, k0, k1, M):
    """``Σ_{k0 ≤ k < k1} x_kᵀ M x_k``."""
    s = 0.0
    for k in range(k0, k1):
        for i in range(x.shape[1]):
            t = 0.0
            for j in range(x.shape[1]):
                t += x[k, j] * M[j, i]
            s += t * x[k, i]
    return s


@jit
def input_gradient(us, u_ref, R, out):
    """``out_k = 2 (u_k − u_ref,k)ᵀ R`` (the inputs' cost gradient, superr.costs)."""
    nu = us.shape[1]
    d = np.empty(nu)
    for k in range(us.shape[0]):
        for j in range(nu):
            d[j] = 2.0 * (us[k, j] - u_ref[k, j])
        for i in range(nu):
            s = 0.0
            for j in range(nu):
                s += d[j] * R[j, i]
            out[k, i] = s


@jit
def euclid_quadratic(W, r, gx, Hxx):
    """``gx_k = 2 W_k r_k``, ``Hxx_k = 2 W_k`` (Euclidean Gauss-Newton model)."""
    for k in range(W.shape[0]):
        for i in range(W.shape[1]):
            s = 0.0
            for j in range(W.shape[2]):
                s += W[k, i, j] * r[k, j]
                Hxx[k, i, j] = 2.0 * W[k, i, j]
            gx[k, i] = 2.0 * s
