"""numba kernels of the constraints' evaluations along a horizon.

The NumPy references are :meth:`superr.constraints.sphere._Radial.evaluate`,
:meth:`superr.constraints.HalfSpace.evaluate` and :meth:`superr.constraints.InputBounds.evaluate`;
the kernels run the same arithmetic (the squared distance summed coordinate by coordinate,
``a = d / max(‖d‖, 1e-12)``; a half-space row's products summed column by column), one call
per constraint and horizon.
"""

from __future__ import annotations

import math

from ._jit import jit


@jit
def radial(xs, idx, c, sign, clearance, g, Gx, Ge):
    """Keep-out / keep-in distance ``g (K, 1)`` with ``Gx (K, 1, ndx)`` (every entry
    written: zero but on ``idx``) and ``Ge (K, 1, dim)`` of positions ``xs[:, idx]`` against
    centres ``c (K, dim)``."""
    K, dim = c.shape
    for k in range(K):
        for j in range(Gx.shape[2]):
            Gx[k, 0, j] = 0.0
        s = 0.0
        for i in range(dim):
            d = xs[k, idx[i]] - c[k, i]
            Ge[k, 0, i] = d
            s += d * d
        dist = math.sqrt(s)
        m = 1e-12 if dist < 1e-12 else dist  # NaN stays NaN, as np.maximum
        g[k, 0] = sign * (clearance - dist)
        for i in range(dim):
            a = Ge[k, 0, i] / m
            sa = a if sign == 1.0 else sign * a
            Ge[k, 0, i] = sa
            Gx[k, 0, idx[i]] = -sa


@jit
def halfspace(xs, idx, A, b, g):
    """``g (K, m) = A x[idx] − b`` at every knot (HalfSpace.evaluate)."""
    K, m, d = xs.shape[0], A.shape[0], A.shape[1]
    for k in range(K):
        for r in range(m):
            s = 0.0
            for j in range(d):
                s += xs[k, idx[j]] * A[r, j]
            g[k, r] = s - b[r]


@jit
def box_rows(us, lower, upper, g):
    """``g (K, 2 nu) = [u − upper, lower − u]`` at every knot (InputBounds.evaluate)."""
    nu = us.shape[1]
    for k in range(us.shape[0]):
        for i in range(nu):
            g[k, i] = us[k, i] - upper[i]
            g[k, nu + i] = lower[i] - us[k, i]


@jit
def command(u, lo, hi, safe, out) -> bool:
    """``out`` = ``u`` projected onto ``[lo, hi]``, a non-finite entry replaced by ``safe``
    first (superr.MPC._command); True when ``out`` differs from ``u`` anywhere."""
    changed = False
    for i in range(u.shape[0]):
        v = u[i]
        if not math.isfinite(v):
            v = safe[i]
        v = min(max(v, lo[i]), hi[i])  # np.minimum(np.maximum(v, lo), hi) for finite v
        out[i] = v
        if not v == u[i]:
            changed = True
    return changed
