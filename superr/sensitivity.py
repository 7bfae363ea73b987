"""Sensitivity recursions of the paper (eq. 14-22) as free functions over stacked arrays.

Shapes: ``Fx`` (N, ndx, ndx), ``Fu`` (N, ndx, nu), ``Fp`` (N, ndx, npar), gains ``K``
(N, nu, ndx), all linearised at the reference ``(x̃_k, ũ_k, p̂_0)``.

.. math::
    \\Psi_{k+1} = F_{x,k} \\Psi_k,\\ \\Psi_0 = I  \\qquad (17)

    \\Pi_{k+1} = F_{x,k} \\Pi_k + F_{u,k} \\Theta_k + F_{p,k},\\ \\Pi_0 = 0,\\quad
    \\Theta_k = K_k \\Pi_k  \\qquad (20)

    \\Sigma^x_k = \\Psi_k \\Sigma^x_0 \\Psi_k^T + \\Pi_k \\Sigma^p \\Pi_k^T + \\Sigma^Q_k,\\quad
    \\Sigma^u_k = \\Theta_k \\Sigma^p \\Theta_k^T  \\qquad (21, 22)

State-estimate error is propagated open loop (eq. 17: feedback acts on the estimate, not on
the unknown true state); parameter error through the closed loop ``F_x + F_u K``.

Both are instances of one recursion, :func:`propagate` (Γ with a forcing term), which
uncertainty sources and plugins reuse for their own disturbances instead of re-deriving it.

With the compiled kernels active (:mod:`superr.kernels`) the recursions, the noise
propagation and the sandwiches each run as one numba call over the horizon
(:mod:`superr.kernels.sensitivity`); the NumPy loops here are the reference.
"""

from __future__ import annotations

import numpy as np

from .exceptions import InputError, ShapeError
from .kernels import as_c as _c
from .kernels import fast

__all__ = ["propagate", "compute_psi", "compute_pi_theta", "propagate_noise",
           "propagate_covariance", "pi_theta_covariance", "accumulate_noise", "sandwich",
           "cross_covariance"]


_NONE3 = np.zeros((0, 0, 0))  # "no array" for the compiled kernels' optional arguments
_NONE2 = np.zeros((0, 0))


def _consistent(Fx, forcing, Fu, K, G, Gu) -> bool:
    """Shapes the compiled Γ loop can index safely (else NumPy runs, and raises)."""
    sx, sg = Fx.shape, G.shape
    if len(sx) != 3 or len(sg) != 3:
        return False
    N, n, m = sx[0], sg[1], sg[2]
    if sx[1] != n or sx[2] != n or sg[0] != N + 1:
        return False
    if forcing is not None:
        sf = forcing.shape
        if sf[-2:] != (n, m) or (len(sf) == 3 and sf[0] != N):
            return False
    if K is None:
        return True
    nu = K.shape[1]
    return (K.shape == (N, nu, n) and Fu is not None and Fu.shape == (N, n, nu)
            and Gu is not None and Gu.shape == (N, nu, m))


def _recursion(Fx, forcing, Fu, K, G, Gu) -> None:
    """The Γ loop, unchecked: ``G[0]`` is set, fills ``G[1:]`` and (if ``K``) ``Gu``.

    ``forcing`` is None, one (ndx, m) matrix or stacked (N, ndx, m). The additions run in
    the order ``F_x Γ + F_u Γ^u + forcing``, so every caller gets bit-identical results.
    """
    N = len(Fx)
    nb = fast()
    if nb is not None and _consistent(Fx, forcing, Fu, K, G, Gu):
        held = forcing is not None and forcing.ndim == 2
        f = _NONE3 if forcing is None else _c(forcing[None] if held else forcing)
        closed = K is not None
        nb.propagate(_c(Fx), f, held, _c(Fu) if closed else _NONE3, _c(K) if closed else _NONE3,
                 closed, G, Gu if closed else _NONE3)
        return
    if forcing is not None and forcing.ndim == 2:
        forcing = np.broadcast_to(forcing, (N,) + forcing.shape)
    if K is None:
        if forcing is None:
            for k in range(N):
                np.matmul(Fx[k], G[k], out=G[k + 1])
        else:
            for k in range(N):
                G[k + 1] = Fx[k] @ G[k] + forcing[k]
    elif forcing is None:
        for k in range(N):
            np.matmul(K[k], G[k], out=Gu[k])
            G[k + 1] = Fx[k] @ G[k] + Fu[k] @ Gu[k]
    else:
        for k in range(N):
            np.matmul(K[k], G[k], out=Gu[k])
            G[k + 1] = Fx[k] @ G[k] + Fu[k] @ Gu[k] + forcing[k]


def _array(name, value, ndim, expected):
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise InputError(name, "a numeric array", type(value).__name__) from None
    if a.ndim not in ndim:
        raise ShapeError(name, expected, str(a.shape))
    return a


def _check(name, a, shape, expected):
    if a.shape != shape:
        raise ShapeError(name, expected, str(a.shape))


def propagate(Fx, forcing=None, *, Fu=None, K=None, initial=None):
    """Propagate a sensitivity ``Γ_k = ∂x_k/∂d`` along a plan, open or closed loop.

    The one recursion behind eq. 17 (Ψ) and eq. 18-20 (Π, Θ): a quantity ``d`` (an initial
    state error, a parameter, a disturbance) that enters the linearised dynamics through
    ``forcing`` and is fed back through the gains ``u_k = ū_k + K_k δx_k``,

    .. math::
        \\Gamma_0 = \\Gamma_{\\mathrm{init}},\\qquad
        \\Gamma^u_k = K_k \\Gamma_k,\\qquad
        \\Gamma_{k+1} = F_{x,k} \\Gamma_k + F_{u,k} \\Gamma^u_k + B_k
        \\qquad (17\\text{-}20)

    ``Ψ`` is ``propagate(Fx, initial=I)`` (eq. 17); ``(Π, Θ)`` is
    ``propagate(Fx, Fp, Fu=Fu, K=K)`` (eq. 20). The covariance a source with
    ``d ~ N(0, Σ_d)`` adds is then ``Γ_k Σ_d Γ_kᵀ`` to Σ^x_k and ``Γ^u_k Σ_d Γ^{u T}_k``
    to Σ^u_k (eq. 21-22; :func:`sandwich`).

    Parameters
    ----------
    Fx : (N, ndx, ndx) state Jacobians ``F_{x,k}`` of the plan (tangent space).
    forcing : ``B_k``: (N, ndx, m) per knot, (ndx, m) held over the horizon, or None (0).
    Fu : (N, ndx, nu) input Jacobians; needed with ``K``, unused without.
    K : (N, nu, ndx) feedback gains, or None for the open-loop plan (``K = 0``).
    initial : (ndx, m) ``Γ_0``; default zeros. With ``forcing=None`` it is required.

    Returns
    -------
    Gamma : (N+1, ndx, m), ``Γ_0 .. Γ_N``.
    Gamma_u : (N, nu, m), ``Γ^u_k = K_k Γ_k = ∂u_k/∂d``, or None when ``K`` is None.

    Both are new arrays the caller owns. Errors name the argument and the shapes
    (:class:`superr.exceptions.ShapeError`).
    """
    Fx = _array("Fx", Fx, (3,), "shape (N, ndx, ndx)")
    N, n = Fx.shape[0], Fx.shape[1]
    _check("Fx", Fx, (N, n, n), "shape (N, ndx, ndx) with square blocks")
    m = None
    if forcing is not None:
        forcing = _array("forcing", forcing, (2, 3), f"shape ({N}, {n}, m) or ({n}, m)")
        m = forcing.shape[-1]
        _check("forcing", forcing, (N, n, m) if forcing.ndim == 3 else (n, m),
               f"shape ({N}, {n}, m) or ({n}, m)")
    if initial is not None:
        initial = _array("initial", initial, (2,), f"shape ({n}, m)")
        m = initial.shape[1] if m is None else m
        _check("initial", initial, (n, m), f"shape ({n}, {m})")
    if m is None:
        raise InputError("forcing", "an array when initial is None (nothing to propagate)",
                         "None")
    Gu = None
    if K is not None:
        if Fu is None:
            raise InputError("Fu", f"shape ({N}, {n}, nu) when K is given", "None")
        Fu = _array("Fu", Fu, (3,), f"shape ({N}, {n}, nu)")
        nu = Fu.shape[2]
        _check("Fu", Fu, (N, n, nu), f"shape ({N}, {n}, nu)")
        K = _array("K", K, (3,), f"shape ({N}, {nu}, {n})")
        _check("K", K, (N, nu, n), f"shape ({N}, {nu}, {n})")
        Gu = np.empty((N, nu, m))
    G = np.empty((N + 1, n, m))
    G[0] = 0.0 if initial is None else initial
    _recursion(Fx, forcing, Fu, K, G, Gu)
    return G, Gu


def compute_psi(Fx: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """Ψ_k = ∂x_k/∂x_0 for k = 0..N (eq. 17). Returns (N+1, ndx, ndx).

    :func:`propagate` with ``initial=I``, open loop, no forcing (unchecked hot path).
    """
    N, n, _ = Fx.shape
    psi = np.empty((N + 1, n, n)) if out is None else out
    psi[0] = np.eye(n)
    _recursion(Fx, None, None, None, psi, None)
    return psi


def compute_pi_theta(Fx, Fu, Fp, K=None):
    """Π_k = ∂x_k/∂p (k = 0..N) and Θ_k = ∂u_k/∂p (k = 0..N-1), eq. 18-20.

    ``K=None`` is the open-loop plan (K = 0, Θ = 0). Returns ``(Pi, Theta)`` of shapes
    (N+1, ndx, npar) and (N, nu, npar). :func:`propagate` with ``forcing=Fp`` (unchecked
    hot path; Θ is zeros rather than None for the open-loop plan).
    """
    N, n, _ = Fx.shape
    nu, npar = Fu.shape[2], Fp.shape[2]
    Pi = np.empty((N + 1, n, npar))
    Theta = np.zeros((N, nu, npar))
    Pi[0] = 0.0
    _recursion(Fx, Fp, Fu, K, Pi, Theta)
    return Pi, Theta


def _pi_theta_fits(Fx, Fu, Fp, K, Sp) -> bool:
    """Arrays whose shapes the compiled Π/Θ kernel can index safely (else NumPy runs);
    ``Sp`` None: not checked (no parameters to propagate)."""
    if not (type(Fx) is np.ndarray and type(Fu) is np.ndarray and type(Fp) is np.ndarray
            and Fx.ndim == 3 and Fu.ndim == 3 and Fp.ndim == 3):
        return False
    N, n, n2 = Fx.shape
    N1, n1, nu = Fu.shape
    N2, n3, m = Fp.shape
    return (n2 == n == n1 == n3 and N1 == N == N2
            and (Sp is None or (type(Sp) is np.ndarray and Sp.shape == (m, m)))
            and (K is None or (type(K) is np.ndarray and K.shape == (N, nu, n))))


def pi_theta_covariance(Fx, Fu, Fp, K, Sp):
    """``(Π, Θ, Π_k Σ^p Π_kᵀ, Θ_k Σ^p Θ_kᵀ)``: :func:`compute_pi_theta` and the two
    :func:`sandwich` es of eq. 21-22 (the Parameters source); one compiled call over the
    horizon when the kernels are active, the same products in the same order."""
    nb = fast()
    if nb is not None and type(Sp) is np.ndarray and _pi_theta_fits(Fx, Fu, Fp, K, Sp):
        N, n, nu, npar = Fx.shape[0], Fx.shape[1], Fu.shape[2], Fp.shape[2]
        Pi, Theta = np.empty((N + 1, n, npar)), np.empty((N, nu, npar))  # (the kernel writes
        Sx, Su = np.empty((N + 1, n, n)), np.empty((N, nu, nu))  # every entry)
        closed = K is not None
        nb.pi_theta_covariance(_c(Fx), _c(Fu), _c(Fp), _c(K) if closed else _NONE3, closed,
                               _c(Sp), Pi, Theta, Sx, Su)
        return Pi, Theta, Sx, Su
    Pi, Theta = compute_pi_theta(Fx, Fu, Fp, K)
    return Pi, Theta, sandwich(Pi, Sp), sandwich(Theta, Sp)


def propagate_covariance(Fx: np.ndarray, S0: np.ndarray | None = None,
                         SQ: np.ndarray | None = None) -> np.ndarray:
    """``Σ_0 = S0`` (default 0), ``Σ_{k+1} = F_{x,k} Σ_k F_{x,k}ᵀ + Σ^Q`` (default no Σ^Q).

    With ``SQ`` None this is ``Ψ_k S0 Ψ_kᵀ`` (eq. 17, 21) without forming Ψ: the same to
    rounding, one product pair per knot. Returns (N+1, ndx, ndx).
    """
    N, n, _ = Fx.shape
    out = np.empty((N + 1, n, n))
    out[0] = 0.0 if S0 is None else S0
    add = SQ is not None
    nb = fast()
    if nb is not None and Fx.shape[2] == n and (not add or getattr(SQ, "shape", None) == (n, n)):
        nb.propagate_covariance(_c(Fx), _c(SQ) if add else _NONE2, add, out)
        return out
    for k in range(N):
        out[k + 1] = Fx[k] @ out[k] @ Fx[k].T
        if add:
            out[k + 1] += SQ
    return out


def propagate_noise(Fx: np.ndarray, SQ: np.ndarray) -> np.ndarray:
    """Covariance of accumulated additive process noise, Σ^Q_{k+1} = F_x Σ^Q_k F_xᵀ + Σ^Q.

    Exact for linear dynamics; the paper's cruder ``k Σ^Q`` is :func:`accumulate_noise`.
    Returns (N+1, ndx, ndx) with Σ^Q_0 = 0 (:func:`propagate_covariance` from zero).
    """
    return propagate_covariance(Fx, None, SQ)


def paper_covariances(Fx, Fu, Fp, K, S0=None, Sp=None, SQ=None, last=0):
    """The paper's three covariance terms in one compiled call, each as its own function
    computes it (the same bits): ``Ψ_k S0 Ψ_kᵀ`` (:func:`propagate_covariance`), the
    parameters' ``(Π Σ^p Πᵀ, Θ Σ^p Θᵀ)`` (:func:`pi_theta_covariance`) and the accumulated
    noise (:func:`propagate_noise`), for those of ``S0``, ``Sp``, ``SQ`` given.

    Returns ``(estimate, (Sx, Su) of the parameters, noise, total, ok)`` with None for the
    terms not asked for: ``total`` is the state terms' sum, the one of ``last`` (1 the
    estimate, 2 the parameters, 4 the noise) added last, the others first (the term itself
    when it is the only one; None for several without ``last``), ``ok`` whether every term
    is finite with a non-negative diagonal (:func:`superr.kernels.total.first_failing`'s
    test). None when the kernels are off or a shape does not fit (then call those
    functions)."""
    nb = fast()
    if nb is None or not _pi_theta_fits(Fx, Fu, Fp, K, Sp):
        return None
    N, n = Fx.shape[0], Fx.shape[1]
    if ((S0 is not None and getattr(S0, "shape", None) != (n, n))
            or (SQ is not None and getattr(SQ, "shape", None) != (n, n))):
        return None
    E = np.empty
    est = _NONE3 if S0 is None else E((N + 1, n, n))
    if Sp is None:
        Sxp = Sup = _NONE3
    else:
        nu = Fu.shape[2]
        Sxp, Sup = E((N + 1, n, n)), E((N, nu, nu))
    noise = _NONE3 if SQ is None else E((N + 1, n, n))
    which = (S0 is not None) | (Sp is not None) << 1 | (SQ is not None) << 2
    many = which & (which - 1)  # two or three terms: their sum is a new array
    total = E((N + 1, n, n)) if many and last & which else None
    ok = nb.paper_covariances(which, _c(Fx), _c(Fu), _c(Fp), _NONE3 if K is None else _c(K),
                          K is not None, _NONE2 if S0 is None else _c(S0), est,
                          _NONE2 if Sp is None else _c(Sp), Sxp, Sup,
                          _NONE2 if SQ is None else _c(SQ), noise,
                          0 if total is None else last, _NONE3 if total is None else total)
    est, noise = (None if S0 is None else est), (None if SQ is None else noise)
    if not many:  # one term is its own total
        total = est if which == 1 else Sxp if which == 2 else noise
    return est, None if Sp is None else (Sxp, Sup), noise, total, ok


def accumulate_noise(N: int, SQ: np.ndarray) -> np.ndarray:
    """The paper's process-noise term ``k Σ^Q`` for k = 0..N (Sec. IV)."""
    return np.arange(N + 1)[:, None, None] * SQ[None]


def sandwich(M: np.ndarray, S: np.ndarray) -> np.ndarray:
    """Batched ``M_k S M_kᵀ`` for stacked ``M`` (n, a, b) and one ``S`` (b, b)."""
    nb = fast()
    if (nb is not None and type(M) is np.ndarray and type(S) is np.ndarray and M.ndim == 3
            and S.shape == (M.shape[2], M.shape[2])):  # else NumPy says what is wrong
        out = np.empty((M.shape[0], M.shape[1], M.shape[1]))
        nb.sandwich(_c(M), _c(S), out)
        return out
    return np.matmul(np.matmul(M, S), np.swapaxes(M, 1, 2))


def cross_covariance(Psi: np.ndarray, Pi: np.ndarray, Sxp: np.ndarray) -> np.ndarray:
    """The state covariance's cross term of correlated state and parameter errors,
    ``Ψ_k Σ^{xp} Π_kᵀ + Π_k Σ^{px} Ψ_kᵀ`` (N+1, ndx, ndx), for ``Psi`` (N+1, ndx, ndx),
    ``Pi`` (N+1, ndx, npar) and ``Sxp`` (ndx, npar) = Cov(δx_0, δp).

    With it, δx_k = Ψ_k δx_0 + Π_k δp has the covariance
    ``Ψ Σ^x_0 Ψᵀ + Π Σ^p Πᵀ + Ψ Σ^{xp} Πᵀ + Π Σ^{px} Ψᵀ`` (eq. 21 with ``Π_0 ≠ 0``-style
    correlation: zero when the errors are independent). Not PSD on its own."""
    C = np.matmul(np.matmul(Psi, Sxp), np.swapaxes(Pi, 1, 2))
    return C + np.swapaxes(C, 1, 2)
