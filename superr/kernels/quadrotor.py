"""numba kernels of the quadrotor: RK4 with its Jacobians over all knots, SO(3) state helpers.

The NumPy reference is :meth:`superr.actions.quadrotor.QuadrotorDynamics.batch`,
:meth:`superr.actions.quadrotor.QuadrotorModel._rk4` and
:class:`superr.actions.rigid.StateQuadrotor`; these kernels are the same formulas written
per knot, with the Jacobian chain restricted to its non-zero blocks (a stage's ``∂ẋ`` has
identity rows for ``ċ = v``, ``θ̇ = ω`` and non-zero columns ``δθ, δω, u, p`` only).
State ``[c, v, q (w, x, y, z), ω]`` (13), tangent ``[δc, δv, δθ, δω]`` (12).
"""

from __future__ import annotations

import math

import numpy as np

from ._jit import jit


@jit
def quat_to_rot_into(w, x, y, z, R):
    """``(L(q) R(q)ᵀ)[1:, 1:]`` of a quaternion (w, x, y, z) into R (3, 3)."""
    R[0, 0] = w * w + x * x - y * y - z * z
    R[0, 1] = 2.0 * (x * y - w * z)
    R[0, 2] = 2.0 * (x * z + w * y)
    R[1, 0] = 2.0 * (x * y + w * z)
    R[1, 1] = w * w - x * x + y * y - z * z
    R[1, 2] = 2.0 * (y * z - w * x)
    R[2, 0] = 2.0 * (x * z - w * y)
    R[2, 1] = 2.0 * (y * z + w * x)
    R[2, 2] = w * w - x * x - y * y + z * z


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
def _skew_into(a0, a1, a2, S):
    S[0, 0] = 0.0
    S[0, 1] = -a2
    S[0, 2] = a1
    S[1, 0] = a2
    S[1, 1] = 0.0
    S[1, 2] = -a0
    S[2, 0] = -a1
    S[2, 1] = a0
    S[2, 2] = 0.0


@jit(inline=True)
def _sub_skew(Y, c, a0, a1, a2):
    """``Y[:, c:c+3] -= skew(a)`` (off the diagonal: skew's diagonal is zero)."""
    Y[0, c + 1] += a2
    Y[0, c + 2] -= a1
    Y[1, c] -= a2
    Y[1, c + 2] += a0
    Y[2, c] += a1
    Y[2, c + 1] -= a0


@jit(inline=True)
def _stage(R, v0, v1, v2, w, u, p, mixs, mix, J, Jinv, grav, xdot, Hs, jac, wk):
    """One evaluation of the closed-form dynamics (QuadrotorDynamics.batch) at ``R, v, ω``.

    Fills ``xdot`` (12) and, if ``jac``, ``Hs`` (6, 14): rows 0:3 ``R ∂b``, rows 3:6 ``∂ω̇``
    over columns ``[δθ 0:3 | δω 3:6 | u 6:10 | m 10 | r 11:14]``. ``wk`` is scratch (>= 80).
    """
    m, r0, r1, r2 = p[0], p[1], p[2], p[3]
    w0, w1, w2 = w[0], w[1], w[2]
    Wv = wk[0:4]
    for i in range(4):
        s = 0.0
        for j in range(4):
            s += (u[j] * u[j]) * mixs[i, j]
        Wv[i] = s
    T = Wv[0]
    Jw0 = J[0, 0] * w0 + J[0, 1] * w1 + J[0, 2] * w2
    Jw1 = J[1, 0] * w0 + J[1, 1] * w1 + J[1, 2] * w2
    Jw2 = J[2, 0] * w0 + J[2, 1] * w1 + J[2, 2] * w2
    # e = τ − T (r × e_z) − ω × Jω ; r × e_z = (r1, −r0, 0)
    e0 = Wv[1] - T * r1 - (w1 * Jw2 - w2 * Jw1)
    e1 = Wv[2] + T * r0 - (w2 * Jw0 - w0 * Jw2)
    e2 = Wv[3] - (w0 * Jw1 - w1 * Jw0)
    wd0 = Jinv[0, 0] * e0 + Jinv[0, 1] * e1 + Jinv[0, 2] * e2
    wd1 = Jinv[1, 0] * e0 + Jinv[1, 1] * e1 + Jinv[1, 2] * e2
    wd2 = Jinv[2, 0] * e0 + Jinv[2, 1] * e1 + Jinv[2, 2] * e2
    # ω × r
    wr0 = w1 * r2 - w2 * r1
    wr1 = w2 * r0 - w0 * r2
    wr2 = w0 * r1 - w1 * r0
    # b = r × ω̇ − ω × (ω × r) + (0, 0, T/m)
    b0 = (r1 * wd2 - r2 * wd1) - (w1 * wr2 - w2 * wr1)
    b1 = (r2 * wd0 - r0 * wd2) - (w2 * wr0 - w0 * wr2)
    b2 = (r0 * wd1 - r1 * wd0) - (w0 * wr1 - w1 * wr0) + T / m
    xdot[0], xdot[1], xdot[2] = v0, v1, v2
    for i in range(3):
        xdot[3 + i] = grav[i] + (R[i, 0] * b0 + R[i, 1] * b1 + R[i, 2] * b2)
    xdot[6], xdot[7], xdot[8] = w0, w1, w2
    xdot[9], xdot[10], xdot[11] = wd0, wd1, wd2
    if not jac:
        return
    dW = wk[4:20].reshape((4, 4))
    for i in range(4):
        for j in range(4):
            dW[i, j] = mix[i, j] * (u[j] / 1800.0)
    Ya = wk[20:62].reshape((3, 14))
    Ya[:] = 0.0
    S = wk[62:71].reshape((3, 3))
    S2 = wk[71:80].reshape((3, 3))
    # Ya[:, 3:6] = skew(Jω) − skew(ω) J
    _skew_into(Jw0, Jw1, Jw2, S)
    _skew_into(w0, w1, w2, S2)
    for i in range(3):
        for j in range(3):
            Ya[i, 3 + j] = S[i, j] - (S2[i, 0] * J[0, j] + S2[i, 1] * J[1, j]
                                      + S2[i, 2] * J[2, j])
    rz0, rz1 = r1, -r0
    for j in range(4):
        Ya[0, 6 + j] = dW[1, j] - rz0 * dW[0, j]
        Ya[1, 6 + j] = dW[2, j] - rz1 * dW[0, j]
        Ya[2, 6 + j] = dW[3, j]
    # T skew(e_z) = T [[0, −1, 0], [1, 0, 0], [0, 0, 0]]
    Ya[0, 12] = -T
    Ya[1, 11] = T
    dwd = Hs[3:6]
    for i in range(3):
        for j in range(14):
            dwd[i, j] = Jinv[i, 0] * Ya[0, j] + Jinv[i, 1] * Ya[1, j] + Jinv[i, 2] * Ya[2, j]
    Yb = Ya  # reuse: Yb = skew(r) ∂ω̇ (Ya is no longer needed)
    for j in range(14):
        Yb[0, j] = -r2 * dwd[1, j] + r1 * dwd[2, j]
        Yb[1, j] = r2 * dwd[0, j] - r0 * dwd[2, j]
        Yb[2, j] = -r1 * dwd[0, j] + r0 * dwd[1, j]
    _sub_skew(Yb, 0, b0, b1, b2)  # ∂(R b)/∂δθ = −R skew(b)
    # + skew(ω × r) + skew(ω) skew(r) on δω; − (skew(ω̇) + skew(ω)²) on r
    _skew_into(r0, r1, r2, S)
    for i in range(3):
        for j in range(3):
            Yb[i, 3 + j] += (S2[i, 0] * S[0, j] + S2[i, 1] * S[1, j] + S2[i, 2] * S[2, j])
            Yb[i, 11 + j] -= (S2[i, 0] * S2[0, j] + S2[i, 1] * S2[1, j] + S2[i, 2] * S2[2, j])
    _sub_skew(Yb, 3, -wr0, -wr1, -wr2)  # + skew(ω × r) on δω
    _sub_skew(Yb, 11, wd0, wd1, wd2)
    for j in range(4):
        Yb[2, 6 + j] += dW[0, j] / m
    Yb[2, 10] -= T / m ** 2
    for i in range(3):
        for j in range(14):
            Hs[i, j] = R[i, 0] * Yb[0, j] + R[i, 1] * Yb[1, j] + R[i, 2] * Yb[2, j]


@jit(inline=True)
def _chain(G, Dx, Jr, Et, c):
    """``Dx = [I, 0] + c G`` with the rotation rows mapped by ``Jr`` and ``Eᵀ − I`` added.

    Columns 0:3 (``δc``) of ``G`` are zero (nothing depends on the position), so those of
    ``Dx`` are the identity's; columns 3:6 (``δv``) of ``G`` are zero but in rows 0:3
    (``ċ = v``), so the rotation rows of ``Dx`` stay zero there."""
    for j in range(3):
        for i in range(12):
            Dx[i, j] = 0.0
        Dx[j, j] = 1.0
    for i in range(12):
        for j in range(3, 20):
            Dx[i, j] = c * G[i, j]
    for j in range(6, 20):
        a0, a1, a2 = Dx[6, j], Dx[7, j], Dx[8, j]
        for i in range(3):
            Dx[6 + i, j] = Jr[i, 0] * a0 + Jr[i, 1] * a1 + Jr[i, 2] * a2
    for i in range(3, 12):
        Dx[i, i] += 1.0
    for i in range(3):
        for j in range(3):
            Dx[6 + i, 6 + j] += Et[i, j]


@jit
def quad_rk4(xs, us, p, dt, mixs, mix, J, Jinv, grav, xnext, Fx, Fu, Fp, jac):
    """RK4 of the quadrotor at every knot: ``xnext`` (n, 13) and, if ``jac``, ``Fx``
    (n, 12, 12), ``Fu`` (n, 12, 4), ``Fp`` (n, 12, 4) (QuadrotorModel._rk4)."""
    n = xs.shape[0]
    R0 = np.empty((3, 3))
    Rs = np.empty((3, 3))
    E = np.empty((4, 3, 3))
    Jr = np.empty((4, 3, 3))
    Et = np.empty((3, 3))
    k = np.empty((4, 12))
    d = np.empty((4, 12))
    Hs = np.empty((4, 6, 14))
    G = np.zeros((12, 20))
    Gsum = np.zeros((12, 20))
    Dx = np.empty((12, 20))
    vs = np.empty(3)
    ws = np.empty(3)
    wk = np.empty(80)
    cs = (0.5, 0.5, 1.0)
    wg = (2.0, 2.0, 1.0)
    for kn in range(n):
        x = xs[kn]
        u = us[kn]
        quat_to_rot_into(x[6], x[7], x[8], x[9], R0)
        for i in range(3):
            vs[i] = x[3 + i]
            ws[i] = x[10 + i]
        _stage(R0, vs[0], vs[1], vs[2], ws, u, p, mixs, mix, J, Jinv, grav, k[0], Hs[0], jac,
               wk)
        for s in range(3):
            c = cs[s] * dt
            for i in range(12):
                d[s, i] = c * k[s, i]
            rodrigues_into(d[s, 6], d[s, 7], d[s, 8], E[s], Jr[s], jac)
            for i in range(3):
                for j in range(3):
                    Rs[i, j] = R0[i, 0] * E[s, 0, j] + R0[i, 1] * E[s, 1, j] + R0[i, 2] * E[s, 2, j]
            for i in range(3):
                ws[i] = x[10 + i] + d[s, 9 + i]
            _stage(Rs, x[3] + d[s, 3], x[4] + d[s, 4], x[5] + d[s, 5], ws, u, p, mixs, mix, J,
                   Jinv, grav, k[s + 1], Hs[s + 1], jac, wk)
        for i in range(12):
            d[3, i] = dt / 6.0 * (((k[0, i] + 2.0 * k[1, i]) + 2.0 * k[2, i]) + k[3, i])
        _integrate_one(x, d[3], xnext[kn])
        if not jac:
            continue
        rodrigues_into(d[3, 6], d[3, 7], d[3, 8], E[3], Jr[3], True)
        # G = H_0: identity rows ċ = v, θ̇ = ω and the two non-zero row blocks
        G[:] = 0.0
        for i in range(3):
            G[i, 3 + i] = 1.0
            G[6 + i, 9 + i] = 1.0
            for j in range(14):
                G[3 + i, 6 + j] = Hs[0, i, j]
                G[9 + i, 6 + j] = Hs[0, 3 + i, j]
        Gsum[:] = G
        for s in range(3):
            for i in range(3):
                for j in range(3):
                    Et[i, j] = E[s, j, i] - (1.0 if i == j else 0.0)
            _chain(G, Dx, Jr[s], Et, cs[s] * dt)
            H = Hs[s + 1]
            for j in range(3, 6):  # δv: only ċ = v (columns 0:3 stay zero)
                for i in range(3):
                    G[i, j] = Dx[3 + i, j]
                    G[3 + i, j] = 0.0
                    G[6 + i, j] = 0.0
                    G[9 + i, j] = 0.0
            for j in range(6, 20):
                for i in range(3):
                    G[i, j] = Dx[3 + i, j]
                    G[6 + i, j] = Dx[9 + i, j]
                    a = 0.0
                    b = 0.0
                    for q in range(6):
                        a += H[i, q] * Dx[6 + q, j]
                        b += H[3 + i, q] * Dx[6 + q, j]
                    G[3 + i, j] = a
                    G[9 + i, j] = b
            for i in range(3):
                for j in range(8):
                    G[3 + i, 12 + j] += H[i, 6 + j]
                    G[9 + i, 12 + j] += H[3 + i, 6 + j]
            for i in range(12):
                for j in range(3, 20):
                    Gsum[i, j] += wg[s] * G[i, j]
        for i in range(3):
            for j in range(3):
                Et[i, j] = E[3, j, i] - (1.0 if i == j else 0.0)
        _chain(Gsum, Dx, Jr[3], Et, dt / 6.0)
        F = Dx
        for i in range(12):
            for j in range(12):
                Fx[kn, i, j] = F[i, j]
            for j in range(4):
                Fu[kn, i, j] = F[i, 12 + j]
                Fp[kn, i, j] = F[i, 16 + j]


# -- the state manifold R³ × R³ × SO(3) × R³ ------------------------------------------------------
@jit
def _quat_mul(aw, ax, ay, az, bw, bx, by, bz, out):
    out[0] = aw * bw - ax * bx - ay * by - az * bz
    out[1] = ax * bw + aw * bx - az * by + ay * bz
    out[2] = ay * bw + az * bx + aw * by - ax * bz
    out[3] = az * bw - ay * bx + ax * by + aw * bz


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
    ``Hxx = 2 Jᵀ W J`` with ``J = ∂r/∂x_k`` (identity but for its rotation block)."""
    Jl = np.empty((3, 3))
    r = np.empty(12)
    Wr = np.empty(12)
    M = np.empty((12, 12))
    for k in range(xs.shape[0]):
        a, b = x_ref[k], xs[k]
        for i in range(6):
            r[i] = b[i] - a[i]
        r[6], r[7], r[8] = _log_rel(a, b)
        for i in range(3):
            r[9 + i] = b[10 + i] - a[10 + i]
        _jlog_into(r[6], r[7], r[8], Jl)
        Wk = W[k]
        for i in range(12):
            s = 0.0
            for j in range(12):
                s += Wk[i, j] * r[j]
            Wr[i] = s
        for i in range(12):
            gx[k, i] = 2.0 * Wr[i]
        for i in range(3):
            gx[k, 6 + i] = 2.0 * (Jl[0, i] * Wr[6] + Jl[1, i] * Wr[7] + Jl[2, i] * Wr[8])
        # M = W J (columns 6:9 through Jl), then Hxx = 2 Jᵀ M (rows 6:9 through Jlᵀ)
        for i in range(12):
            for j in range(12):
                M[i, j] = Wk[i, j]
            for j in range(3):
                M[i, 6 + j] = Wk[i, 6] * Jl[0, j] + Wk[i, 7] * Jl[1, j] + Wk[i, 8] * Jl[2, j]
        H = Hxx[k]
        for i in range(12):
            for j in range(12):
                H[i, j] = 2.0 * M[i, j]
        for i in range(3):
            for j in range(12):
                H[6 + i, j] = 2.0 * (Jl[0, i] * M[6, j] + Jl[1, i] * M[7, j]
                                     + Jl[2, i] * M[8, j])
