"""The compiled twin of :class:`superr.actions.rigid.StateQuadrotor`: the state manifold
R³ × R³ × SO(3) × R³'s ``⊕``, ``⊖``, their Jacobians, interpolation, the MPC's shift and the
Gauss-Newton model of a cost on ``x ⊖ x_ref``, row-wise over the knots.

State ``[c, v, q (w, x, y, z), ω]`` (13), tangent ``[δc, δv, δθ, δω]`` (12), ``δθ`` in the body
frame; the formulas are those of :mod:`superr.actions.rigid`, per row in scalars.
"""

from __future__ import annotations

import math

import numpy as np

from ._jit import jit


@jit(inline=True)
def rodrigues_into(p0, p1, p2, E, Jr, jac):
    """``exp(φ)`` into E and (if ``jac``) the right Jacobian into Jr (rigid._rodrigues)."""
    t2 = p0 * p0 + p1 * p1 + p2 * p2
    h = 0.5 * max(math.sqrt(t2), 1e-12)
    ch = math.cos(h)
    ah = math.sin(h) / h
    A = ah * ch
    B = 0.5 * ah * ah
    # K = skew(φ), K2 = φφᵀ − θ² I
    K01, K02, K12 = -p2, p1, -p0
    k200 = p0 * p0 - t2
    k211 = p1 * p1 - t2
    k222 = p2 * p2 - t2
    k201 = p0 * p1
    k202 = p0 * p2
    k212 = p1 * p2
    E[0, 0] = 1.0 + B * k200
    E[1, 1] = 1.0 + B * k211
    E[2, 2] = 1.0 + B * k222
    E[0, 1] = A * K01 + B * k201
    E[1, 0] = -A * K01 + B * k201
    E[0, 2] = A * K02 + B * k202
    E[2, 0] = -A * K02 + B * k202
    E[1, 2] = A * K12 + B * k212
    E[2, 1] = -A * K12 + B * k212
    if jac:
        C = (1.0 - A) / max(t2, 1e-300)
        Jr[0, 0] = 1.0 + C * k200
        Jr[1, 1] = 1.0 + C * k211
        Jr[2, 2] = 1.0 + C * k222
        Jr[0, 1] = -B * K01 + C * k201
        Jr[1, 0] = B * K01 + C * k201
        Jr[0, 2] = -B * K02 + C * k202
        Jr[2, 0] = B * K02 + C * k202
        Jr[1, 2] = -B * K12 + C * k212
        Jr[2, 1] = B * K12 + C * k212



@jit
def _integrate_one(x, dx, out):
    for i in range(6):
        out[i] = x[i] + dx[i]
    p0, p1, p2 = dx[6], dx[7], dx[8]
    t2 = p0 * p0 + p1 * p1 + p2 * p2
    h = 0.5 * max(math.sqrt(t2), 1e-12)
    ch = math.cos(h)
    ah = 0.5 * (math.sin(h) / h)
    bw, bx, by, bz = ch, ah * p0, ah * p1, ah * p2
    aw, ax, ay, az = x[6], x[7], x[8], x[9]
    qw = aw * bw - ax * bx - ay * by - az * bz
    qx = ax * bw + aw * bx - az * by + ay * bz
    qy = ay * bw + az * bx + aw * by - ax * bz
    qz = az * bw - ay * bx + ax * by + aw * bz
    nrm = math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
    out[6], out[7], out[8], out[9] = qw / nrm, qx / nrm, qy / nrm, qz / nrm
    for i in range(3):
        out[10 + i] = x[10 + i] + dx[9 + i]


@jit
def so3_integrate(xs, dxs, out):
    """``x ⊕ dx`` row-wise (StateQuadrotor.integrate_batch)."""
    for k in range(xs.shape[0]):
        _integrate_one(xs[k], dxs[k], out[k])


@jit
def _log_rel(x0, x1):
    """``log(q0* ⊗ q1)`` (shortest rotation) as a rotation vector."""
    aw, ax, ay, az = x0[6], -x0[7], -x0[8], -x0[9]
    bw, bx, by, bz = x1[6], x1[7], x1[8], x1[9]
    qw = aw * bw - ax * bx - ay * by - az * bz
    qx = ax * bw + aw * bx - az * by + ay * bz
    qy = ay * bw + az * bx + aw * by - ax * bz
    qz = az * bw - ay * bx + ax * by + aw * bz
    if qw < 0:
        qw, qx, qy, qz = -qw, -qx, -qy, -qz
    n = max(math.sqrt(qx * qx + qy * qy + qz * qz), 1e-300)
    f = 2.0 * math.atan2(n, qw) / n
    return f * qx, f * qy, f * qz


@jit(inline=True)
def _scaled_difference(x0, x1, w, d):
    """``d = w (x1 ⊖ x0)`` (12) of two states (13)."""
    for i in range(6):
        d[i] = w * (x1[i] - x0[i])
    r0, r1, r2 = _log_rel(x0, x1)
    d[6], d[7], d[8] = w * r0, w * r1, w * r2
    for i in range(3):
        d[9 + i] = w * (x1[10 + i] - x0[10 + i])


@jit
def so3_difference(x0s, x1s, out):
    """``x1 ⊖ x0`` row-wise (StateQuadrotor.difference_batch)."""
    for k in range(x0s.shape[0]):
        _scaled_difference(x0s[k], x1s[k], 1.0, out[k])


@jit
def so3_interpolate(xs, j, j1, a, out):
    """``x_j ⊕ a (x_{j1} ⊖ x_j)`` row-wise for knot indices ``j``, ``j1`` into ``xs`` and
    weights ``a`` (StateAbstract.interpolate_batch: so3_difference, scaled, so3_integrate)."""
    d = np.empty(12)
    n = xs.shape[0]
    for k in range(out.shape[0]):
        if j[k] < 0 or j[k] >= n or j1[k] < 0 or j1[k] >= n:
            raise IndexError("knot index out of range of the states")
        x0 = xs[j[k]]
        _scaled_difference(x0, xs[j1[k]], a[k], d)
        _integrate_one(x0, d, out[k])


@jit
def so3_shift(xs, f, Fx, Fu, x_lin, du, j, j1, a, out):
    """The MPC's shift in one pass (superr.ShootingProblem.shift with a linearisation):
    the state past the horizon ``f ⊕ (F_x (x_N ⊖ x̄_N) + F_u du)``, then
    ``e_j ⊕ a (e_{j1} ⊖ e_j)`` row-wise over ``e = [xs; that state]`` (so3_difference,
    so3_integrate, so3_interpolate)."""
    n = xs.shape[0]
    d = np.empty(12)
    dx = np.empty(12)
    last = np.empty(13)
    _scaled_difference(x_lin, xs[n - 1], 1.0, d)
    for i in range(12):
        s = 0.0
        for m in range(12):
            s += Fx[i, m] * d[m]
        t = 0.0
        for m in range(Fu.shape[1]):
            t += Fu[i, m] * du[m]
        dx[i] = s + t
    _integrate_one(f, dx, last)
    for k in range(out.shape[0]):
        if j[k] < 0 or j[k] > n or j1[k] < 0 or j1[k] > n:
            raise IndexError("knot index out of range of the states")
        x0 = last if j[k] == n else xs[j[k]]
        _scaled_difference(x0, last if j1[k] == n else xs[j1[k]], a[k], d)
        _integrate_one(x0, d, out[k])


@jit
def _jlog_into(p0, p1, p2, Jl):
    """``Jr⁻¹(φ) = I + K/2 + c K²`` (StateQuadrotor.Jdifference_batch)."""
    t2 = p0 * p0 + p1 * p1 + p2 * p2
    t = math.sqrt(t2)
    if t < 1e-4:
        c = 1.0 / 12.0 + t2 / 720.0
    else:
        c = 1.0 / t ** 2 - (1.0 + math.cos(t)) / (2.0 * t * math.sin(t))
    # K² = φφᵀ − θ² I
    Jl[0, 0] = 1.0 + c * (p0 * p0 - t2)
    Jl[1, 1] = 1.0 + c * (p1 * p1 - t2)
    Jl[2, 2] = 1.0 + c * (p2 * p2 - t2)
    Jl[0, 1] = -0.5 * p2 + c * (p0 * p1)
    Jl[1, 0] = 0.5 * p2 + c * (p0 * p1)
    Jl[0, 2] = 0.5 * p1 + c * (p0 * p2)
    Jl[2, 0] = -0.5 * p1 + c * (p0 * p2)
    Jl[1, 2] = -0.5 * p0 + c * (p1 * p2)
    Jl[2, 1] = 0.5 * p0 + c * (p1 * p2)


@jit
def so3_jdifference(x0s, x1s, J0, J1):
    """Stacked ``(∂/∂x0, ∂/∂x1)`` of ``x1 ⊖ x0`` (n, 12, 12) each."""
    Jl = np.empty((3, 3))
    E = np.empty((3, 3))
    for k in range(x0s.shape[0]):
        p0, p1, p2 = _log_rel(x0s[k], x1s[k])
        _jlog_into(p0, p1, p2, Jl)
        rodrigues_into(p0, p1, p2, E, E, False)
        J0[k] = 0.0
        J1[k] = 0.0
        for i in range(12):
            J0[k, i, i] = -1.0
            J1[k, i, i] = 1.0
        for i in range(3):
            for j in range(3):
                J1[k, 6 + i, 6 + j] = Jl[i, j]
                J0[k, 6 + i, 6 + j] = -(Jl[i, 0] * E[j, 0] + Jl[i, 1] * E[j, 1]
                                        + Jl[i, 2] * E[j, 2])




@jit
def so3_gauss_newton(x_ref, xs, W, gx, Hxx):
    """Gauss-Newton model of ``Σ r_kᵀ W_k r_k``, ``r_k = x_k ⊖ x_ref,k``: ``gx = 2 Jᵀ W r``,
    ``Hxx = 2 Jᵀ W J`` with ``J = ∂r/∂x_k`` (identity but for its rotation block ``Jl =
    Jr⁻¹(φ)``) (superr.costs.QuadraticCost.quadratic on StateQuadrotor).

    Per knot: ``2 W J`` differs from ``2 W`` in its columns 6:9 only (``2 W[:, 6:9] Jl``),
    and ``Jᵀ (2 W J)`` from ``2 W J`` in its rows 6:9 only (``Jlᵀ`` times them)."""
    r = np.empty(12)
    L = np.empty((3, 3))
    for k in range(xs.shape[0]):
        _scaled_difference(x_ref[k], xs[k], 1.0, r)
        _jlog_into(r[6], r[7], r[8], L)
        for i in range(12):
            s = 0.0
            for j in range(12):
                s += W[k, i, j] * r[j]
                Hxx[k, i, j] = 2.0 * W[k, i, j]
            gx[k, i] = 2.0 * s
            w6, w7, w8 = W[k, i, 6], W[k, i, 7], W[k, i, 8]
            for c in range(3):
                Hxx[k, i, 6 + c] = 2.0 * (w6 * L[0, c] + w7 * L[1, c] + w8 * L[2, c])
        g6, g7, g8 = gx[k, 6], gx[k, 7], gx[k, 8]
        for a in range(3):
            gx[k, 6 + a] = L[0, a] * g6 + L[1, a] * g7 + L[2, a] * g8
        for j in range(12):
            h6, h7, h8 = Hxx[k, 6, j], Hxx[k, 7, j], Hxx[k, 8, j]
            for a in range(3):
                Hxx[k, 6 + a, j] = L[0, a] * h6 + L[1, a] * h7 + L[2, a] * h8
