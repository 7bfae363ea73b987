"""Robots of example-robot-data as superr models, in one call: :func:`load`.

What each robot gets (the table :data:`ROBOTS`):

- ``panda`` (fingers locked at the SRDF posture: nq = nv = nu = 7), ``ur5`` (6): a torque on
  every joint, bounded by the URDF's effort limits.
- ``iris``: four thrusters at the URDF's rotor frames ``iris__rotor_0..3`` (rotors 0, 1
  counter-clockwise, 2, 3 clockwise, as PX4's iris), drag torque per thrust ``κ = c_t / c_f``
  of DESIGN.md (1e-5 / 5.9e-4 m).
- ``hector``: the URDF has no rotor frames; four rotors in the "+" layout 0.1525 m from the
  base origin (Crocoddyl's quadrotor example: rotors on +x, +y, −x, −y clockwise,
  counter-clockwise, clockwise, counter-clockwise), ``κ = c_m / c_f = 1e-6 / 6.6e-5`` m.
- ``borinot``: the URDF has no rotor frames either; four rotors assumed on the base's
  diagonals 0.2 m from its origin ("x" layout), DESIGN.md's ``κ``, and a torque on each of
  the two arm joints (URDF effort limits).

Thruster inputs are thrusts [N] (Crocoddyl's convention), bounded by ``[0, 2 m g / n]``
(a thrust-to-weight ratio of 2). ``x0`` is the SRDF reference posture (example-robot-data's
``q0``) at rest; ``u0`` the input that holds it there: gravity torques of an arm, the hover
thrusts of an aerial robot (least squares over the actuation at ``x0``).
"""

from __future__ import annotations

import functools
import os
import sys
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from ..actions.multibody import MultibodyDynamics, MultibodyModel
from ..actions.multibody_actuation import (
    C_F,
    C_T,
    ThrustCoefficients,
    Thrusters,
    default_torque_matrix,
)
from ..actions.multibody_params import InertialParameters
from ..exceptions import InputError, MissingExtraError, UnknownNameError

__all__ = ["ROBOTS", "Robot", "load", "robots_dir"]

_HECTOR_D = 0.1525  # [m] Crocoddyl's hector quadrotor example, centre to rotor axis
_BORINOT_D = 0.2  # [m] assumed, centre to rotor axis on the diagonals


@dataclass(frozen=True)
class _Spec:
    urdf: str  # under example-robot-data's robots/ folder
    srdf: str | None = None
    posture: str | None = None  # the SRDF's reference configuration (None: neutral)
    free_flyer: bool = False
    locked: tuple[str, ...] = ()
    thrusters: tuple | None = None  # (frames, spin, offsets or None, kappa)
    ee_frame: str | None = None


def _plus(d):
    return [(d, 0, 0), (0, d, 0), (-d, 0, 0), (0, -d, 0)]


def _cross(d):
    s = d / np.sqrt(2.0)
    return [(s, -s, 0), (-s, s, 0), (s, s, 0), (-s, -s, 0)]


ROBOTS = {
    "panda": _Spec("panda_description/urdf/panda.urdf", "panda_description/srdf/panda.srdf",
                   "default", locked=("panda_finger_joint1", "panda_finger_joint2"),
                   ee_frame="panda_hand"),
    "ur5": _Spec("ur_description/urdf/ur5_robot.urdf", "ur_description/srdf/ur5.srdf",
                 ee_frame="tool0"),
    "iris": _Spec("iris_description/robots/iris_simple.urdf", free_flyer=True,
                  thrusters=([f"iris__rotor_{i}" for i in range(4)], (-1, -1, 1, 1), None,
                             C_T / C_F)),
    "hector": _Spec("hector_description/robots/quadrotor_base.urdf", free_flyer=True,
                    thrusters=(["base_link"] * 4, (1, -1, 1, -1), _plus(_HECTOR_D),
                               1e-6 / 6.6e-5)),
    "borinot": _Spec("borinot_description/urdf/borinot_flying_arm_2.urdf",
                     "borinot_description/srdf/borinot_flying_arm_2.srdf", "home",
                     free_flyer=True,
                     thrusters=(["borinot__base_link"] * 4, (-1, -1, 1, 1), _cross(_BORINOT_D),
                                C_T / C_F),
                     ee_frame="flying_arm_2__ee"),
}


@dataclass
class Robot:
    """A loaded robot: its action model and what a problem about it needs.

    Attributes
    ----------
    name : the robot's name in :data:`ROBOTS`.
    model : the :class:`~superr.actions.multibody.MultibodyModel` (``u_min``/``u_max`` set).
    pin_model : the (reduced) Pinocchio model.
    x0 : (nx,) the SRDF reference posture at rest.
    u0 : (nu,) the input that holds ``x0`` (gravity torques, hover thrusts).
    u_min, u_max : (nu,) input limits (URDF efforts; thrusts in ``[0, 2 m g / n]``).
    q_lower, q_upper, v_max : joint position (nq,) and velocity (nv,) limits of the URDF
        (``inf`` where it gives none).
    ee_frame : the end-effector frame (None for a plain aerial robot).
    visual_model : the Pinocchio visual geometry (meshes), or None.
    """

    name: str
    model: MultibodyModel
    pin_model: pin.Model
    x0: np.ndarray
    u0: np.ndarray
    u_min: np.ndarray
    u_max: np.ndarray
    q_lower: np.ndarray
    q_upper: np.ndarray
    v_max: np.ndarray
    ee_frame: str | None = None
    visual_model: object = field(default=None, repr=False)

    def frame_position(self, x, frame=None) -> np.ndarray:
        """World position (3,) [m] of ``frame`` (default ``ee_frame``) at state ``x``."""
        m = self.pin_model
        f = self.ee_frame if frame is None else frame
        if not isinstance(f, str) or not m.existFrame(f):
            raise InputError("frame", "a frame of the robot", repr(f))
        d = m.createData()
        pin.framesForwardKinematics(m, d, np.asarray(x, float)[:m.nq])
        return d.oMf[m.getFrameId(f)].translation.copy()


def robots_dir() -> str:
    """example-robot-data's ``robots`` folder (the data package, a core dependency)."""
    for p in sys.path:
        for sub in ("cmeel.prefix/share/example-robot-data/robots",
                    "../../../share/example-robot-data/robots"):
            d = os.path.normpath(os.path.join(p, sub))
            if os.path.isdir(d):
                return d
    raise MissingExtraError("superr.robots.load", "example-robot-data", "all")


@functools.cache
def _example_robot(name):
    """``(model, q0, visual model or None)`` of a robot of :data:`ROBOTS` from its URDF and
    SRDF (as example-robot-data's loaders build it), parsed once per process; the models are
    copied by :func:`_reduce`, never changed."""
    spec, root = ROBOTS[name], robots_dir()
    urdf = os.path.join(root, spec.urdf)
    model = (pin.buildModelFromUrdf(urdf, pin.JointModelFreeFlyer()) if spec.free_flyer
             else pin.buildModelFromUrdf(urdf))
    q0 = pin.neutral(model)
    if spec.srdf is not None:
        pin.loadReferenceConfigurations(model, os.path.join(root, spec.srdf), False)
        if spec.posture is not None:
            q0 = pin.normalize(model, model.referenceConfigurations[spec.posture].copy())
    try:  # the meshes, for a viewer; a robot without them still plans
        visual = pin.buildGeomFromUrdf(model, urdf, pin.GeometryType.VISUAL,
                                       package_dirs=[os.path.join(root, "..", "..")])
    except Exception:  # noqa: BLE001 - a mesh the build cannot read: draw without it
        visual = None
    return model, q0, visual


def _finite(a):
    a = np.array(a, dtype=float)
    a[np.abs(a) > 1e100] = np.inf
    return a


def _reduce(robot, locked):
    m, q0, visual = robot
    ids = []
    for name in locked:
        if not isinstance(name, str) or not m.existJointName(name):
            raise InputError("locked_joints", f"joint names of the robot ({list(m.names)[1:]})",
                             repr(name))
        ids.append(m.getJointId(name))
    if not ids:
        return m.copy(), q0.copy(), None if visual is None else visual.copy()
    keep = [i for i in range(m.nq) if not any(
        m.idx_qs[j] <= i < m.idx_qs[j] + m.nqs[j] for j in ids)]
    if visual is None:
        return pin.buildReducedModel(m, ids, q0), q0[keep], None
    red, geoms = pin.buildReducedModel(m, [visual], ids, q0)
    return red, q0[keep], geoms[0]


def _mesh_of(pm, geoms, frame):
    """The viewer's :class:`~superr.actions.visual.Visual` of the body a pose follows: the
    first mesh of its joint, placed in that frame (None if there is none)."""
    from ..actions.visual import Visual

    if geoms is None:
        return None
    fid = (pm.getFrameId(frame) if frame is not None else
           next(i for i, f in enumerate(pm.frames) if f.parentJoint == 1
                and f.type == pin.FrameType.BODY))
    f = pm.frames[fid]
    for g in geoms.geometryObjects:
        path = getattr(g, "meshPath", "")
        if g.parentJoint == f.parentJoint and path and path.endswith((".dae", ".stl", ".obj")):
            M = f.placement.inverse() * g.placement  # the mesh in the followed frame
            c = pin.Quaternion(M.rotation).coeffs()
            return Visual("mesh", mesh_path=path, position=tuple(M.translation),
                          quaternion=(c[3], c[0], c[1], c[2]))
    return None


def _hold_input(dyn: MultibodyDynamics, q0):
    """``u0`` with ``B_total(q0) u0 = g(q0)`` (least squares), and the weight ``m g`` [N]."""
    m = dyn.pin_model.copy()
    for b in dyn.bound:  # the nominal parameters' inertias
        m.inertias[b.joint] = pin.Inertia.FromDynamicParameters(b.pi(b.p_nominal)[0])
    d = m.createData()
    g = pin.computeGeneralizedGravity(m, d, q0)
    pin.computeJointJacobians(m, d, q0)
    A = np.zeros((m.nv, dyn.nu))
    for j, idx, W in dyn.rotor_groups:
        A[:, idx] = pin.getJointJacobian(m, d, j, pin.ReferenceFrame.LOCAL).T @ W
    A[:, dyn.nt:] = dyn.B
    u0 = np.linalg.lstsq(A, g, rcond=None)[0]
    if dyn.thrusters is not None and dyn.thrusters.input == "rpm":
        u0[:dyn.nt] = 60.0 * np.sqrt(np.maximum(u0[:dyn.nt], 0.0) / dyn.thrusters.c_f)
    weight = sum(i.mass for i in m.inertias) * np.linalg.norm(m.gravity.linear)
    return u0, weight


def load(name, *, dt, locked_joints=None, payload=None, parameters=(),
         integrator="symplectic") -> Robot:
    """Load a robot of :data:`ROBOTS` as a superr model.

    Parameters
    ----------
    name : ``"panda"``, ``"ur5"``, ``"iris"``, ``"hector"`` or ``"borinot"``.
    dt : the model's time step [s].
    locked_joints : joint names to lock at the SRDF posture (``pin.buildReducedModel``);
        default the robot's (Panda: its two fingers).
    payload : a :class:`~superr.robots.Payload` (its parameters come first in ``p``) or None.
    parameters : further parameter descriptions (:class:`~superr.robots.BodyParameters`,
        :class:`~superr.robots.ThrustCoefficients` of an aerial robot's rotors).
    integrator : ``"symplectic"`` (default), ``"euler"`` or ``"rk4"``.

    Returns
    -------
    Robot
    """
    if not isinstance(name, str) or name not in ROBOTS:
        raise UnknownNameError("name", repr(name) if not isinstance(name, str) else name,
                               ROBOTS)
    spec = ROBOTS[name]
    robot = _example_robot(name)
    locked = spec.locked if locked_joints is None else tuple(locked_joints)
    pm, q0, geoms = _reduce(robot, locked)
    descs = ([] if payload is None else [payload]) + list(
        (parameters,) if isinstance(parameters, (InertialParameters, ThrustCoefficients))
        else parameters)
    thr = None
    if spec.thrusters is not None:
        frames, spin, offsets, kappa = spec.thrusters
        thr = Thrusters(frames, spin, offsets=offsets, kappa=kappa)
    actuation = default_torque_matrix(pm) if thr is not None else None
    dyn = MultibodyDynamics(pm, actuation=actuation, thrusters=thr, parameters=descs)
    model = MultibodyModel(dyn, dt, integrator=integrator)
    u0, weight = _hold_input(dyn, q0)
    effort = _finite(pm.effortLimit)  # one joint per column of B: its effort limit
    cols = np.argmax(np.abs(dyn.B), axis=0) if dyn.B.shape[1] else np.zeros(0, int)
    u_max = np.concatenate([np.full(dyn.nt, 2.0 * weight / max(dyn.nt, 1)), effort[cols]])
    u_min = np.concatenate([np.zeros(dyn.nt), -u_max[dyn.nt:]])
    model.u_min, model.u_max = u_min, u_max
    x0 = np.concatenate([q0, np.zeros(pm.nv)])
    model.pose_frame = spec.ee_frame if model.state.euclidean else None
    model.pose_visual = _mesh_of(pm, geoms, model.pose_frame)
    return Robot(name, model, pm, x0, u0, u_min, u_max, _finite(pm.lowerPositionLimit),
                 _finite(pm.upperPositionLimit), _finite(pm.velocityLimit), spec.ee_frame,
                 geoms)
