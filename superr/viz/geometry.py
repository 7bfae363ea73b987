"""Geometry for the meshcat scene: chance-constraint ellipsoids, poses, wall tubes.

Ellipsoid semi-axes are ``erf⁻¹(1 − 2δ) √2 · √λ_i`` along the eigenvectors of a position
covariance: the level set the chance back-off uses (:func:`superr.tightening.chance_factor`).
"""

from __future__ import annotations

import numpy as np

from ..exceptions import InputError
from ..tightening import chance_factor


def ellipsoid_axes(covs, delta) -> np.ndarray:
    """``M`` (K, 3, 3) with ``M Mᵀ = Φ⁻¹(1−δ)² Σ`` for covariances (K, 3, 3) or (K, 2, 2):
    ``M`` maps the unit sphere onto the δ chance-constraint ellipsoid (a proper rotation
    times the semi-axes ``erf⁻¹(1 − 2δ) √2 · √λ_i``)."""
    S = np.asarray(covs, dtype=float)
    if S.ndim == 2:
        S = S[None]
    if S.shape[1:] == (2, 2):  # horizontal uncertainty only: a flat ellipsoid
        S = np.pad(S, ((0, 0), (0, 1), (0, 1)))
    if S.shape[1:] != (3, 3) or not np.all(np.isfinite(S)):
        raise InputError("cov", "finite (3, 3) or (2, 2) covariances", str(S.shape))
    lam, V = np.linalg.eigh(0.5 * (S + S.transpose(0, 2, 1)))
    V[:, :, 0] *= np.sign(np.linalg.det(V))[:, None]  # proper rotations decompose cleanly
    axes = np.maximum(chance_factor(delta) * np.sqrt(np.maximum(lam, 0.0)), 1e-6)  # [m]
    return V * axes[:, None, :]


def ellipsoid_transform(center, cov, delta) -> np.ndarray:
    """4×4 transform taking the unit sphere to the δ chance-constraint ellipsoid of ``cov``."""
    T = np.eye(4)
    T[:3, :3] = ellipsoid_axes(cov, delta)[0]
    T[:3, 3] = center
    return T


def _unit_sphere(n_lon=12, n_lat=7):
    """Vertices and faces of a coarse unit sphere (poles + ``n_lat - 1`` rings)."""
    th = np.linspace(0.0, np.pi, n_lat + 1)[1:-1]
    ph = np.linspace(0.0, 2 * np.pi, n_lon, endpoint=False)
    ring = np.stack([np.outer(np.sin(th), np.cos(ph)), np.outer(np.sin(th), np.sin(ph)),
                     np.repeat(np.cos(th)[:, None], n_lon, 1)], -1).reshape(-1, 3)
    verts = np.concatenate([[[0.0, 0.0, 1.0]], ring, [[0.0, 0.0, -1.0]]])
    j = np.arange(n_lon)
    jn = (j + 1) % n_lon
    faces = [np.stack([np.zeros(n_lon, int), 1 + j, 1 + jn], 1)]
    for r in range(n_lat - 2):
        a, b = 1 + r * n_lon, 1 + (r + 1) * n_lon
        faces += [np.stack([a + j, b + j, b + jn], 1), np.stack([a + j, b + jn, a + jn], 1)]
    last, south = 1 + (n_lat - 2) * n_lon, len(verts) - 1
    faces.append(np.stack([last + j, np.full(n_lon, south), last + jn], 1))
    return verts, np.concatenate(faces)


_SPHERE = _unit_sphere()


def ellipsoids_mesh(centers, covs, delta):
    """One triangle mesh of the δ ellipsoids of ``covs`` (K, 3, 3) at ``centers`` (K, 3)."""
    v0, f0 = _SPHERE
    M = ellipsoid_axes(covs, delta)
    verts = np.einsum("kij,vj->kvi", M, v0) + np.asarray(centers, float)[:, None, :3]
    faces = f0[None] + (np.arange(len(M)) * len(v0))[:, None, None]
    return verts.reshape(-1, 3), faces.reshape(-1, 3)


def pose_matrix(position, quaternion=(1.0, 0.0, 0.0, 0.0)) -> np.ndarray:
    """4×4 pose of ``position`` (3,) [m] and unit ``quaternion`` (4,) (w, x, y, z), body →
    world, as a model's ``pose(x)`` returns them (a zero quaternion means the identity)."""
    p = np.asarray(position, dtype=float).reshape(-1)
    q = np.asarray(quaternion, dtype=float).reshape(-1)
    if p.size != 3 or q.size != 4:
        raise InputError("pose", "a position (3,) and a quaternion (w, x, y, z) (4,)",
                         f"{p.size} and {q.size} entries")
    n = np.linalg.norm(q)
    w, a, b, c = q / n if n > 0 else (1.0, 0.0, 0.0, 0.0)
    T = np.eye(4)
    T[:3, :3] = [[1 - 2 * (b * b + c * c), 2 * (a * b - c * w), 2 * (a * c + b * w)],
                 [2 * (a * b + c * w), 1 - 2 * (a * a + c * c), 2 * (b * c - a * w)],
                 [2 * (a * c - b * w), 2 * (b * c + a * w), 1 - 2 * (a * a + b * b)]]
    T[:3, 3] = p
    return T


def as_positions(name, points) -> np.ndarray:
    """Positions (K, 3) [m] from ``points`` (K, 3), or (K, 2) on the floor (z = 0)."""
    pts = np.asarray(points, dtype=float)
    if pts.ndim == 2 and pts.shape[1] == 2:
        pts = np.column_stack([pts, np.zeros(len(pts))])
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise InputError(name, "positions of shape (K, 3) or (K, 2) [m] (a state trajectory "
                         "becomes positions by model.poses(xs)[0])", str(pts.shape))
    return pts


def as_position_covs(name, covs, k) -> np.ndarray:
    """Position covariances (k, 3, 3) [m²] from (k, 3, 3) or planar (k, 2, 2) ones."""
    S = np.asarray(covs, dtype=float)
    if S.shape == (k, 2, 2):
        S = np.pad(S, ((0, 0), (0, 1), (0, 1)))
    if S.shape != (k, 3, 3):
        raise InputError(name, f"shape ({k}, 3, 3) or ({k}, 2, 2)", str(S.shape))
    return S


def _translation(p) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = p
    return T


def _tube(radius, height, n=64):
    """Vertices and faces of an open vertical tube (a wall you can look into) from z = 0."""
    a = np.linspace(0.0, 2 * np.pi, n, endpoint=False)
    ring = np.stack([radius * np.cos(a), radius * np.sin(a), np.zeros(n)], axis=1)
    verts = np.concatenate([ring, ring + [0.0, 0.0, height]])
    i = np.arange(n)
    j = (i + 1) % n
    faces = np.concatenate([np.stack([i, j, n + j], 1), np.stack([i, n + j, n + i], 1)])
    return verts, faces


def _wall_dict(w) -> dict:
    """A record-format wall from a dict or a :class:`~superr.constraints.CylinderWall`."""
    if isinstance(w, dict):
        d = dict(w)
    else:
        d = {"center": getattr(w, "center", None), "radius": getattr(w, "radius", None),
             "side": getattr(w, "side", "outside")}
    if d.get("center") is None or d.get("radius") is None:
        raise InputError("walls", "dicts with 'center' and 'radius' (or CylinderWall objects)",
                         repr(w))
    c = np.asarray(d["center"], dtype=float).reshape(-1)
    if c.size not in (2, 3):
        raise InputError("wall center", "(x, y)", str(c.shape))
    d["center"], d["radius"] = c[:2], float(d["radius"])
    d.setdefault("side", "outside")
    d.setdefault("height", 2.0)  # [m]
    return d
