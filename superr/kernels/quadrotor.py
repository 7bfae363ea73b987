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


# -- RK4 with its Jacobians ------------------------------------------------------------------------
# quad_rk4 keeps all its scratch in one flat buffer at constant offsets: LLVM then sees that no two
# blocks alias, keeps small blocks in registers and vectorises the chain across columns. A Jacobian
# block has 16 columns, those of [δx, u, p] from 6 on: [δθ 0:3 | δω 3:6 | (zero) 6:8 | u 8:12 |
# m 12 | r 13:16]. The columns δc, δv of every stage's G are constant and handled in closed form.
_OG = 0      # G (12, 16): rows [ċ 0:3 | v̇ 3:6 | θ̇ 6:9 | ω̇ 9:12]
_OGS = 192   # Gsum (12, 16)
_OH = 384    # ∂v̇ of the current stage (3, 16), R Yb
_OW = 432    # ∂ω̇ of the current stage (3, 16): δθ fixed per call, δω per stage, u, p per knot
_OYB = 480   # Yb of the current stage (3, 16): u, m columns per knot, the others per stage
_OYI = 528   # Yb's δθ columns (per call) and r columns (per knot) before the stage's terms
_OYA = 576   # Ya (3, 16): δω columns per stage, u, p per knot
_OR0 = 624   # R(q) of the knot (3, 3)
_OR = 633    # R of the stage (3, 3)
_OE = 642    # exp(d_θ) of the stage (3, 3)
_OJR = 651   # its right Jacobian (3, 3)
_OS = 660    # skew(Jω) (3, 3)
_OS2 = 669   # skew(ω) (3, 3)
_OSR = 678   # skew(r) (3, 3)
_ODW = 687   # ∂W/∂u (4, 4)
_OET = 703   # Eᵀ − I (3, 3)
_NWK = 712


@jit(inline=True)
def _skew_wk(a0, a1, a2, wk, o):
    wk[o] = 0.0
    wk[o + 1] = -a2
    wk[o + 2] = a1
    wk[o + 3] = a2
    wk[o + 4] = 0.0
    wk[o + 5] = -a0
    wk[o + 6] = -a1
    wk[o + 7] = a0
    wk[o + 8] = 0.0


@jit(inline=True)
def _sub_skew_wk(wk, o, a0, a1, a2):
    """``Y[:, c:c+3] -= skew(a)`` of a (3, 16) block, ``o`` the offset of ``Y[0, c]``."""
    wk[o + 1] += a2
    wk[o + 2] -= a1
    wk[o + 16] -= a2
    wk[o + 18] += a0
    wk[o + 32] += a1
    wk[o + 33] -= a0


@jit(inline=True)
def _exp_wk(p0, p1, p2, t2, ch, ah, wk, jac):
    """rodrigues_into's ``E`` (at ``_OE``) and, if ``jac``, ``Jr`` (at ``_OJR``) from its
    ``θ²``, ``cos h`` and ``sin h / h``."""
    A = ah * ch
    B = 0.5 * ah * ah
    K01, K02, K12 = -p2, p1, -p0
    k200 = p0 * p0 - t2
    k211 = p1 * p1 - t2
    k222 = p2 * p2 - t2
    k201 = p0 * p1
    k202 = p0 * p2
    k212 = p1 * p2
    wk[_OE] = 1.0 + B * k200
    wk[_OE + 4] = 1.0 + B * k211
    wk[_OE + 8] = 1.0 + B * k222
    wk[_OE + 1] = A * K01 + B * k201
    wk[_OE + 3] = -A * K01 + B * k201
    wk[_OE + 2] = A * K02 + B * k202
    wk[_OE + 6] = -A * K02 + B * k202
    wk[_OE + 5] = A * K12 + B * k212
    wk[_OE + 7] = -A * K12 + B * k212
    if jac:
        C = (1.0 - A) / max(t2, 1e-300)
        wk[_OJR] = 1.0 + C * k200
        wk[_OJR + 4] = 1.0 + C * k211
        wk[_OJR + 8] = 1.0 + C * k222
        wk[_OJR + 1] = -B * K01 + C * k201
        wk[_OJR + 3] = B * K01 + C * k201
        wk[_OJR + 2] = -B * K02 + C * k202
        wk[_OJR + 6] = B * K02 + C * k202
        wk[_OJR + 5] = -B * K12 + C * k212
        wk[_OJR + 7] = B * K12 + C * k212
        for i in range(3):
            for j in range(3):
                wk[_OET + 3 * i + j] = wk[_OE + 3 * j + i] - (1.0 if i == j else 0.0)


@jit
def quad_rk4(xs, us, p, dt, mixs, mix, J, Jinv, grav, xnext, Fx, Fu, Fp, jac):
    """RK4 of the quadrotor at every knot: ``xnext`` (n, 13) and, if ``jac``, ``Fx``
    (n, 12, 12), ``Fu`` (n, 12, 4), ``Fp`` (n, 12, 4) (QuadrotorModel._rk4).

    The stage Jacobians ``H`` (QuadrotorDynamics.batch's non-zero blocks: ``∂v̇`` and ``∂ω̇``
    over ``[δθ, δω, u, p]``) are chained right after each stage, and the parts of them that
    do not depend on the stage (``u``, ``p`` columns of ``∂ω̇``, ``u``, ``m`` columns of ``Yb``)
    are computed once per knot; every entry keeps the reference's operations in their order."""
    n = xs.shape[0]
    wk = np.zeros(_NWK)
    m, r0, r1, r2 = p[0], p[1], p[2], p[3]
    J00, J01, J02 = J[0, 0], J[0, 1], J[0, 2]
    J10, J11, J12 = J[1, 0], J[1, 1], J[1, 2]
    J20, J21, J22 = J[2, 0], J[2, 1], J[2, 2]
    I00, I01, I02 = Jinv[0, 0], Jinv[0, 1], Jinv[0, 2]
    I10, I11, I12 = Jinv[1, 0], Jinv[1, 1], Jinv[1, 2]
    I20, I21, I22 = Jinv[2, 0], Jinv[2, 1], Jinv[2, 2]
    g0, g1, g2 = grav[0], grav[1], grav[2]
    h6 = dt / 6.0
    if jac:
        _skew_wk(r0, r1, r2, wk, _OSR)
        # Ya's δθ columns are zero: ∂ω̇/∂δθ = Jinv 0 and Yb's δθ part skew(r) of it
        for j in range(3):
            for i in range(3):
                wk[_OW + 16 * i + j] = Jinv[i, 0] * 0.0 + Jinv[i, 1] * 0.0 + Jinv[i, 2] * 0.0
            dd0, dd1, dd2 = wk[_OW + j], wk[_OW + 16 + j], wk[_OW + 32 + j]
            wk[_OYI + j] = -r2 * dd1 + r1 * dd2
            wk[_OYI + 16 + j] = r2 * dd0 - r0 * dd2
            wk[_OYI + 32 + j] = -r1 * dd0 + r0 * dd1
        # constant columns of F: δc identity, δv (Gsum there is 6 I on ċ, zero elsewhere)
        zc = h6 * 0.0
        oc = h6 * 6.0
        one = zc + 1.0
    for kn in range(n):
        u0, u1, u2, u3 = us[kn, 0], us[kn, 1], us[kn, 2], us[kn, 3]
        q0, q1, q2, q3 = u0 * u0, u1 * u1, u2 * u2, u3 * u3
        W0 = (((0.0 + q0 * mixs[0, 0]) + q1 * mixs[0, 1]) + q2 * mixs[0, 2]) + q3 * mixs[0, 3]
        W1 = (((0.0 + q0 * mixs[1, 0]) + q1 * mixs[1, 1]) + q2 * mixs[1, 2]) + q3 * mixs[1, 3]
        W2 = (((0.0 + q0 * mixs[2, 0]) + q1 * mixs[2, 1]) + q2 * mixs[2, 2]) + q3 * mixs[2, 3]
        W3 = (((0.0 + q0 * mixs[3, 0]) + q1 * mixs[3, 1]) + q2 * mixs[3, 2]) + q3 * mixs[3, 3]
        T = W0
        Tm = T / m
        if jac:
            for i in range(4):
                for j in range(4):
                    wk[_ODW + 4 * i + j] = mix[i, j] * (us[kn, j] / 1800.0)
            for j in range(4):
                wk[_OYA + 8 + j] = wk[_ODW + 4 + j] - r1 * wk[_ODW + j]
                wk[_OYA + 24 + j] = wk[_ODW + 8 + j] - (-r0) * wk[_ODW + j]
                wk[_OYA + 40 + j] = wk[_ODW + 12 + j]
            wk[_OYA + 29] = T  # Ya[1, 11]
            wk[_OYA + 14] = -T  # Ya[0, 12]
            for c in range(8, 16):
                ya0, ya1, ya2 = wk[_OYA + c], wk[_OYA + 16 + c], wk[_OYA + 32 + c]
                dd0 = I00 * ya0 + I01 * ya1 + I02 * ya2
                dd1 = I10 * ya0 + I11 * ya1 + I12 * ya2
                dd2 = I20 * ya0 + I21 * ya1 + I22 * ya2
                wk[_OW + c] = dd0
                wk[_OW + 16 + c] = dd1
                wk[_OW + 32 + c] = dd2
                wk[_OYB + c] = -r2 * dd1 + r1 * dd2
                wk[_OYB + 16 + c] = r2 * dd0 - r0 * dd2
                wk[_OYB + 32 + c] = -r1 * dd0 + r0 * dd1
            for j in range(4):
                wk[_OYB + 40 + j] += wk[_ODW + j] / m
            wk[_OYB + 44] -= T / m ** 2
            for c in range(13, 16):
                for i in range(3):
                    wk[_OYI + 16 * i + c] = wk[_OYB + 16 * i + c]
        qw, qx, qy, qz = xs[kn, 6], xs[kn, 7], xs[kn, 8], xs[kn, 9]
        wk[_OR0] = qw * qw + qx * qx - qy * qy - qz * qz
        wk[_OR0 + 1] = 2.0 * (qx * qy - qw * qz)
        wk[_OR0 + 2] = 2.0 * (qx * qz + qw * qy)
        wk[_OR0 + 3] = 2.0 * (qx * qy + qw * qz)
        wk[_OR0 + 4] = qw * qw - qx * qx + qy * qy - qz * qz
        wk[_OR0 + 5] = 2.0 * (qy * qz - qw * qx)
        wk[_OR0 + 6] = 2.0 * (qx * qz - qw * qy)
        wk[_OR0 + 7] = 2.0 * (qy * qz + qw * qx)
        wk[_OR0 + 8] = qw * qw - qx * qx - qy * qy + qz * qz
        # the previous stage's ẋ (3:12) and the running Σ w_s k_s
        k3 = k4 = k5 = k6 = k7 = k8 = k9 = k10 = k11 = 0.0
        s0 = s1 = s2 = s3 = s4 = s5 = s6 = s7 = s8 = s9 = s10 = s11 = 0.0
        for s in range(4):
            c = 0.0
            if s == 0:
                for i in range(9):
                    wk[_OR + i] = wk[_OR0 + i]
                v0, v1, v2 = xs[kn, 3], xs[kn, 4], xs[kn, 5]
                w0, w1, w2 = xs[kn, 10], xs[kn, 11], xs[kn, 12]
            else:
                c = 0.5 * dt if s < 3 else 1.0 * dt
                d3, d4, d5 = c * k3, c * k4, c * k5
                d6, d7, d8 = c * k6, c * k7, c * k8
                d9, d10, d11 = c * k9, c * k10, c * k11
                t2 = d6 * d6 + d7 * d7 + d8 * d8
                h = 0.5 * max(math.sqrt(t2), 1e-12)
                ch = math.cos(h)
                ah = math.sin(h) / h
                _exp_wk(d6, d7, d8, t2, ch, ah, wk, jac)
                for i in range(3):
                    for j in range(3):
                        wk[_OR + 3 * i + j] = (wk[_OR0 + 3 * i] * wk[_OE + j]
                                               + wk[_OR0 + 3 * i + 1] * wk[_OE + 3 + j]
                                               + wk[_OR0 + 3 * i + 2] * wk[_OE + 6 + j])
                v0, v1, v2 = xs[kn, 3] + d3, xs[kn, 4] + d4, xs[kn, 5] + d5
                w0, w1, w2 = xs[kn, 10] + d9, xs[kn, 11] + d10, xs[kn, 12] + d11
            # the dynamics (QuadrotorDynamics.batch) at R, v, ω
            Jw0 = J00 * w0 + J01 * w1 + J02 * w2
            Jw1 = J10 * w0 + J11 * w1 + J12 * w2
            Jw2 = J20 * w0 + J21 * w1 + J22 * w2
            e0 = W1 - T * r1 - (w1 * Jw2 - w2 * Jw1)
            e1 = W2 + T * r0 - (w2 * Jw0 - w0 * Jw2)
            e2 = W3 - (w0 * Jw1 - w1 * Jw0)
            wd0 = I00 * e0 + I01 * e1 + I02 * e2
            wd1 = I10 * e0 + I11 * e1 + I12 * e2
            wd2 = I20 * e0 + I21 * e1 + I22 * e2
            wr0 = w1 * r2 - w2 * r1
            wr1 = w2 * r0 - w0 * r2
            wr2 = w0 * r1 - w1 * r0
            b0 = (r1 * wd2 - r2 * wd1) - (w1 * wr2 - w2 * wr1)
            b1 = (r2 * wd0 - r0 * wd2) - (w2 * wr0 - w0 * wr2)
            b2 = (r0 * wd1 - r1 * wd0) - (w0 * wr1 - w1 * wr0) + Tm
            k3 = g0 + (wk[_OR] * b0 + wk[_OR + 1] * b1 + wk[_OR + 2] * b2)
            k4 = g1 + (wk[_OR + 3] * b0 + wk[_OR + 4] * b1 + wk[_OR + 5] * b2)
            k5 = g2 + (wk[_OR + 6] * b0 + wk[_OR + 7] * b1 + wk[_OR + 8] * b2)
            k6, k7, k8 = w0, w1, w2
            k9, k10, k11 = wd0, wd1, wd2
            if s == 0:
                s0, s1, s2, s3, s4, s5 = v0, v1, v2, k3, k4, k5
                s6, s7, s8, s9, s10, s11 = k6, k7, k8, k9, k10, k11
            elif s < 3:
                s0, s1, s2 = s0 + 2.0 * v0, s1 + 2.0 * v1, s2 + 2.0 * v2
                s3, s4, s5 = s3 + 2.0 * k3, s4 + 2.0 * k4, s5 + 2.0 * k5
                s6, s7, s8 = s6 + 2.0 * k6, s7 + 2.0 * k7, s8 + 2.0 * k8
                s9, s10, s11 = s9 + 2.0 * k9, s10 + 2.0 * k10, s11 + 2.0 * k11
            else:
                s0, s1, s2, s3, s4, s5 = s0 + v0, s1 + v1, s2 + v2, s3 + k3, s4 + k4, s5 + k5
                s6, s7, s8 = s6 + k6, s7 + k7, s8 + k8
                s9, s10, s11 = s9 + k9, s10 + k10, s11 + k11
            if not jac:
                continue
            # the stage's Jacobian H: ∂ω̇ over δω, then Yb and ∂v̇ = R Yb
            _skew_wk(Jw0, Jw1, Jw2, wk, _OS)
            _skew_wk(w0, w1, w2, wk, _OS2)
            for i in range(3):
                for j in range(3):
                    wk[_OYA + 16 * i + 3 + j] = wk[_OS + 3 * i + j] - (
                        wk[_OS2 + 3 * i] * J[0, j] + wk[_OS2 + 3 * i + 1] * J[1, j]
                        + wk[_OS2 + 3 * i + 2] * J[2, j])
            for j in range(3, 6):
                ya0, ya1, ya2 = wk[_OYA + j], wk[_OYA + 16 + j], wk[_OYA + 32 + j]
                dd0 = I00 * ya0 + I01 * ya1 + I02 * ya2
                dd1 = I10 * ya0 + I11 * ya1 + I12 * ya2
                dd2 = I20 * ya0 + I21 * ya1 + I22 * ya2
                wk[_OW + j] = dd0
                wk[_OW + 16 + j] = dd1
                wk[_OW + 32 + j] = dd2
                wk[_OYB + j] = -r2 * dd1 + r1 * dd2
                wk[_OYB + 16 + j] = r2 * dd0 - r0 * dd2
                wk[_OYB + 32 + j] = -r1 * dd0 + r0 * dd1
            for i in range(3):
                for j in range(3):
                    wk[_OYB + 16 * i + j] = wk[_OYI + 16 * i + j]
                    wk[_OYB + 16 * i + 13 + j] = wk[_OYI + 16 * i + 13 + j]
            _sub_skew_wk(wk, _OYB, b0, b1, b2)
            for i in range(3):
                for j in range(3):
                    wk[_OYB + 16 * i + 3 + j] += (wk[_OS2 + 3 * i] * wk[_OSR + j]
                                                  + wk[_OS2 + 3 * i + 1] * wk[_OSR + 3 + j]
                                                  + wk[_OS2 + 3 * i + 2] * wk[_OSR + 6 + j])
                    wk[_OYB + 16 * i + 13 + j] -= (wk[_OS2 + 3 * i] * wk[_OS2 + j]
                                                   + wk[_OS2 + 3 * i + 1] * wk[_OS2 + 3 + j]
                                                   + wk[_OS2 + 3 * i + 2] * wk[_OS2 + 6 + j])
            _sub_skew_wk(wk, _OYB + 3, -wr0, -wr1, -wr2)
            _sub_skew_wk(wk, _OYB + 13, wd0, wd1, wd2)
            R00, R01, R02 = wk[_OR], wk[_OR + 1], wk[_OR + 2]
            R10, R11, R12 = wk[_OR + 3], wk[_OR + 4], wk[_OR + 5]
            R20, R21, R22 = wk[_OR + 6], wk[_OR + 7], wk[_OR + 8]
            for c_ in range(16):
                y0, y1, y2 = wk[_OYB + c_], wk[_OYB + 16 + c_], wk[_OYB + 32 + c_]
                wk[_OH + c_] = R00 * y0 + R01 * y1 + R02 * y2
                wk[_OH + 16 + c_] = R10 * y0 + R11 * y1 + R12 * y2
                wk[_OH + 32 + c_] = R20 * y0 + R21 * y1 + R22 * y2
            if s == 0:
                # G = H_0 with the identity rows θ̇ = ω (ċ = v lives in the constant columns)
                for c_ in range(16):
                    for i in range(3):
                        wk[_OG + 16 * i + c_] = 0.0
                        wk[_OG + 48 + 16 * i + c_] = wk[_OH + 16 * i + c_]
                        wk[_OG + 96 + 16 * i + c_] = 1.0 if c_ == 3 + i else 0.0
                        wk[_OG + 144 + 16 * i + c_] = wk[_OW + 16 * i + c_]
                for i in range(192):
                    wk[_OGS + i] = wk[_OG + i]
                continue
            # chain the previous stage: Dx = [I, 0] + c G (rotation rows through Jr, + Eᵀ − I),
            # G = H Dx (+ H's u, p columns), Gsum += wg G
            wg = 2.0 if s < 3 else 1.0
            Jr00, Jr01, Jr02 = wk[_OJR], wk[_OJR + 1], wk[_OJR + 2]
            Jr10, Jr11, Jr12 = wk[_OJR + 3], wk[_OJR + 4], wk[_OJR + 5]
            Jr20, Jr21, Jr22 = wk[_OJR + 6], wk[_OJR + 7], wk[_OJR + 8]
            H00, H01, H02 = wk[_OH], wk[_OH + 1], wk[_OH + 2]
            H03, H04, H05 = wk[_OH + 3], wk[_OH + 4], wk[_OH + 5]
            H10, H11, H12 = wk[_OH + 16], wk[_OH + 17], wk[_OH + 18]
            H13, H14, H15 = wk[_OH + 19], wk[_OH + 20], wk[_OH + 21]
            H20, H21, H22 = wk[_OH + 32], wk[_OH + 33], wk[_OH + 34]
            H23, H24, H25 = wk[_OH + 35], wk[_OH + 36], wk[_OH + 37]
            M03, M04, M05 = wk[_OW + 3], wk[_OW + 4], wk[_OW + 5]
            M13, M14, M15 = wk[_OW + 19], wk[_OW + 20], wk[_OW + 21]
            M23, M24, M25 = wk[_OW + 35], wk[_OW + 36], wk[_OW + 37]
            for c_ in range(16):
                t0 = c * wk[_OG + 96 + c_]
                t1 = c * wk[_OG + 112 + c_]
                t2 = c * wk[_OG + 128 + c_]
                a0 = Jr00 * t0 + Jr01 * t1 + Jr02 * t2
                a1 = Jr10 * t0 + Jr11 * t1 + Jr12 * t2
                a2 = Jr20 * t0 + Jr21 * t1 + Jr22 * t2
                e0 = c * wk[_OG + 144 + c_]
                e1 = c * wk[_OG + 160 + c_]
                e2 = c * wk[_OG + 176 + c_]
                if c_ < 8:
                    if c_ == 0:
                        a0 += 1.0
                    if c_ == 1:
                        a1 += 1.0
                    if c_ == 2:
                        a2 += 1.0
                    if c_ < 3:
                        a0 += wk[_OET + c_]
                        a1 += wk[_OET + 3 + c_]
                        a2 += wk[_OET + 6 + c_]
                    if c_ == 3:
                        e0 += 1.0
                    if c_ == 4:
                        e1 += 1.0
                    if c_ == 5:
                        e2 += 1.0
                cv0 = c * wk[_OG + 48 + c_]
                cv1 = c * wk[_OG + 64 + c_]
                cv2 = c * wk[_OG + 80 + c_]
                y0 = 0.0
                y0 += H00 * a0
                y0 += H01 * a1
                y0 += H02 * a2
                y0 += H03 * e0
                y0 += H04 * e1
                y0 += H05 * e2
                y1 = 0.0
                y1 += H10 * a0
                y1 += H11 * a1
                y1 += H12 * a2
                y1 += H13 * e0
                y1 += H14 * e1
                y1 += H15 * e2
                y2 = 0.0
                y2 += H20 * a0
                y2 += H21 * a1
                y2 += H22 * a2
                y2 += H23 * e0
                y2 += H24 * e1
                y2 += H25 * e2
                # ∂ω̇/∂δθ is zero: the sum is +0 until its δω terms
                z0 = 0.0
                z0 += M03 * e0
                z0 += M04 * e1
                z0 += M05 * e2
                z1 = 0.0
                z1 += M13 * e0
                z1 += M14 * e1
                z1 += M15 * e2
                z2 = 0.0
                z2 += M23 * e0
                z2 += M24 * e1
                z2 += M25 * e2
                if c_ >= 8:
                    y0 += wk[_OH + c_]
                    y1 += wk[_OH + 16 + c_]
                    y2 += wk[_OH + 32 + c_]
                    z0 += wk[_OW + c_]
                    z1 += wk[_OW + 16 + c_]
                    z2 += wk[_OW + 32 + c_]
                wk[_OG + c_] = cv0
                wk[_OG + 16 + c_] = cv1
                wk[_OG + 32 + c_] = cv2
                wk[_OG + 48 + c_] = y0
                wk[_OG + 64 + c_] = y1
                wk[_OG + 80 + c_] = y2
                wk[_OG + 96 + c_] = e0
                wk[_OG + 112 + c_] = e1
                wk[_OG + 128 + c_] = e2
                wk[_OG + 144 + c_] = z0
                wk[_OG + 160 + c_] = z1
                wk[_OG + 176 + c_] = z2
                for i in range(12):
                    wk[_OGS + 16 * i + c_] += wg * wk[_OG + 16 * i + c_]
        # x ⊕ dt/6 Σ w_s k_s (_integrate_one), sharing exp's sin and cos with the Jacobian
        dx6, dx7, dx8 = h6 * s6, h6 * s7, h6 * s8
        xnext[kn, 0] = xs[kn, 0] + h6 * s0
        xnext[kn, 1] = xs[kn, 1] + h6 * s1
        xnext[kn, 2] = xs[kn, 2] + h6 * s2
        xnext[kn, 3] = xs[kn, 3] + h6 * s3
        xnext[kn, 4] = xs[kn, 4] + h6 * s4
        xnext[kn, 5] = xs[kn, 5] + h6 * s5
        t2 = dx6 * dx6 + dx7 * dx7 + dx8 * dx8
        h = 0.5 * max(math.sqrt(t2), 1e-12)
        ch = math.cos(h)
        sh = math.sin(h) / h
        ahq = 0.5 * sh
        bx, by, bz = ahq * dx6, ahq * dx7, ahq * dx8
        qw2 = qw * ch - qx * bx - qy * by - qz * bz
        qx2 = qx * ch + qw * bx - qz * by + qy * bz
        qy2 = qy * ch + qz * bx + qw * by - qx * bz
        qz2 = qz * ch - qy * bx + qx * by + qw * bz
        nrm = math.sqrt(qw2 * qw2 + qx2 * qx2 + qy2 * qy2 + qz2 * qz2)
        xnext[kn, 6] = qw2 / nrm
        xnext[kn, 7] = qx2 / nrm
        xnext[kn, 8] = qy2 / nrm
        xnext[kn, 9] = qz2 / nrm
        xnext[kn, 10] = xs[kn, 10] + h6 * s9
        xnext[kn, 11] = xs[kn, 11] + h6 * s10
        xnext[kn, 12] = xs[kn, 12] + h6 * s11
        if not jac:
            continue
        # F = [I, 0] + dt/6 Gsum, rotation rows through Jr and + Eᵀ − I of the step
        _exp_wk(dx6, dx7, dx8, t2, ch, sh, wk, True)
        for i in range(12):
            for j in range(6):
                Fx[kn, i, j] = 0.0
        for i in range(3):
            Fx[kn, i, i] = 1.0
            for j in range(3):
                Fx[kn, i, 3 + j] = oc if i == j else zc
                Fx[kn, 3 + i, 3 + j] = one if i == j else zc
                Fx[kn, 6 + i, 3 + j] = zc
                Fx[kn, 9 + i, 3 + j] = zc
        Jr00, Jr01, Jr02 = wk[_OJR], wk[_OJR + 1], wk[_OJR + 2]
        Jr10, Jr11, Jr12 = wk[_OJR + 3], wk[_OJR + 4], wk[_OJR + 5]
        Jr20, Jr21, Jr22 = wk[_OJR + 6], wk[_OJR + 7], wk[_OJR + 8]
        for c_ in range(16):
            t0 = h6 * wk[_OGS + 96 + c_]
            t1 = h6 * wk[_OGS + 112 + c_]
            t2 = h6 * wk[_OGS + 128 + c_]
            a0 = Jr00 * t0 + Jr01 * t1 + Jr02 * t2
            a1 = Jr10 * t0 + Jr11 * t1 + Jr12 * t2
            a2 = Jr20 * t0 + Jr21 * t1 + Jr22 * t2
            e0 = h6 * wk[_OGS + 144 + c_]
            e1 = h6 * wk[_OGS + 160 + c_]
            e2 = h6 * wk[_OGS + 176 + c_]
            if c_ < 8:
                if c_ == 0:
                    a0 += 1.0
                if c_ == 1:
                    a1 += 1.0
                if c_ == 2:
                    a2 += 1.0
                if c_ < 3:
                    a0 += wk[_OET + c_]
                    a1 += wk[_OET + 3 + c_]
                    a2 += wk[_OET + 6 + c_]
                if c_ == 3:
                    e0 += 1.0
                if c_ == 4:
                    e1 += 1.0
                if c_ == 5:
                    e2 += 1.0
            for i in range(6):
                wk[_OG + 16 * i + c_] = h6 * wk[_OGS + 16 * i + c_]
            wk[_OG + 96 + c_] = a0
            wk[_OG + 112 + c_] = a1
            wk[_OG + 128 + c_] = a2
            wk[_OG + 144 + c_] = e0
            wk[_OG + 160 + c_] = e1
            wk[_OG + 176 + c_] = e2
        for i in range(12):
            for j in range(6):
                Fx[kn, i, 6 + j] = wk[_OG + 16 * i + j]
            for j in range(4):
                Fu[kn, i, j] = wk[_OG + 16 * i + 8 + j]
                Fp[kn, i, j] = wk[_OG + 16 * i + 12 + j]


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


@jit(inline=True)
def _log_rows(X0, i0, X1, i1):
    """``log(q0* ⊗ q1)`` (shortest rotation) of rows ``X0[i0]``, ``X1[i1]`` (_log_rel)."""
    aw, ax, ay, az = X0[i0, 6], -X0[i0, 7], -X0[i0, 8], -X0[i0, 9]
    bw, bx, by, bz = X1[i1, 6], X1[i1, 7], X1[i1, 8], X1[i1, 9]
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
def _wrow(W, k, i, r0, r1, r2, r3, r4, r5, r6, r7, r8, r9, r10, r11):
    """``(W_k r)_i``, summed from +0 in column order."""
    s = 0.0
    s += W[k, i, 0] * r0
    s += W[k, i, 1] * r1
    s += W[k, i, 2] * r2
    s += W[k, i, 3] * r3
    s += W[k, i, 4] * r4
    s += W[k, i, 5] * r5
    s += W[k, i, 6] * r6
    s += W[k, i, 7] * r7
    s += W[k, i, 8] * r8
    s += W[k, i, 9] * r9
    s += W[k, i, 10] * r10
    s += W[k, i, 11] * r11
    return s


@jit(inline=True)
def _hrow(W, k, i, L00, L01, L02, L10, L11, L12, L20, L21, L22, Hxx):
    """Row ``i`` (not 6:9) of ``Hxx_k = 2 M``: ``2 W_k`` but for ``2 W_k[i, 6:9] Jl``."""
    w6, w7, w8 = W[k, i, 6], W[k, i, 7], W[k, i, 8]
    for j in range(6):
        Hxx[k, i, j] = 2.0 * W[k, i, j]
    Hxx[k, i, 6] = 2.0 * (w6 * L00 + w7 * L10 + w8 * L20)
    Hxx[k, i, 7] = 2.0 * (w6 * L01 + w7 * L11 + w8 * L21)
    Hxx[k, i, 8] = 2.0 * (w6 * L02 + w7 * L12 + w8 * L22)
    for j in range(9, 12):
        Hxx[k, i, j] = 2.0 * W[k, i, j]


@jit
def so3_gauss_newton(x_ref, xs, W, gx, Hxx):
    """Gauss-Newton model of ``Σ r_kᵀ W_k r_k``, ``r_k = x_k ⊖ x_ref,k``: ``gx = 2 Jᵀ W r``,
    ``Hxx = 2 Jᵀ W J`` with ``J = ∂r/∂x_k`` (identity but for its rotation block).

    Per knot, in scalars: ``M = W J`` differs from ``W`` in its columns 6:9 only, so
    ``Hxx = 2 M`` is written straight from ``W`` but there and in rows 6:9 (``2 Jlᵀ M[6:9]``);
    nothing is allocated."""
    for k in range(xs.shape[0]):
        r0 = xs[k, 0] - x_ref[k, 0]
        r1 = xs[k, 1] - x_ref[k, 1]
        r2 = xs[k, 2] - x_ref[k, 2]
        r3 = xs[k, 3] - x_ref[k, 3]
        r4 = xs[k, 4] - x_ref[k, 4]
        r5 = xs[k, 5] - x_ref[k, 5]
        p0, p1, p2 = _log_rows(x_ref, k, xs, k)
        r9 = xs[k, 10] - x_ref[k, 10]
        r10 = xs[k, 11] - x_ref[k, 11]
        r11 = xs[k, 12] - x_ref[k, 12]
        # Jl = Jr⁻¹(φ) (_jlog_into)
        t2 = p0 * p0 + p1 * p1 + p2 * p2
        t = math.sqrt(t2)
        if t < 1e-4:
            c = 1.0 / 12.0 + t2 / 720.0
        else:
            c = 1.0 / t ** 2 - (1.0 + math.cos(t)) / (2.0 * t * math.sin(t))
        L00 = 1.0 + c * (p0 * p0 - t2)
        L11 = 1.0 + c * (p1 * p1 - t2)
        L22 = 1.0 + c * (p2 * p2 - t2)
        L01 = -0.5 * p2 + c * (p0 * p1)
        L10 = 0.5 * p2 + c * (p0 * p1)
        L02 = 0.5 * p1 + c * (p0 * p2)
        L20 = -0.5 * p1 + c * (p0 * p2)
        L12 = -0.5 * p0 + c * (p1 * p2)
        L21 = 0.5 * p0 + c * (p1 * p2)
        # gx = 2 W r, rows 6:9 through Jlᵀ
        for i in range(6):
            gx[k, i] = 2.0 * _wrow(W, k, i, r0, r1, r2, r3, r4, r5, p0, p1, p2, r9, r10, r11)
        for i in range(9, 12):
            gx[k, i] = 2.0 * _wrow(W, k, i, r0, r1, r2, r3, r4, r5, p0, p1, p2, r9, r10, r11)
        s6 = _wrow(W, k, 6, r0, r1, r2, r3, r4, r5, p0, p1, p2, r9, r10, r11)
        s7 = _wrow(W, k, 7, r0, r1, r2, r3, r4, r5, p0, p1, p2, r9, r10, r11)
        s8 = _wrow(W, k, 8, r0, r1, r2, r3, r4, r5, p0, p1, p2, r9, r10, r11)
        gx[k, 6] = 2.0 * (L00 * s6 + L10 * s7 + L20 * s8)
        gx[k, 7] = 2.0 * (L01 * s6 + L11 * s7 + L21 * s8)
        gx[k, 8] = 2.0 * (L02 * s6 + L12 * s7 + L22 * s8)
        # M[6:9, 6:9] = W[6:9, 6:9] Jl
        w6, w7, w8 = W[k, 6, 6], W[k, 6, 7], W[k, 6, 8]
        m00 = w6 * L00 + w7 * L10 + w8 * L20
        m01 = w6 * L01 + w7 * L11 + w8 * L21
        m02 = w6 * L02 + w7 * L12 + w8 * L22
        w6, w7, w8 = W[k, 7, 6], W[k, 7, 7], W[k, 7, 8]
        m10 = w6 * L00 + w7 * L10 + w8 * L20
        m11 = w6 * L01 + w7 * L11 + w8 * L21
        m12 = w6 * L02 + w7 * L12 + w8 * L22
        w6, w7, w8 = W[k, 8, 6], W[k, 8, 7], W[k, 8, 8]
        m20 = w6 * L00 + w7 * L10 + w8 * L20
        m21 = w6 * L01 + w7 * L11 + w8 * L21
        m22 = w6 * L02 + w7 * L12 + w8 * L22
        # rows of Hxx but 6:9: 2 W, columns 6:9 2 W[:, 6:9] Jl
        for i in range(6):
            _hrow(W, k, i, L00, L01, L02, L10, L11, L12, L20, L21, L22, Hxx)
        for i in range(9, 12):
            _hrow(W, k, i, L00, L01, L02, L10, L11, L12, L20, L21, L22, Hxx)
        # rows 6:9: 2 Jlᵀ M[6:9]
        for j in range(6):
            a6, a7, a8 = W[k, 6, j], W[k, 7, j], W[k, 8, j]
            Hxx[k, 6, j] = 2.0 * (L00 * a6 + L10 * a7 + L20 * a8)
            Hxx[k, 7, j] = 2.0 * (L01 * a6 + L11 * a7 + L21 * a8)
            Hxx[k, 8, j] = 2.0 * (L02 * a6 + L12 * a7 + L22 * a8)
        Hxx[k, 6, 6] = 2.0 * (L00 * m00 + L10 * m10 + L20 * m20)
        Hxx[k, 7, 6] = 2.0 * (L01 * m00 + L11 * m10 + L21 * m20)
        Hxx[k, 8, 6] = 2.0 * (L02 * m00 + L12 * m10 + L22 * m20)
        Hxx[k, 6, 7] = 2.0 * (L00 * m01 + L10 * m11 + L20 * m21)
        Hxx[k, 7, 7] = 2.0 * (L01 * m01 + L11 * m11 + L21 * m21)
        Hxx[k, 8, 7] = 2.0 * (L02 * m01 + L12 * m11 + L22 * m21)
        Hxx[k, 6, 8] = 2.0 * (L00 * m02 + L10 * m12 + L20 * m22)
        Hxx[k, 7, 8] = 2.0 * (L01 * m02 + L11 * m12 + L21 * m22)
        Hxx[k, 8, 8] = 2.0 * (L02 * m02 + L12 * m12 + L22 * m22)
        for j in range(9, 12):
            a6, a7, a8 = W[k, 6, j], W[k, 7, j], W[k, 8, j]
            Hxx[k, 6, j] = 2.0 * (L00 * a6 + L10 * a7 + L20 * a8)
            Hxx[k, 7, j] = 2.0 * (L01 * a6 + L11 * a7 + L21 * a8)
            Hxx[k, 8, j] = 2.0 * (L02 * a6 + L12 * a7 + L22 * a8)
