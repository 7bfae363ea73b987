"""The compiled twin of :meth:`superr.actions.linear.LinearToyModel.calc_diff_batch`: the toy's
Euler step with its constant Jacobians, row-wise over the knots."""

from __future__ import annotations

from ._jit import jit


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
