"""The arm experiment's fixed parts: the Panda with its payload, the carry reference (a
straight hand line solved by inverse kinematics once), the planner's problem and the
true-geometry failure test. The experiment itself is :mod:`superr.experiments.arm`.

Nothing here reads a trial's truth: :func:`build_problem` and :func:`carry_reference` use
the nominal payload only; :class:`ArmGeometry` is given the true state by the trial's
keep-out check (the metric), never by a controller.
"""

from __future__ import annotations

import functools

import numpy as np
import pinocchio as pin

from ..constraints import InputBounds
from ..constraints.frames import FrameHalfSpace, FrameSphereObstacle, JointLimits
from ..costs import QuadraticCost
from ..problem import ShootingProblem
from ..robots import Payload, load

HAND, PAYLOAD = "panda_hand", "panda_hand_tcp"  # the hand's and the payload's spheres
R_DOWN = np.diag([1.0, -1.0, -1.0])  # the hand pointing down (the SRDF posture's)


def load_arm(dt, s):
    """The Panda (fingers locked) with the nominal payload at ``panda_hand``, step ``dt``."""
    pay = Payload(HAND, s["mass"], tuple(s["com"]), uncertain=("mass", "com"))
    return load("panda", dt=dt, payload=pay)


def p_nominal(s) -> np.ndarray:
    """The planner's payload ``[m, c_x, c_y, c_z]`` (kg, m in the hand frame)."""
    return np.r_[s["mass"], s["com"]]


def payload_cov(s) -> np.ndarray:
    """``Σp``: the payload prior's covariance (diagonal: mass, then the CoM offset)."""
    return np.diag([s["mass_sd"] ** 2] + [s["com_sd"] ** 2] * 3)


def _ik(pm, target, q, iters=60):
    """Damped least-squares IK of the hand pose (``target`` position, :data:`R_DOWN`)."""
    d, fid = pm.createData(), pm.getFrameId(HAND)
    goal = pin.SE3(R_DOWN, np.asarray(target, float))
    for _ in range(iters):
        pin.framesForwardKinematics(pm, d, q)
        err = pin.log6(d.oMf[fid].actInv(goal)).vector
        if np.linalg.norm(err) < 1e-7:
            break
        J = pin.computeFrameJacobian(pm, d, q, fid, pin.ReferenceFrame.LOCAL)
        dq = J.T @ np.linalg.solve(J @ J.T + 1e-6 * np.eye(6), err)
        q = np.clip(pin.integrate(pm, q, dq), pm.lowerPositionLimit, pm.upperPositionLimit)
    return q


@functools.cache
def _path(start, goal, q0, n=41):
    """(n, 7) joint postures along the straight hand line from ``start`` to ``goal``."""
    pm = load("panda", dt=0.01).pin_model
    q, out = np.array(q0), []
    for a in np.linspace(0.0, 1.0, n):
        q = _ik(pm, (1 - a) * np.array(start) + a * np.array(goal), q)
        out.append(q.copy())
    return np.array(out)


def carry_reference(s, q0):
    """``ref(t) -> (nq + nv,)``: the straight-line carry in joint space (inverse kinematics
    of the hand line, timed by a minimum-jerk profile over ``s["move"]`` seconds from
    ``s["t_start"]``; at rest before and after)."""
    Q = _path(tuple(s["start"]), tuple(s["goal"]), tuple(q0))
    n = len(Q) - 1

    def at(t):
        tau = np.clip((t - s["t_start"]) / s["move"], 0.0, 1.0)
        sig = tau ** 3 * (10 - 15 * tau + 6 * tau ** 2)
        dsig = 30 * tau ** 2 * (1 - tau) ** 2 / s["move"]
        i = min(int(sig * n), n - 1)
        a = sig * n - i
        q = (1 - a) * Q[i] + a * Q[i + 1]
        return np.r_[q, (Q[i + 1] - Q[i]) * n * dsig]
    return at


def nominal_pin_model(robot, s):
    """A copy of the Pinocchio model with the nominal payload added to the hand's body."""
    pm = robot.pin_model.copy()
    f = pm.frames[pm.getFrameId(HAND)]
    c = f.placement.act(np.asarray(s["com"], float))
    pm.inertias[f.parentJoint] = pm.inertias[f.parentJoint] + pin.Inertia(
        s["mass"], c, np.zeros((3, 3)))
    return pm


def make_reference(at, N, dt, pm):
    """``ref(t) -> (x_ref (N+1, 14), u_ref (N, 7))``: :func:`carry_reference` at the knots
    from ``t`` and the inverse-dynamics torques of the nominal model ``pm`` along it."""
    d, h = pm.createData(), 1e-3

    def ref(t):
        X = np.stack([at(t + k * dt) for k in range(N + 1)])
        U = np.stack([pin.rnea(pm, d, X[k, :7], X[k, 7:],
                               (at(t + k * dt + h)[7:] - X[k, 7:]) / h) for k in range(N)])
        return X, U
    return ref


def build_problem(robot, s, obstacle_center):
    """``(problem, obstacle constraint)``: joint tracking of the carry, the torque bounds,
    the URDF's joint limits, the table under the hand's and the payload's spheres and the
    obstacle kept clear of both (centre ``obstacle_center``, moved by the trial)."""
    N, model = s["N"], robot.model
    dt = model.dt
    W = np.diag([s["w_q"]] * 7 + [s["w_v"]] * 7)
    cost = QuadraticCost(Q=W * dt, QT=10 * W, R=s["w_u"] * dt, u_ref=robot.u0)
    inner = range(1, N + 1)
    ball = FrameSphereObstacle(obstacle_center, s["radius"], [HAND, PAYLOAD],
                               radii=[s["r_hand"], s["r_payload"]], knots=inner,
                               name="obstacle")
    cons = [InputBounds(robot.u_min, robot.u_max, name="torque"),
            JointLimits(knots=inner, name="joint limits"),
            FrameHalfSpace(HAND, (0, 0, -1), -(s["z_table"] + s["r_hand"]), knots=inner,
                           name="table (hand)"),
            FrameHalfSpace(PAYLOAD, (0, 0, -1), -(s["z_table"] + s["r_payload"]),
                           knots=inner, name="table (payload)"),
            ball]
    return ShootingProblem(model, N, cost, cons), ball


class ArmGeometry:
    """The true-geometry failure test: the hand's and the payload's spheres against the
    table and the (true) obstacle; keeps the smallest free distances seen."""

    def __init__(self, pin_model, s):
        self.pm, self.d, self.s = pin_model, pin_model.createData(), s
        self.fids = [pin_model.getFrameId(f) for f in (HAND, PAYLOAD)]
        self.radii = np.array([s["r_hand"], s["r_payload"]])
        self.min_table = self.min_obstacle = np.inf

    def positions(self, x) -> np.ndarray:
        """(2, 3) world positions of the hand's and the payload's sphere centres."""
        pin.framesForwardKinematics(self.pm, self.d, np.asarray(x)[:self.pm.nq])
        return np.array([self.d.oMf[f].translation for f in self.fids])

    def check(self, x, center) -> str | None:
        """``"table"``, ``"obstacle"`` or None for state ``x`` and the true obstacle centre."""
        P = self.positions(x)
        table = float(np.min(P[:, 2] - self.radii - self.s["z_table"]))
        obst = float(np.min(np.linalg.norm(P - center, axis=1) - self.radii
                            - self.s["radius"]))
        self.min_table, self.min_obstacle = min(self.min_table, table), min(
            self.min_obstacle, obst)
        return "table" if table < 0 else "obstacle" if obst < 0 else None
