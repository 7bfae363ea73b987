"""How inputs move a multibody robot: joint torques through a matrix, and rotor thrusters.

- Joint actuation: ``τ = B u_j`` with ``B`` (nv, nu_j) (default: ``I`` on a fixed base, every
  joint but the root's on a floating base).
- :class:`Thrusters`: rotors at frames of the model, thrust along each frame's +z axis and a
  reaction torque ``spin · κ · T`` about it (``κ = c_t / c_f`` [m]); they enter ABA as
  external forces on their parent joints (``fext``, the joint's local frame), so they work on
  any body and any base parametrisation, and their q-dependence is part of Pinocchio's ABA
  derivatives. Inputs are thrusts [N] (``input="thrust"``, Crocoddyl's convention) or rotor
  speeds [rpm] (``input="rpm"``, ``T = c_f (u/60)²``, the quadrotor of DESIGN.md).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from ..exceptions import InputError
from ..validation import as_vector

__all__ = ["ThrustCoefficients", "Thrusters"]

#: DESIGN.md's MikroKopter rotor: thrust c_f w² [N/Hz²] and drag torque c_t w² [N m/Hz²]
C_F, C_T = 5.9e-4, 1e-5


class Thrusters:
    """Rotors fixed to frames of a robot.

    Parameters
    ----------
    frames : a frame name per rotor (its z axis is the thrust direction).
    spin : per rotor, the sign of the reaction torque about the frame's z axis (``-1``:
        the rotor spins counter-clockwise seen from above, DESIGN.md's rotors 1 and 3).
    offsets : (n, 3) rotor positions in their frames [m]; default 0.
    kappa : drag torque per thrust ``c_t / c_f`` [m]; default DESIGN.md's 1e-5 / 5.9e-4.
    input : ``"thrust"`` (u = thrust [N]) or ``"rpm"`` (u = rotor speed [rpm],
        ``T = c_f (u/60)²``).
    c_f : thrust coefficient [N/Hz²] for ``input="rpm"``; default DESIGN.md's 5.9e-4.
    """

    def __init__(self, frames, spin, *, offsets=None, kappa=C_T / C_F, input="thrust",
                 c_f=C_F):
        self.frames = (frames,) if isinstance(frames, str) else tuple(frames)
        n = len(self.frames)
        if n == 0 or not all(isinstance(f, str) for f in self.frames):
            raise InputError("frames", "a non-empty list of frame names", repr(frames))
        self.spin = as_vector("spin", spin, n)
        self.offsets = (np.zeros((n, 3)) if offsets is None
                        else np.asarray(offsets, float).reshape(n, 3))
        self.kappa, self.c_f = float(kappa), float(c_f)
        if input not in ("thrust", "rpm"):
            raise InputError("input", "'thrust' or 'rpm'", repr(input))
        self.input = input
        self.n = n

    def thrust(self, u):
        """Thrusts ``T`` (..., n) [N] of inputs ``u`` and ``dT/du`` (elementwise)."""
        if self.input == "thrust":
            return u, np.ones_like(u)
        return self.c_f * (u / 60.0) ** 2, (2.0 * self.c_f / 3600.0) * u

    def bind(self, model: pin.Model):
        """Per parent joint: ``(joint id, rotor indices, W (6, k))``, ``W`` the unit wrenches
        of those rotors in the joint frame, ``fext_j = W T``."""
        groups: dict[int, list] = {}
        for i, name in enumerate(self.frames):
            if not model.existFrame(name):
                raise InputError("thrusters.frames", "frames of the model", repr(name))
            f = model.frames[model.getFrameId(name)]
            X = f.placement * pin.SE3(np.eye(3), self.offsets[i])
            w = X.act(pin.Force(np.array([0, 0, 1.0]), np.array([0, 0, self.spin[i] * self.kappa])))
            groups.setdefault(int(f.parentJoint), []).append((i, w.vector))
        return [(j, np.array([i for i, _ in g]), np.stack([w for _, w in g], axis=1))
                for j, g in sorted(groups.items())]

    def __repr__(self):
        return f"Thrusters({list(self.frames)}, input={self.input!r})"


class ThrustCoefficients:
    """Uncertain thrust coefficients: ``p`` gets a scale ``s_i`` (nominal 1) per rotor,
    ``T_i = s_i · T_i(u_i)`` (a worn propeller, a battery's sag), ``∂q̈/∂s_i`` exact.

    Parameters
    ----------
    rotors : indices of the scaled rotors (default all), in the thrusters' order.
    """

    def __init__(self, rotors=None):
        self.rotors = None if rotors is None else tuple(int(i) for i in np.atleast_1d(rotors))

    def rotors_of(self, n: int) -> np.ndarray:
        """The scaled rotors' indices, sorted, checked against ``n`` thrusters."""
        r = np.arange(n) if self.rotors is None else np.unique(self.rotors)
        if r.size == 0 or r.min() < 0 or r.max() >= n or len(r) != len(self.rotors or r):
            raise InputError("rotors", f"distinct rotor indices in [0, {n})", repr(self.rotors))
        return r

    def __repr__(self):
        return f"ThrustCoefficients(rotors={self.rotors})"


def default_torque_matrix(model: pin.Model) -> np.ndarray:
    """``B`` of a torque on every joint (fixed base) or on every joint but a floating root."""
    root = model.joints[1] if model.njoints > 1 else None
    floating = root is not None and root.shortname() in ("JointModelFreeFlyer",
                                                         "JointModelPlanar")
    B = np.eye(model.nv)
    return B[:, root.nv:] if floating else B
