"""The compiled twin of :func:`superr.tightening.constraint_back_offs`: one constraint's
back-offs from its Jacobians and the covariance stacks, read in place at its knots."""

from __future__ import annotations

import math

import numpy as np

from ._jit import jit


@jit
def _row_variance_add(G, S, ks, var):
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
def constraint_back_offs(Gx, Sx, Gu, Su, Ge, Se, ks, factor, out):
    """One constraint's entry of superr.tightening.constraint_back_offs (the reference's loop
    body; the caller loops over the constraints): ``factor · sqrt(max(var, 0))`` into ``out``
    (K, m), with
    ``var`` the row variances under ``Sx`` then ``Su`` then ``Se`` (each skipped when it
    has no knots: a (0, ·, ·) array)."""
    for k in range(out.shape[0]):
        for r in range(out.shape[1]):
            out[k, r] = 0.0
    if Sx.shape[0] > 0:
        _row_variance_add(Gx, Sx, ks, out)
    if Su.shape[0] > 0:
        _row_variance_add(Gu, Su, ks, out)
    if Se.shape[0] > 0:
        _row_variance_add(Ge, Se, ks, out)
    for k in range(out.shape[0]):
        for r in range(out.shape[1]):
            out[k, r] = factor * math.sqrt(max(out[k, r], 0.0))
