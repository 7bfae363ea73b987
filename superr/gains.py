"""COMPUTEGAINS: feedback gains ``K_k = ∂u_k/∂x_k`` from the LQ approximation at a solution.

A backward Riccati recursion on the QP's Hessian and the linearised dynamics:

.. math::
    Q_{xx} = H_{xx,k} + F_x^T V F_x,\\ Q_{uu} = H_{uu,k} + F_u^T V F_u,\\ Q_{ux} = F_u^T V F_x

``K_k = −Q_{uu}^{-1} Q_{ux}`` where no input-dependent constraint is active. Active rows
``C_x δx + C_u δu = 0`` of input constraints (bounds at their limit, detected from the QP's
multipliers) are kept active in the tail problem, so the gain is the sensitivity of the
constrained optimum (a saturated rotor does not respond):

.. math::
    \\begin{bmatrix} Q_{uu} & C_u^T \\\\ C_u & 0 \\end{bmatrix}
    \\begin{bmatrix} K \\\\ M \\end{bmatrix} = -\\begin{bmatrix} Q_{ux} \\\\ C_x \\end{bmatrix}

Active *state* constraints are not imposed on the tail problem (Gauss-Newton Hessian, no
constraint curvature): a documented approximation, exact for input-constrained LQ problems.
"""

from __future__ import annotations

import numpy as np


def compute_gains(Fx, Fu, Hxx, Huu, active=None, reg: float = 1e-9) -> np.ndarray:
    """Gains (N, nu, ndx). ``active[k]`` is ``None`` or ``(Cx (a, ndx), Cu (a, nu))``."""
    N, ndx, nu = Fu.shape
    K = np.zeros((N, nu, ndx))
    V = Hxx[N].copy()
    eye = reg * np.eye(nu)
    for k in range(N - 1, -1, -1):
        A, B = Fx[k], Fu[k]
        VA, VB = V @ A, V @ B
        Qxx = Hxx[k] + A.T @ VA
        Quu = Huu[k] + B.T @ VB + eye
        Qux = B.T @ VA
        act = None if active is None else active[k]
        if act is None or len(act[1]) == 0:
            Kk = -np.linalg.solve(Quu, Qux)
            K[k] = Kk
            V = Qxx + Qux.T @ Kk  # Quu K + Qux = 0 at the unconstrained optimum
            V = 0.5 * (V + V.T)
            continue
        else:
            Cx, Cu = act
            a = Cu.shape[0]
            KKT = np.zeros((nu + a, nu + a))
            KKT[:nu, :nu] = Quu
            KKT[:nu, nu:] = Cu.T
            KKT[nu:, :nu] = Cu
            rhs = -np.vstack([Qux, Cx])
            sol = np.linalg.lstsq(KKT, rhs, rcond=None)[0]
            Kk = sol[:nu]
        K[k] = Kk
        V = Qxx + Qux.T @ Kk + Kk.T @ Qux + Kk.T @ Quu @ Kk
        V = 0.5 * (V + V.T)
    return K


def active_input_rows(problem, lin, duals, tol: float = 1e-6):
    """Per-knot active rows ``(Cx, Cu)`` of input-dependent constraints from QP multipliers."""
    N = problem.N
    rows = [([], []) for _ in range(N)]
    for c, ks, cv, z in zip(problem.constraints, problem.knots, lin.cons, duals):
        if not c.uses_input or z is None:
            continue
        scale = max(1.0, float(np.max(np.abs(z), initial=0.0)))
        for j, k in enumerate(ks):
            on = np.nonzero(z[j] > tol * scale)[0]
            if on.size:
                rows[k][0].append(cv.Gx[j, on])
                rows[k][1].append(cv.Gu[j, on])
    out = []
    for cx, cu in rows:
        out.append(None if not cu else (np.vstack(cx), np.vstack(cu)))
    return out
