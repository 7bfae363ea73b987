"""The compiled twin of :class:`superr.costs.QuadraticCost`: its value, the inputs' gradient
and the Euclidean Gauss-Newton model, over the knots in one call."""

from __future__ import annotations

import numpy as np

from ._jit import jit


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
