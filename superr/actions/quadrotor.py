"""Quadrotor: a Pinocchio free-flyer rigid body driven by four rotor speeds (MikroKopter values).

Conventions
-----------
- State ``x`` (13) = ``[c, v, q, ω]``: ``c`` position of the geometric centre O (world) [m],
  ``v`` its velocity (world) [m/s], ``q = (qw, qx, qy, qz)`` unit quaternion body → world,
  ``ω`` angular velocity (body) [rad/s].
- Tangent ``dx`` (12) = ``[δc, δv, δθ, δω]``: ``δc, δv`` world, ``δθ`` body
  (``R ⊕ δθ = R exp(δθ)``), ``δω`` body.
  ``ẋ`` = ``[ċ, v̇ (world classical acceleration of O), ω, ω̇]``.
- Parameters ``p = [m, x_m, y_m, z_m]``: mass [kg], CoM offset from O in the body frame [m].
- Inputs ``u``: rotor speeds [rpm], "+" layout, body x forward, thrust along body +z: rotor 1 at
  +x, rotor 2 at +y, rotor 3 at −x, rotor 4 at −y, arm 0.23 m.  Rotors 1, 3 spin counter-clockwise
  seen from above (reaction torque −z on the body), rotors 2, 4 clockwise (+z): Crocoddyl's mixer.
  Thrust and drag torques act at O; gravity acts at the CoM (so an offset makes a gravity torque).

:class:`QuadrotorDynamics` is the Pinocchio reference (ABA, ABA derivatives, torque regressor
for ∂/∂p).  :class:`QuadrotorModel` integrates it by RK4; its ``calc_batch``/``calc_diff_batch``
use a vectorised closed-form Newton–Euler equivalent, checked against Pinocchio by the tests.
"""

from __future__ import annotations

import os

import numpy as np
import pinocchio as pin

from ..exceptions import InputError
from ..kernels import as_c, fast
from .base import (
    DifferentialActionDataAbstract,
    DifferentialActionModelAbstract,
    IntegratedActionModelRK4,
)
from .rigid import _I3, _ROT, StateQuadrotor, _rodrigues, quat_to_rot, skew  # noqa: F401
from .visual import Visual

__all__ = ["StateQuadrotor", "QuadrotorDynamics", "QuadrotorModel", "display_mesh_path",
           "quadrotor_visual"]

_VECH = (np.array([0, 0, 1, 0, 1, 2]), np.array([0, 1, 1, 2, 2, 2]))  # Pinocchio's inertia order


def display_mesh_path() -> str | None:
    """Path of the hector quadrotor mesh (``.dae``) from example-robot-data, or None if missing."""
    try:
        import example_robot_data as erd

        root = erd.getModelPath("hector_description/robots/quadrotor_base.urdf")
    except Exception:  # not installed / not found: visualisation falls back to primitives
        return None
    path = os.path.normpath(os.path.join(root, "hector_description/meshes/quadrotor/"
                                         "quadrotor_base.dae"))
    return path if os.path.isfile(path) else None


def quadrotor_visual(mesh_path=None) -> Visual:
    """The quadrotor's :class:`~superr.actions.visual.Visual`: the hector mesh (``mesh_path``
    None: :func:`display_mesh_path`) or, if it is missing or ``mesh_path`` is False, a
    0.2 m body with four arms and rotor discs at 0.23 m in the "+" layout."""
    path = display_mesh_path() if mesh_path is None else (mesh_path or None)
    if path and os.path.isfile(path):
        return Visual("mesh", mesh_path=path)
    parts = [Visual("box", (0.2, 0.2, 0.06))]
    for ax, ay in QuadrotorDynamics.rotor_axes[:, :2]:
        yaw = np.arctan2(ay, ax)
        q = (np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2))
        a = QuadrotorDynamics.arm  # [m]
        parts.append(Visual("box", (0.26, 0.02, 0.02), color=0x444444,
                            position=(0.5 * a * ax, 0.5 * a * ay, 0.0), quaternion=q))
        parts.append(Visual("cylinder", (0.1, 0.01), opacity=0.8,
                            position=(a * ax, a * ay, 0.04)))
    return Visual("group", parts=tuple(parts))


def _to_pinocchio(x, R):
    """THE boundary: our ``x`` → Pinocchio free-flyer ``q`` (x, y, z, w order) and body ``v``."""
    q = np.concatenate([x[:3], x[7:10], x[6:7]])
    return q, np.concatenate([R.T @ x[3:6], x[10:13]])


class _QuadrotorData(DifferentialActionDataAbstract):
    def __init__(self, model):
        super().__init__(model)
        self.pin_model = model.pin_model.copy()  # its inertia follows p; the model's never does
        self.pin_data = self.pin_model.createData()
        self.p = None


class QuadrotorDynamics(DifferentialActionModelAbstract):
    """Continuous quadrotor dynamics ``ẋ = f_c(x, u, p)`` (conventions: module docstring).

    Parameters
    ----------
    p_nominal : ``[m, x_m, y_m, z_m]`` [kg, m, m, m]; default ``[1.088, 0, 0, 0]``, ``m > 0``.
    """

    parameter_names = ("m", "x_m", "y_m", "z_m")
    arm = 0.23  # [m] centre to rotor axis
    c_f = 5.9e-4  # [N/Hz²] thrust per rotor = c_f w², w in rev/s
    c_t = 1e-5  # [N·m/Hz²] drag torque per rotor = c_t w²
    g = 9.81  # [m/s²]
    J = np.diag([0.015, 0.015, 0.007])  # [kg·m²] inertia about the CoM (body axes)
    rotor_axes = np.array([[1, 0, 0], [0, 1, 0], [-1, 0, 0], [0, -1, 0.0]])  # rotors 1..4
    rotor_spin = np.array([-1.0, 1.0, -1.0, 1.0])  # sign of each rotor's reaction torque on z

    display_mesh_path = staticmethod(display_mesh_path)

    def __init__(self, p_nominal=None):
        p_nominal = (1.088, 0.0, 0.0, 0.0) if p_nominal is None else p_nominal
        super().__init__(StateQuadrotor(), nu=4, npar=4, p_nominal=p_nominal)
        if not self.p_nominal[0] > 0:
            raise InputError("p_nominal", "a positive mass p_nominal[0] [kg]",
                             repr(self.p_nominal[0]))
        self.u_min = 960.0 * np.ones(4)  # [rpm]
        self.u_max = 6000.0 * np.ones(4)  # [rpm]
        self.rotor_positions = self.arm * self.rotor_axes  # [m] body frame, from O
        x_r, y_r = self.rotor_positions[:, 0], self.rotor_positions[:, 1]
        #: (4, 4) [T [N], τx, τy, τz [N·m]] = mix @ w², w rotor speeds [rev/s]; τ = Σ r_i × T_i e_z
        self.mix = np.stack([self.c_f * np.ones(4), self.c_f * y_r, -self.c_f * x_r,
                             self.c_t * self.rotor_spin])
        self.J_inv = np.linalg.inv(self.J)
        self._Sz = skew(np.array([0.0, 0.0, 1.0]))
        self.gravity = np.array([0.0, 0.0, -self.g])  # [m/s²] world
        self.pin_model = pin.Model()
        jid = self.pin_model.addJoint(0, pin.JointModelFreeFlyer(), pin.SE3.Identity(), "base")
        self.pin_model.appendBodyToJoint(jid, self._inertia(self.p_nominal), pin.SE3.Identity())
        self.pin_model.gravity = pin.Motion(self.gravity, np.zeros(3))

    def _inertia(self, p):
        return pin.Inertia(float(p[0]), np.asarray(p[1:4], float), self.J)

    def hover_rpm(self, m=None) -> float:
        """Rotor speed [rpm] at which four equal rotors carry mass ``m`` [kg] (nominal if None)."""
        m = self.p_nominal[0] if m is None else float(m)
        return 60.0 * float(np.sqrt(m * self.g / (4.0 * self.c_f)))

    def hover_input(self, m=None) -> np.ndarray:
        """``u`` (4,) [rpm] of :meth:`hover_rpm` on every rotor."""
        return np.full(4, self.hover_rpm(m))

    def create_data(self):
        """Buffers ``xdot`` (12,), ``fx``, ``fu``, ``fp`` and a private copy of ``pin_model``."""
        return _QuadrotorData(self)

    def _wrench(self, u):
        """Body wrench at O (6,) [N, N·m] of rotor speeds ``u`` [rpm], and its ∂/∂u (6, 4)."""
        tau, dtau = np.zeros(6), np.zeros((6, 4))
        tau[2:] = self.mix @ (u / 60.0) ** 2
        dtau[2:] = self.mix * (2.0 * u / 3600.0)
        return tau, dtau

    def _aba(self, data, x, u, p):
        if data.p is None or not np.array_equal(data.p, p):
            data.pin_model.inertias[1] = self._inertia(p)
            data.p = np.array(p, float)
        R = quat_to_rot(x[6:10])
        q, v = _to_pinocchio(x, R)
        tau, dtau = self._wrench(u)
        a = pin.aba(data.pin_model, data.pin_data, q, v, tau)
        b = a[:3] + skew(x[10:13]) @ v[:3]  # body classical acceleration of O
        data.xdot[:3], data.xdot[3:6] = x[3:6], R @ b
        data.xdot[6:9], data.xdot[9:] = x[10:13], a[3:]
        return R, q, v, tau, dtau, a, b

    def calc(self, data, x, u, p):
        """``data.xdot`` = ``f_c(x, u, p)`` by Pinocchio's ABA."""
        self._aba(data, x, u, p)

    def calc_diff(self, data, x, u, p):
        """``data.xdot`` and ``fx`` (12, 12), ``fu`` (12, 4), ``fp`` (12, 4) by ABA derivatives."""
        R, q, v, tau, dtau, a, b = self._aba(data, x, u, p)
        pm, pd = data.pin_model, data.pin_data
        dq, dv, Minv = pin.computeABADerivatives(pm, pd, q, v, tau)
        vb, w = v[:3], x[10:13]
        Sv, Sw = skew(vb), skew(w)
        da_dth = dq[:, 3:6] + dv[:, :3] @ Sv  # ∂v_b/∂δθ = skew(v_b)
        da_dv = dv[:, :3] @ R.T
        da_dw = dv[:, 3:6]
        # ∂a/∂π = -M⁻¹ Y(q, v, a), π = Pinocchio's dynamic parameters, then chain π(p)
        # π = [m, m r, vech(J + m(|r|² I − r rᵀ))]; dS[k] = ∂(|r|² I − r rᵀ)/∂r_k
        m, r = p[0], p[1:4]
        dS = 2 * r[:, None, None] * _I3 - _I3[:, :, None] * r - r[:, None] * _I3[:, None, :]
        dpi = np.zeros((10, 4))
        dpi[:4, 0], dpi[1:4, 1:] = (1.0, *r), m * _I3
        dpi[4:, 0] = (r @ r * _I3 - np.outer(r, r))[_VECH]
        dpi[4:, 1:] = m * dS[:, _VECH[0], _VECH[1]].T
        da_dp = -Minv @ pin.computeJointTorqueRegressor(pm, pd, q, v, a) @ dpi
        da_du = Minv @ dtau
        fx, fu, fp = data.fx, data.fu, data.fp
        fx[:], fu[:], fp[:] = 0.0, 0.0, 0.0
        fx[:3, 3:6] = _I3
        fx[3:6, 3:6] = R @ (da_dv[:3] + Sw @ R.T)
        fx[3:6, 6:9] = R @ (da_dth[:3] + Sw @ Sv - skew(b))
        fx[3:6, 9:] = R @ (da_dw[:3] - Sv)
        fx[6:9, 9:] = _I3
        fx[9:, 3:6], fx[9:, 6:9], fx[9:, 9:] = da_dv[3:], da_dth[3:], da_dw[3:]
        fu[3:6], fu[9:] = R @ da_du[:3], da_du[3:]
        fp[3:6], fp[9:] = R @ da_dp[:3], da_dp[3:]

    # -- vectorised closed form (Newton about the CoM, Euler about the CoM) -------------------
    def batch(self, R, v, w, u, p, jac=True):
        """``ẋ`` (n, 12) and ``[fx | fu | fp]`` (n, 12, 20) at stacked ``R (n,3,3)``, ``v``, ``ω``.

        ``J ω̇ = τ_O − r × F − ω × Jω`` and ``v̇ = g + R(F/m + r × ω̇ − ω × (ω × r))`` with
        ``F = (0, 0, T)`` the body thrust and ``r`` the CoM offset: the same rigid body as ABA.
        """
        m, r = p[0], np.asarray(p[1:4], float)
        n, Sr, Sw = len(v), skew(r), skew(w)
        rz = np.array([r[1], -r[0], 0.0])  # r × e_z
        W = (u * u) @ (self.mix.T / 3600.0)  # (n, 4): T [N], τ_O [N·m]
        T = W[:, 0]
        Jw = w @ self.J.T
        wd = (W[:, 1:] - T[:, None] * rz - (Sw @ Jw[:, :, None])[..., 0]) @ self.J_inv.T
        wr = w @ Sr  # ω × r
        b = wd @ Sr.T - (Sw @ wr[:, :, None])[..., 0]
        b[:, 2] += T / m
        xdot = np.empty((n, 12))
        xdot[:, :3], xdot[:, 6:9], xdot[:, 9:] = v, w, wd
        xdot[:, 3:6] = self.gravity + (R @ b[:, :, None])[..., 0]
        if not jac:
            return xdot, None
        dW = self.mix * (u / 1800.0)[:, None, :]  # (n, 4, 4) = ∂W/∂u
        # columns [θ 0:3 | ω 3:6 | u 6:10 | m 10 | r 11:14] of the body accelerations
        Ya = np.zeros((n, 3, 14))  # J ∂ω̇
        Ya[:, :, 3:6] = skew(Jw) - Sw @ self.J
        Ya[:, :, 6:10] = dW[:, 1:] - rz[:, None] * dW[:, None, 0]
        Ya[:, :, 11:] = T[:, None, None] * self._Sz
        dwd = self.J_inv @ Ya
        Yb = Sr @ dwd  # ∂b, through ω̇
        Yb[:, :, :3] -= skew(b)  # ∂(R b)/∂δθ = -R skew(b)
        Yb[:, :, 3:6] += skew(wr) + Sw @ Sr  # -∂(ω × (ω × r))/∂ω
        Yb[:, 2, 6:10] += dW[:, 0] / m
        Yb[:, 2, 10] -= T / m**2
        Yb[:, :, 11:] -= skew(wd) + Sw @ Sw
        H = np.zeros((n, 12, 20))
        H[:, 0:3, 3:6] = H[:, 6:9, 9:12] = _I3
        H[:, 3:6, 6:] = R @ Yb
        H[:, 9:, 6:] = dwd
        return xdot, H


class QuadrotorModel(IntegratedActionModelRK4):
    """:class:`QuadrotorDynamics` integrated by RK4 with time step ``dt`` [s].

    ``calc``/``calc_diff`` run the Pinocchio reference per knot; ``calc_batch``/
    ``calc_diff_batch`` evaluate all knots and RK4 stages at once, in NumPy
    (:meth:`_rk4`, the reference) or, with the compiled kernels active
    (:mod:`superr.kernels`), in one numba call that writes the batch buffers in place.

    Parameters
    ----------
    dt : time step [s], positive.
    p_nominal : ``[m, x_m, y_m, z_m]`` [kg, m, m, m]; default ``[1.088, 0, 0, 0]``.
    """

    display_mesh_path = staticmethod(display_mesh_path)

    def __init__(self, dt, p_nominal=None):
        try:
            dt_ = float(dt)
        except (TypeError, ValueError):
            raise InputError("dt", "a positive time step [s]", repr(dt)) from None
        if not (dt_ > 0 and np.isfinite(dt_)):
            raise InputError("dt", "a positive time step [s]", repr(dt))
        super().__init__(QuadrotorDynamics(p_nominal), dt_)
        D = self.differential
        self.u_min, self.u_max, self.mix = D.u_min, D.u_max, D.mix
        self.hover_rpm, self.hover_input = D.hover_rpm, D.hover_input
        # constants of the compiled RK4 (superr.kernels.quadrotor.quad_rk4), C-ordered
        self._kernel_consts = tuple(np.ascontiguousarray(a, dtype=float) for a in (
            D.mix / 3600.0, D.mix, D.J, D.J_inv, D.gravity))

    def pose(self, x):
        """Position ``c`` (3,) [m] of O and attitude ``q`` (4,) (w, x, y, z), normalised."""
        x = np.asarray(x, dtype=float)
        if x.shape != (self.nx,):
            raise InputError("x", f"shape ({self.nx},)", str(x.shape))
        pos, quat = self.poses(x[None])
        return pos[0], quat[0]

    def poses(self, xs):
        """Positions (K, 3) [m] and unit quaternions (K, 4) of states ``xs`` (K, 13)."""
        xs = np.asarray(xs, dtype=float)
        if xs.ndim != 2 or xs.shape[1] != self.nx:
            raise InputError("xs", f"states of shape (K, {self.nx})", str(xs.shape))
        q = xs[:, 6:10]
        n = np.linalg.norm(q, axis=1, keepdims=True)
        ok = n[:, 0] > 0
        q = np.where(ok[:, None], q / np.where(n > 0, n, 1.0), [1.0, 0.0, 0.0, 0.0])
        return xs[:, :3].copy(), q

    def visual(self):
        """The hector mesh if example-robot-data is installed, else a box-and-rotors cross."""
        return quadrotor_visual()

    def _rk4(self, xs, us, p, jac):
        """RK4 over all knots: stage states forward, then every stage's Jacobian in one call."""
        D, dt, n = self.differential, self.dt, len(xs)
        xs, us = np.asarray(xs, float), np.asarray(us, float)
        R0 = quat_to_rot(xs[:, 6:10])
        X = [(R0, xs[:, 3:6], xs[:, 10:13])]  # stage (R, v, ω); c is irrelevant to ẋ
        k = D.batch(*X[0], us, p, jac=False)[0]
        ksum, ds = k.copy(), []
        for c, wgt in ((0.5, 2.0), (0.5, 2.0), (1.0, 1.0)):
            ds.append(c * dt * k)
            E = _rodrigues(ds[-1][:, _ROT], jac=False)[0]
            X.append((R0 @ E, xs[:, 3:6] + ds[-1][:, 3:6], xs[:, 10:13] + ds[-1][:, 9:]))
            k = D.batch(*X[-1], us, p, jac=False)[0]
            ksum += wgt * k
        ds.append(dt / 6.0 * ksum)
        xnext = self.state.integrate_batch(xs, ds[-1])
        if not jac:
            return xnext, None
        E, Jr = (a.reshape(4, n, 3, 3) for a in _rodrigues(np.concatenate(ds)[:, _ROT]))
        Et = np.swapaxes(E, -1, -2) - _I3
        cat = [np.concatenate(a) for a in zip(*X, strict=True)]
        H = D.batch(*cat, np.concatenate([us] * 4), p, jac=True)[1].reshape(4, n, 12, 20)
        G, Gsum, eye = H[0], H[0].copy(), np.eye(12, 20)
        for i, (c, wgt) in enumerate(((0.5, 2.0), (0.5, 2.0), (1.0, 1.0))):
            Dx = c * dt * G  # ∂(stage state)/∂[x, u, p] = [Jx, 0, 0] + c dt Jd G
            Dx[:, _ROT] = Jr[i] @ Dx[:, _ROT]
            Dx += eye
            Dx[:, _ROT, _ROT] += Et[i]
            G = H[i + 1, :, :, :12] @ Dx
            G[:, :, 12:] += H[i + 1, :, :, 12:]
            Gsum += wgt * G
        F = dt / 6.0 * Gsum
        F[:, _ROT] = Jr[3] @ F[:, _ROT]
        F += eye
        F[:, _ROT, _ROT] += Et[3]
        return xnext, F

    def _compiled(self, nb, bdata, xs, us, p, jac):
        xs, us, p = as_c(xs), as_c(us), as_c(p)
        if len(xs) == len(bdata.xnext):
            nb.quad_rk4(xs, us, p, self.dt, *self._kernel_consts, bdata.xnext, bdata.Fx,
                        bdata.Fu, bdata.Fp, jac)
            return
        n = len(xs)  # fewer rows than the buffers: fill the leading ones
        nb.quad_rk4(xs, us, p, self.dt, *self._kernel_consts, bdata.xnext[:n], bdata.Fx[:n],
                    bdata.Fu[:n], bdata.Fp[:n], jac)

    def calc_batch(self, bdata, xs, us, p):
        """RK4 steps ``bdata.xnext`` (K, 13) of the knots ``xs`` (K, 13), ``us`` (K, 4) [rpm]."""
        nb = fast()
        if nb is not None:
            return self._compiled(nb, bdata, xs, us, p, False)
        bdata.xnext[:] = self._rk4(xs, us, p, jac=False)[0]

    def calc_diff_batch(self, bdata, xs, us, p):
        """:meth:`calc_batch` and ``bdata.Fx`` (K, 12, 12), ``Fu`` (K, 12, 4), ``Fp`` (K, 12, 4)."""
        nb = fast()
        if nb is not None:
            return self._compiled(nb, bdata, xs, us, p, True)
        bdata.xnext[:], F = self._rk4(xs, us, p, jac=True)
        bdata.Fx[:], bdata.Fu[:], bdata.Fp[:] = F[:, :, :12], F[:, :, 12:16], F[:, :, 16:]

    #: every entry of xnext, Fx, Fu, Fp is written (and nothing else of bdata is read): a
    #: problem may hand it new arrays (superr.ShootingProblem.linearize, no copies)
    calc_diff_batch.writes_all = True
