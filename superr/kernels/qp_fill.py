"""numba kernels that fill the QP's fixed CSC pattern in place (the scatters of
:meth:`superr.qp.csc.CSCRendering.fill` and of the interior point's load,
:mod:`superr.kernels.ipm`).

Moved verbatim from ``kernels/linalg.py``; the stage-wise QP (issue 21 item 1) replaces them.
"""

from __future__ import annotations

from ._jit import jit


@jit
def scatter_flat(dst, idx, src, scale):
    """``dst[idx[0, t]] = scale · src[idx[1, t]]`` (``src`` a raveled C-ordered block)."""
    for t in range(idx.shape[1]):
        dst[idx[0, t]] = scale * src[idx[1, t]]


@jit
def fill_stages(Pd, Ad, Gd, q, b, consts, xx, Hxx, uu, Huu, fx, Fx, fu, Fu, qx, gx, qu, gu,
                dx0, gaps):
    """The stage part of :meth:`superr.qp.csc.CSCRendering.fill` in one call: the constant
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
