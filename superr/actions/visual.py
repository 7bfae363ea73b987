"""What a viewer needs from a model: its pose at a state and what it looks like.

A model says where it is with ``pose(x) -> (position (3,) [m], quaternion (w, x, y, z) (4,))``
(body → world) and ``poses(xs)`` for a trajectory, and how it looks with ``visual()``, a
:class:`Visual`: a primitive (sphere, box, cylinder), a mesh file, or a group of those. This
module is plain data and NumPy: no viewer (meshcat, matplotlib) is imported here, so the core
stays free of the ``viz`` extra; :mod:`superr.viz.meshcat` draws a :class:`Visual`.

There is no default pose: guessing which entries of ``x`` are a position would silently draw
the wrong thing (the quadrotor's state holds a velocity and a quaternion, a manipulator's a
joint configuration), so a model without ``pose`` raises :class:`PoseNotImplementedError`.
Models whose state starts with a planar position implement it in one line with
:func:`planar_pose`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..exceptions import InputError, SuperrError

__all__ = ["Visual", "PoseNotImplementedError", "planar_pose", "planar_poses",
           "yaw_quaternion", "stack_poses"]

_SIZES = {"sphere": (1, "(radius,) [m]"), "box": (3, "(lx, ly, lz) [m]"),
          "cylinder": (2, "(radius, height) [m], axis along body z"),
          "mesh": (None, "() or (scale,)"), "group": (0, "()")}
_DEFAULT_SIZE = {"sphere": (0.05,), "box": (0.1, 0.1, 0.1), "cylinder": (0.05, 0.1),
                 "mesh": (), "group": ()}


class PoseNotImplementedError(SuperrError, NotImplementedError):
    """A viewer asked a model for its pose, and the model does not define one."""

    def __init__(self, model: str):
        super().__init__(
            f"{model} does not define pose(x): a viewer needs the position [m] and attitude "
            "quaternion (w, x, y, z) of a state. Implement "
            f"`def pose(self, x): return position, quaternion` on {model} (for a state that "
            "starts with a planar position, `return planar_pose(x[:2], yaw)` from "
            "superr.actions.visual), and optionally `visual()` for its shape.")


@dataclass(frozen=True)
class Visual:
    """How a model looks, in its body frame.

    Parameters
    ----------
    kind : ``"sphere"``, ``"box"``, ``"cylinder"``, ``"mesh"`` or ``"group"``.
    size : sphere ``(radius,)``, box ``(lx, ly, lz)``, cylinder ``(radius, height)`` (axis
        along body z), all [m]; mesh ``()`` or ``(scale,)``; group ``()``. None: a 5 cm
        sphere, a 10 cm cube, a 5 × 10 cm cylinder.
    mesh_path : a ``.dae``, ``.stl`` or ``.obj`` file (``kind="mesh"`` only).
    color : 0xRRGGBB, or None for the viewer's robot colour.
    opacity : 0 (invisible) to 1 (opaque).
    position : offset (3,) [m] of this part in the body frame.
    quaternion : its attitude (w, x, y, z) in the body frame.
    parts : the visuals of a ``"group"``.
    """

    kind: str = "sphere"
    size: tuple | None = None
    mesh_path: str | None = None
    color: int | None = None
    opacity: float = 1.0
    position: tuple = (0.0, 0.0, 0.0)
    quaternion: tuple = (1.0, 0.0, 0.0, 0.0)
    parts: tuple = ()

    def __post_init__(self):
        """Check the fields (sizes per kind, a mesh file for a mesh) and normalise them."""
        if self.kind not in _SIZES:
            raise InputError("Visual.kind", f"one of {', '.join(_SIZES)}", repr(self.kind))
        n, what = _SIZES[self.kind]
        size = _DEFAULT_SIZE[self.kind] if self.size is None else self.size
        size = tuple(float(s) for s in np.asarray(size, dtype=float).reshape(-1))
        if (len(size) not in (0, 1) if n is None else len(size) != n) \
                or not all(np.isfinite(s) and s > 0 for s in size):
            raise InputError(f"Visual({self.kind!r}).size", f"positive {what}", repr(self.size))
        if self.kind == "mesh" and not self.mesh_path:
            raise InputError("Visual.mesh_path", "a mesh file for kind='mesh'", "None")
        if self.kind == "group" and not all(isinstance(p, Visual) for p in self.parts):
            raise InputError("Visual.parts", "a tuple of Visual", repr(self.parts))
        if not 0.0 <= float(self.opacity) <= 1.0:
            raise InputError("Visual.opacity", "a value in [0, 1]", repr(self.opacity))
        object.__setattr__(self, "size", size)
        object.__setattr__(self, "parts", tuple(self.parts))
        object.__setattr__(self, "position", tuple(map(float, self.position)))
        object.__setattr__(self, "quaternion", tuple(map(float, self.quaternion)))


def yaw_quaternion(yaw) -> np.ndarray:
    """Quaternions (..., 4) (w, x, y, z) of rotations by ``yaw`` (...) [rad] about world z."""
    h = 0.5 * np.asarray(yaw, dtype=float)
    z = np.zeros_like(h)
    return np.stack([np.cos(h), z, z, np.sin(h)], axis=-1)


def planar_poses(xy, yaw=None) -> tuple[np.ndarray, np.ndarray]:
    """Poses of planar positions ``xy`` (K, 2) [m] at height 0, heading ``yaw`` (K,) [rad]
    (None: identity attitude): ``positions`` (K, 3) and ``quaternions`` (K, 4)."""
    xy = np.asarray(xy, dtype=float)
    if xy.ndim != 2 or xy.shape[1] != 2:
        raise InputError("xy", "planar positions of shape (K, 2)", str(xy.shape))
    pos = np.column_stack([xy, np.zeros(len(xy))])
    yaw = np.zeros(len(xy)) if yaw is None else np.broadcast_to(yaw, (len(xy),))
    return pos, yaw_quaternion(yaw)


def planar_pose(xy, yaw=0.0) -> tuple[np.ndarray, np.ndarray]:
    """One planar pose: ``(x, y, 0)`` [m] and the quaternion of heading ``yaw`` [rad]."""
    pos, q = planar_poses(np.asarray(xy, dtype=float).reshape(1, 2), yaw)
    return pos[0], q[0]


def stack_poses(model, xs) -> tuple[np.ndarray, np.ndarray]:
    """``model.pose`` at every row of ``xs`` (K, nx): positions (K, 3), quaternions (K, 4)."""
    xs = np.asarray(xs, dtype=float)
    if xs.ndim != 2 or xs.shape[1] != model.nx:
        raise InputError("xs", f"states of shape (K, {model.nx})", str(xs.shape))
    pos, quat = np.zeros((len(xs), 3)), np.tile([1.0, 0.0, 0.0, 0.0], (len(xs), 1))
    for k, x in enumerate(xs):
        pos[k], quat[k] = model.pose(x)
    return pos, quat
