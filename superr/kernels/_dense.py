"""Small dense algebra the horizon kernels share: products, LU solves, transposes, and the
16-wide padded-row product that LLVM vectorises.

The horizon kernels (:mod:`superr.kernels.gains`, :mod:`superr.kernels.sensitivity`) keep their
blocks (up to 16 × 16) in one flat scratch ``w`` at fixed offsets, every row 16 wide and
zero-padded. A product is then, per output row, one loop over 16 columns whose body holds the
whole reduction (:func:`_rows16`), which LLVM vectorises: numba runs no SLP vectoriser, and a
BLAS call on a 12×12 block costs several times such a loop. Larger blocks take the BLAS paths
(:func:`_dot`). Nothing here is a kernel of :mod:`superr.kernels.compiled`: these are helpers.
"""

from __future__ import annotations

import numpy as np

from ._jit import jit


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


#: the padded row width [entries] (see the module docstring)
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


@jit
def _transpose(A, out):
    """``out = Aᵀ`` (contiguous: BLAS then multiplies without a transposed operand)."""
    for i in range(A.shape[0]):
        for j in range(A.shape[1]):
            out[j, i] = A[i, j]
