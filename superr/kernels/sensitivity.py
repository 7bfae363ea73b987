"""The compiled twin of :mod:`superr.sensitivity`: the Γ recursion (Ψ, Π, Θ), covariance
propagation, sandwiches and the paper's three covariance terms in one call.

Each kernel is named as the function it twins (:func:`propagate` is the loop of
:func:`superr.sensitivity.propagate`); blocks of up to 16 rows and columns run in the padded
rows of :mod:`superr.kernels._dense`, larger ones through BLAS, one call per horizon.
"""

from __future__ import annotations

import numpy as np

from ._dense import _RW, _dot, _rows16, _transpose
from ._jit import jit
from .total import _passes

# propagate's and sandwich's scratch (16-wide rows): Γ_k, F_x Γ_k, Γ^u_k, Γ_{k+1}, a zero row;
# sandwich's: S, M_kᵀ, M_k S, the product; propagate_covariance's: F_xᵀ, Σ_k, F_x Σ_k
_GG, _GX, _GU, _GN, _GZ, _GEND = 0, 256, 512, 768, 1024, 1040
_SS, _SMT, _ST, _SO, _SZ, _SEND = 0, 256, 512, 768, 1024, 1040
_LFT, _LS, _LT, _LZ, _LEND = 0, 256, 512, 768, 784


@jit
def propagate(Fx, forcing, held, Fu, K, closed, G, Gu):
    """The Γ recursion (superr.sensitivity._recursion); ``G[0]`` is set.

    ``forcing`` (N or 1, ndx, m) with ``held`` (one matrix for every knot), or (0, ndx, m)
    for none; ``closed`` uses ``Fu``, ``K`` and fills ``Gu``. Arrays C-contiguous; blocks of
    up to 16 rows and columns in padded rows (:func:`_propagate16`), larger ones through BLAS.
    """
    n, m = G.shape[1], G.shape[2]
    if n <= _RW and m <= _RW and (not closed or K.shape[1] <= _RW):
        _propagate16(Fx, forcing, held, Fu, K, closed, G, Gu)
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
def _propagate16(Fx, forcing, held, Fu, K, closed, G, Gu):
    """:func:`propagate` in padded rows: ``Γ_{k+1} = (F_x Γ_k + F_u (K Γ_k)) + forcing``."""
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
def propagate_covariance(Fx, SQ, add, out):
    """``Σ_{k+1} = (F_x Σ_k) F_xᵀ`` (``+ Σ^Q`` if ``add``) from the ``Σ_0`` in ``out[0]``
    (superr.sensitivity.propagate_covariance, propagate_noise); up to 16 states in padded
    rows, more through BLAS."""
    N, n = Fx.shape[0], Fx.shape[1]
    if n <= _RW:
        _covariance16(Fx, SQ, add, out)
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
def _covariance16(Fx, SQ, add, out):
    """:func:`propagate_covariance` in padded rows: ``F Σ`` with ``F``'s rows as
    coefficients, then ``(F Σ) Fᵀ`` against ``Fᵀ``'s rows."""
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
    propagate(Fx, Fp, False, Fu, K, closed, Pi, Theta)
    sandwich(Pi, Sp, Sx)
    sandwich(Theta, Sp, Su)


@jit
def paper_covariances(which, Fx, Fu, Fp, K, closed, S0, est, Sp, Sxp, Sup, SQ, noise, last,
                      Sx):
    """The paper's three sources (Sec. IV) in one call, each as its own kernel does it
    (superr.sensitivity.paper_covariances): ``which & 1`` the state estimate's
    ``Ψ_k Σ_0 Ψ_kᵀ`` into ``est`` (:func:`propagate_covariance` from ``est[0] = S0``),
    ``which & 2`` the parameters' sandwiches ``Π Σ^p Πᵀ``, ``Θ Σ^p Θᵀ`` into ``Sxp``,
    ``Sup`` (:func:`pi_theta_covariance`; Π, Θ are scratch here), ``which & 4`` the process
    noise's accumulated ``Σ^Q`` into ``noise`` (:func:`propagate_covariance` with ``SQ``
    added, from ``noise[0] = 0``). With ``last`` (the kind, 1, 2 or 4, of the term to add
    last) ``Sx`` is the sum of the state terms: ``(a + b) + last`` for three, ``a + b`` for
    two (IEEE additions in the order the sum of the sources' own contributions makes them:
    ``a + b`` is ``b + a``). Returns whether every term is finite with a non-negative
    diagonal (:func:`superr.kernels.total.first_failing`'s test)."""
    ok = True
    if which & 1:
        est[0, :, :] = S0
        propagate_covariance(Fx, SQ, False, est)
        ok = _passes(est)
    if which & 2:
        N, n, npar = Fx.shape[0], Fx.shape[1], Fp.shape[2]
        Pi, Theta = np.empty((N + 1, n, npar)), np.empty((N, Fu.shape[2], npar))
        pi_theta_covariance(Fx, Fu, Fp, K, closed, Sp, Pi, Theta, Sxp, Sup)
        ok = ok and _passes(Sxp) and _passes(Sup)
    if which & 4:
        noise[0, :, :] = 0.0
        propagate_covariance(Fx, SQ, True, noise)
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
