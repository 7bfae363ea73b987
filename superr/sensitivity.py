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
"""

from __future__ import annotations

import numpy as np


def compute_psi(Fx: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """Ψ_k = ∂x_k/∂x_0 for k = 0..N (eq. 17). Returns (N+1, ndx, ndx)."""
    N, n, _ = Fx.shape
    psi = np.empty((N + 1, n, n)) if out is None else out
    psi[0] = np.eye(n)
    for k in range(N):
        np.matmul(Fx[k], psi[k], out=psi[k + 1])
    return psi


def compute_pi_theta(Fx, Fu, Fp, K=None):
    """Π_k = ∂x_k/∂p (k = 0..N) and Θ_k = ∂u_k/∂p (k = 0..N-1), eq. 18-20.

    ``K=None`` is the open-loop plan (K = 0, Θ = 0). Returns ``(Pi, Theta)`` of shapes
    (N+1, ndx, npar) and (N, nu, npar).
    """
    N, n, _ = Fx.shape
    nu, npar = Fu.shape[2], Fp.shape[2]
    Pi = np.empty((N + 1, n, npar))
    Theta = np.zeros((N, nu, npar))
    Pi[0] = 0.0
    if K is None:
        for k in range(N):
            Pi[k + 1] = Fx[k] @ Pi[k] + Fp[k]
        return Pi, Theta
    for k in range(N):
        np.matmul(K[k], Pi[k], out=Theta[k])
        Pi[k + 1] = Fx[k] @ Pi[k] + Fu[k] @ Theta[k] + Fp[k]
    return Pi, Theta


def propagate_noise(Fx: np.ndarray, SQ: np.ndarray) -> np.ndarray:
    """Covariance of accumulated additive process noise, Σ^Q_{k+1} = F_x Σ^Q_k F_xᵀ + Σ^Q.

    Exact for linear dynamics; the paper's cruder ``k Σ^Q`` is :func:`accumulate_noise`.
    Returns (N+1, ndx, ndx) with Σ^Q_0 = 0.
    """
    N, n, _ = Fx.shape
    out = np.empty((N + 1, n, n))
    out[0] = 0.0
    for k in range(N):
        out[k + 1] = Fx[k] @ out[k] @ Fx[k].T + SQ
    return out


def accumulate_noise(N: int, SQ: np.ndarray) -> np.ndarray:
    """The paper's process-noise term ``k Σ^Q`` for k = 0..N (Sec. IV)."""
    return np.arange(N + 1)[:, None, None] * SQ[None]


def sandwich(M: np.ndarray, S: np.ndarray) -> np.ndarray:
    """Batched ``M_k S M_kᵀ`` for stacked ``M`` (n, a, b) and one ``S`` (b, b)."""
    return np.matmul(np.matmul(M, S), np.swapaxes(M, 1, 2))
