"""Inertial parameters of a Pinocchio model as superr parameters ``p``.

A description says which dynamic parameters are uncertain; bound to a model
(:meth:`InertialParameters.bind`) it knows the joint whose inertia it changes and maps its
slice of ``p`` to that joint's 10 dynamic parameters ``π`` (Pinocchio's order: ``m``,
``m c`` (3), the inertia about the joint origin ``Ixx, Ixy, Iyy, Ixz, Iyz, Izz``), with the
Jacobian ``∂π/∂p`` that the multibody model chains with ``∂q̈/∂π = −M⁻¹ Y(q, v, q̈)``
(``pin.computeJointTorqueRegressor``).

- :class:`Payload`: a rigid payload at a frame: ``p = [mass]``, ``[mass, c_x, c_y, c_z]``
  (centre of mass in the frame), or its 10 dynamic parameters in the frame.
- :class:`BodyParameters`: a body's own parameters: mass and centre of mass (its rotational
  inertia about the centre of mass kept), any subset of the 10 dynamic parameters, or the
  10 log-Cholesky parameters (``pin.Inertia.FromLogCholeskyParameters``) whose every value
  is a physically consistent body — the parametrisation to sample in Monte Carlo.

The centre-of-mass parametrisations are nonlinear (``π`` holds ``m c`` and ``m (|c|² I −
c cᵀ)``): their Jacobians are the chain rule, checked against finite differences by the tests.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from ..exceptions import InputError
from ..validation import as_vector

__all__ = ["BodyParameters", "InertialParameters", "Payload", "DYNAMIC_PARAMETER_NAMES"]

DYNAMIC_PARAMETER_NAMES = ("m", "mx", "my", "mz", "Ixx", "Ixy", "Iyy", "Ixz", "Iyz", "Izz")
_VECH = (np.array([0, 0, 1, 0, 1, 2]), np.array([0, 1, 1, 2, 2, 2]))
_I3 = np.eye(3)


def mass_com_params(m, c, Ic):
    """``π`` (10,) of mass ``m``, centre of mass ``c`` (3,) and inertia ``Ic`` about it, and
    ``∂π/∂(m, c)`` (10, 4)."""
    S = c @ c * _I3 - np.outer(c, c)
    pi = np.concatenate([[m], m * c, (Ic + m * S)[_VECH]])
    dS = 2 * c[:, None, None] * _I3 - _I3[:, :, None] * c - c[:, None] * _I3[:, None, :]
    D = np.zeros((10, 4))
    D[0, 0], D[1:4, 0], D[1:4, 1:] = 1.0, c, m * _I3
    D[4:, 0] = S[_VECH]
    D[4:, 1:] = m * dS[:, _VECH[0], _VECH[1]].T
    return pi, D


def _placement_map(X: pin.SE3) -> np.ndarray:
    """The (10, 10) matrix of ``π_f ↦ π_j`` for an inertia expressed in a frame at ``X``
    (``jMf``); the map is linear, its columns found by acting on unit changes of a body."""
    base = np.array([1.0, 0, 0, 0, 1, 0, 1, 0, 0, 1])
    act = lambda pi: X.act(pin.Inertia.FromDynamicParameters(pi)).toDynamicParameters()  # noqa: E731
    p0 = act(base)
    return np.stack([act(base + e) - p0 for e in np.eye(10)], axis=1)


def check_consistent(name: str, pi: np.ndarray, what: str) -> None:
    """Raise :class:`InputError` naming ``name`` unless ``π`` is a body of positive mass and
    a positive definite inertia about its centre of mass."""
    m = pi[0]
    if not (np.all(np.isfinite(pi)) and m > 0):
        raise InputError(name, f"physically consistent inertial parameters ({what}: mass > 0)",
                         f"mass {m!r}")
    lam = np.linalg.eigvalsh(pin.Inertia.FromDynamicParameters(pi).inertia)
    if lam[0] <= -1e-12 * max(1.0, lam[-1]):
        raise InputError(name, f"physically consistent inertial parameters ({what}: inertia "
                         "about the centre of mass positive semi-definite)",
                         f"smallest eigenvalue {lam[0]:.3g}")


class _Bound:
    """A description bound to one model: joint ``joint``, ``dpi(p)`` and ``pi(p)``."""

    def __init__(self, desc, joint, npar, p_nominal, names, pi_fn):
        self.description, self.joint, self.npar = desc, int(joint), int(npar)
        self.p_nominal, self.names, self._pi = p_nominal, tuple(names), pi_fn

    def pi(self, p):
        """Joint dynamic parameters ``π_j`` (10,) and ``∂π_j/∂p`` (10, npar) at this slice."""
        return self._pi(np.asarray(p, float))


class InertialParameters:
    """Base of the inertial-parameter descriptions (:class:`Payload`, :class:`BodyParameters`)."""

    def bind(self, model: pin.Model) -> _Bound:  # pragma: no cover - abstract
        """Resolve names against ``model``; the result maps ``p`` to a joint's ``π``."""
        raise NotImplementedError


def _frame(model: pin.Model, name: str, arg: str) -> pin.Frame:
    if not isinstance(name, str) or not model.existFrame(name):
        names = [f.name for f in model.frames][1:]
        raise InputError(arg, f"a frame of the model (one of {names})", repr(name))
    return model.frames[model.getFrameId(name)]


class Payload(InertialParameters):
    """A rigid payload of ``mass`` [kg] at ``frame``, centre of mass ``com`` [m] in the frame.

    Parameters
    ----------
    frame : name of the frame it is attached to (e.g. ``"panda_hand"``).
    mass : nominal mass [kg], ``>= 0``.
    com : nominal centre of mass (3,) in the frame [m].
    inertia : (3, 3) rotational inertia about its centre of mass [kg m²]; default 0 (a point).
    uncertain : ``("mass",)``, ``("mass", "com")`` (``p = [mass, c_x, c_y, c_z]``) or
        ``"all"`` (``p`` = its 10 dynamic parameters in the frame, Pinocchio's order).
    """

    def __init__(self, frame, mass, com=(0.0, 0.0, 0.0), *, inertia=None,
                 uncertain=("mass", "com")):
        self.frame = frame
        self.mass = float(as_vector("mass", np.atleast_1d(mass), 1)[0])
        if not self.mass >= 0:
            raise InputError("mass", "a payload mass >= 0 [kg]", repr(mass))
        self.com = as_vector("com", com, 3)
        self.inertia = np.zeros((3, 3)) if inertia is None else np.asarray(inertia, float)
        if self.inertia.shape != (3, 3) or np.linalg.eigvalsh(self.inertia)[0] < -1e-12:
            raise InputError("inertia", "a (3, 3) positive semi-definite matrix [kg m²]",
                             repr(inertia))
        u = (uncertain,) if isinstance(uncertain, str) else tuple(uncertain)
        if u not in (("mass",), ("mass", "com"), ("all",)):
            raise InputError("uncertain", "('mass',), ('mass', 'com') or 'all'", repr(uncertain))
        self.uncertain = u

    def bind(self, model):
        """Resolve ``frame``; ``π_j = π_j⁰ + A π_payload(p)``, ``A`` the frame's placement map."""
        f = _frame(model, self.frame, "payload.frame")
        j, A = f.parentJoint, _placement_map(f.placement)
        pi0 = model.inertias[j].toDynamicParameters()
        pin_nom, D_nom = mass_com_params(self.mass, self.com, self.inertia)
        if self.uncertain == ("all",):
            def fn(p):
                return pi0 + A @ p, A
            return _Bound(self, j, 10, pin_nom, [f"payload.{n}" for n in
                                                 DYNAMIC_PARAMETER_NAMES], fn)
        k = 1 if self.uncertain == ("mass",) else 4
        Ic, com = self.inertia, self.com

        def fn(p):
            c = p[1:4] if k == 4 else com
            pi, D = mass_com_params(p[0], c, Ic)
            return pi0 + A @ pi, A @ D[:, :k]
        names = ("payload.mass", "payload.c_x", "payload.c_y", "payload.c_z")[:k]
        return _Bound(self, j, k, np.concatenate([[self.mass], com])[:k], names, fn)

    def __repr__(self):
        return f"Payload({self.frame!r}, mass={self.mass}, uncertain={self.uncertain})"


class BodyParameters(InertialParameters):
    """Uncertain parameters of one body of the model (the inertia of one joint).

    Parameters
    ----------
    body : a joint name, or a frame name (its parent joint's body).
    uncertain : ``("mass", "com")`` (``p = [m, c_x, c_y, c_z]``, the centre of mass in the
        joint frame, rotational inertia about it kept), ``("mass",)``, ``"log_cholesky"``
        (the 10 log-Cholesky parameters), or any names of
        :data:`DYNAMIC_PARAMETER_NAMES` (those entries of ``π``, the others kept).
    """

    def __init__(self, body, uncertain=("mass", "com")):
        self.body = body
        u = (uncertain,) if isinstance(uncertain, str) else tuple(uncertain)
        ok = u in (("mass",), ("mass", "com"), ("log_cholesky",)) or (
            len(u) > 0 and len(set(u)) == len(u) and set(u) <= set(DYNAMIC_PARAMETER_NAMES))
        if not ok:
            raise InputError("uncertain", "('mass',), ('mass', 'com'), 'log_cholesky' or names "
                             f"of {DYNAMIC_PARAMETER_NAMES}", repr(uncertain))
        self.uncertain = u

    def _joint(self, model):
        b = self.body
        if isinstance(b, str) and model.existJointName(b):
            return model.getJointId(b)
        if isinstance(b, str) and model.existFrame(b):
            return model.frames[model.getFrameId(b)].parentJoint
        names = list(model.names)[1:]
        raise InputError("body", f"a joint or frame of the model (joints {names})", repr(b))

    def bind(self, model):
        """Resolve ``body``; the map of ``p`` to that joint's ``π``."""
        j = self._joint(model)
        I0 = model.inertias[j]
        pi0, name = I0.toDynamicParameters(), model.names[j]
        u = self.uncertain
        if u == ("log_cholesky",):
            def fn(p):
                lc = pin.LogCholeskyParameters(p)
                return lc.toDynamicParameters(), lc.calculateJacobian()
            theta = _log_cholesky(I0)
            return _Bound(self, j, 10, theta, [f"{name}.theta{i}" for i in range(10)], fn)
        if u in (("mass",), ("mass", "com")):
            k, c0, Ic = len(u) * 3 - 2, I0.lever.copy(), I0.inertia.copy()

            def fn(p):
                pi, D = mass_com_params(p[0], p[1:4] if k == 4 else c0, Ic)
                return pi, D[:, :k]
            names = [f"{name}.{s}" for s in ("mass", "c_x", "c_y", "c_z")[:k]]
            return _Bound(self, j, k, np.concatenate([[I0.mass], c0])[:k], names, fn)
        idx = np.array([DYNAMIC_PARAMETER_NAMES.index(s) for s in u])
        S = np.eye(10)[:, idx]

        def fn(p):
            pi = pi0.copy()
            pi[idx] = p
            return pi, S
        return _Bound(self, j, idx.size, pi0[idx], [f"{name}.{s}" for s in u], fn)

    def __repr__(self):
        return f"BodyParameters({self.body!r}, uncertain={self.uncertain})"


def _log_cholesky(inertia: pin.Inertia) -> np.ndarray:
    """Log-Cholesky parameters ``θ`` of a physically consistent inertia: the inverse of
    ``pin.LogCholeskyParameters(θ)``, from the upper Cholesky factor ``U`` of the 4 × 4
    pseudo-inertia ``J = U Uᵀ``, ``U = e^α [[e^d1, s12, s13, t1], [0, e^d2, s23, t2],
    [0, 0, e^d3, t3], [0, 0, 0, 1]]`` and ``θ = (α, d1, d2, d3, s12, s23, s13, t1, t2, t3)``."""
    J = inertia.toPseudoInertia().toMatrix()
    P = np.eye(4)[::-1]
    try:
        U = P @ np.linalg.cholesky(P @ J @ P) @ P
    except np.linalg.LinAlgError:
        raise InputError("body", "a body with a positive definite pseudo-inertia (log-Cholesky)",
                         "a degenerate one (zero mass or a flat inertia)") from None
    a = U[3, 3]
    U = U / a
    return np.array([np.log(a), *np.log(np.diag(U)[:3]), U[0, 1], U[1, 2], U[0, 2], *U[:3, 3]])
