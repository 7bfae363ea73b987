"""The meshcat replay of one arm trial (``superr arm --record``, then ``superr viz OUT
--experiment arm --trial N [--html FILE]``): the Panda with its meshes, the payload's sphere,
the table, the obstacle with the δ-ellipsoid of its tracked centre, the hand's executed
path and every stored plan of the hand (orange) and of the payload (purple) with the
δ-ellipsoids of their predicted positions at each knot.

The record is :mod:`superr.experiments.arm_record`'s (``"model": "panda"``); the links are
posed from the recorded joint states by Pinocchio's forward kinematics of the loader's
Panda (fingers locked) and drawn with example-robot-data's visual meshes (a sphere per joint
if the meshes cannot be read). :func:`superr.viz.replay.play` and
:func:`~superr.viz.replay.record_to_html` hand such a record to :func:`play_arm`.
"""

from __future__ import annotations

import functools

import numpy as np

from ..exceptions import InputError

__all__ = ["play_arm", "panda_poses", "PAYLOAD_COLOR", "HAND_PLAN_COLOR"]

PAYLOAD_COLOR = 0xF77F00  # SuperR orange, as the paper's figures
HAND_PLAN_COLOR = 0xF77F00
PAYLOAD_PLAN_COLOR = 0x7B2CBF
LINK_COLOR = 0xD9D9D9
TABLE = {"center": (0.5, 0.0), "size": (0.7, 1.1, 0.03)}  # [m] (x, y), (lx, ly, lz)


@functools.cache
def _panda():
    from ..robots import load

    return load("panda", dt=0.02)  # the experiment's Panda (fingers locked): kinematics only


def panda_poses(xs):
    """Per state of ``xs`` (T, ≥ 7), the (4, 4) world transforms of the Panda's visual
    geometries (T, G, 4, 4) (G = 0 without meshes), of its joints (T, 7, 4, 4) and the
    payload frame's position (T, 3) [m]."""
    import pinocchio as pin

    from ..experiments.arm_setup import PAYLOAD

    r = _panda()
    pm, gm = r.pin_model, r.visual_model
    xs = np.asarray(xs, float)
    if xs.ndim != 2 or xs.shape[1] < pm.nq:
        raise InputError("record x", f"joint states (T, {2 * pm.nv})", str(xs.shape))
    d, gd = pm.createData(), None if gm is None else gm.createData()
    fid = pm.getFrameId(PAYLOAD)
    G, J, P = [], [], []
    for x in xs:
        q = x[:pm.nq]
        pin.framesForwardKinematics(pm, d, q)
        J.append([d.oMi[j].homogeneous for j in range(1, pm.njoints)])
        P.append(d.oMf[fid].translation.copy())
        if gm is not None:
            pin.updateGeometryPlacements(pm, d, gm, gd)
            G.append([M.homogeneous for M in gd.oMg])
    return np.array(G).reshape(len(xs), -1, 4, 4), np.array(J), np.array(P)


def _draw_panda(scene):
    """The Panda's links at ``scene.vis["panda"]``; their node names (meshes or spheres)."""
    from ..actions.visual import Visual

    r, vis = _panda(), scene.vis["panda"]
    vis.delete()
    if r.visual_model is not None:
        names = []
        for k, g in enumerate(r.visual_model.geometryObjects):
            try:
                scene._draw(vis[f"link{k}"]["mesh"],
                            Visual("mesh", mesh_path=g.meshPath, size=(float(g.meshScale[0]),)),
                            LINK_COLOR)
            except InputError:  # an unreadable mesh: the spheres instead
                break
            names.append(f"link{k}")
        else:
            return names, True
    names = [f"joint{j}" for j in range(r.pin_model.njoints - 1)]
    for n in names:
        vis[n].set_object(scene._g.Sphere(0.06), scene._mat(LINK_COLOR))
    return names, False


def _draw_world(scene, rec, s):
    """Table, payload sphere, obstacle and the hand's path; the hand path (T, 3)."""
    g, vis = scene._g, scene.vis
    z = float(rec["scene"].get("table", {}).get("z", s.get("z_table", 0.2)))
    (cx, cy), size = TABLE["center"], TABLE["size"]
    vis["table"].set_object(g.Box(list(size)), scene._mat(0x8C6D46, 0.8))
    vis["table"].set_transform(_T([cx, cy, z - size[2] / 2]))
    vis["payload"].set_object(g.Sphere(float(s.get("r_payload", 0.06))),
                              scene._mat(PAYLOAD_COLOR, 0.9))
    ob = rec["scene"]["obstacles"][0]
    c, S = _at(ob["centers"], -1), _at(ob.get("cov"), -1)
    scene.add_obstacle(0, ob["radius"], c, S, float(rec.get("delta", 0.02)), shape="sphere")
    hand = _hand_path(rec)
    scene.set_path(hand)
    scene.set_camera((0.45, 0.0, 0.35), (1.55, -0.95, 0.95))
    return hand


def _hand_path(rec):
    import pinocchio as pin

    from ..experiments.arm_setup import HAND

    pm = _panda().pin_model
    d, fid, out = pm.createData(), pm.getFrameId(HAND), []
    for x in np.asarray(rec["x"], float):
        pin.framesForwardKinematics(pm, d, x[:pm.nq])
        out.append(d.oMf[fid].translation.copy())
    return np.array(out)


def _T(p):
    T = np.eye(4)
    T[:3, 3] = p
    return T


def _at(seq, i):
    if seq is None or len(seq) == 0:
        return None
    return np.asarray(seq[min(i, len(seq) - 1)] if i >= 0 else seq[i], float)


def _draw_plans(scene, plans, delta):
    """One node per stored plan: the hand's and the payload's lines and δ-ellipsoids."""
    from .geometry import ellipsoids_mesh

    g, root = scene._g, scene.vis["plans"]
    root.delete()
    names = []
    for p in range(len(plans.get("k", []))):
        node, name = root[f"plan{p:04d}"], f"plan{p:04d}"
        for what, S_key, color in (("hand", "Sx_pos", HAND_PLAN_COLOR),
                                   ("payload", "Sx_payload", PAYLOAD_PLAN_COLOR)):
            pos = np.asarray(plans[what][p], float)
            scene._line(node[f"{what}_line"], pos, color, 3.0)
            S = np.asarray(plans[S_key][p], float) if len(plans.get(S_key, [])) else None
            if S is not None and delta < 0.5 and np.any(S):
                verts, faces = ellipsoids_mesh(pos, S + 1e-12 * np.eye(3), delta)
                node[f"{what}_ellipsoids"].set_object(
                    g.TriangularMeshGeometry(verts, faces),
                    scene._mat(color, 0.3, depthWrite=False))
        names.append(name)
    return names


def play_arm(record, scene, speed=1.0, fps=30):
    """Load the arm trial ``record`` (a dict, as stored) into ``scene`` as an animation at
    ``speed`` × real time; it stays on the last frame when it ends."""
    from meshcat.animation import Animation

    from .replay import _key_transform

    if not speed > 0:
        raise InputError("speed", "a positive factor", repr(speed))
    rec, s = record, record.get("settings", {})
    t = np.asarray(rec["t"], float) - float(rec["t"][0])
    links, meshes = _draw_panda(scene)
    _draw_world(scene, rec, s)
    delta = float(rec.get("delta", 0.02))
    plans = rec.get("plans") or {}
    plan_names = _draw_plans(scene, plans, delta)
    G, J, P = panda_poses(rec["x"])
    link_T = G if meshes else J
    ob = rec["scene"]["obstacles"][0]
    anim, vis = Animation(default_framerate=fps), scene.vis
    n_frames = int(np.floor(t[-1] / speed * fps)) + 1
    idx = np.minimum(np.searchsorted(t, np.arange(n_frames) * speed / fps), len(t) - 1)
    for f, i in enumerate(idx):
        with anim.at_frame(vis, f) as fr:
            for k, n in enumerate(links):
                fr["panda"][n].set_transform(link_T[i, k])
            fr["payload"].set_transform(_T(P[i]))
            c, S = _at(ob["centers"], i), _at(ob.get("cov"), i)
            node = fr["obstacles"]["obstacle0"]
            node["body"].set_transform(_T(c))
            if S is not None and delta < 0.5:
                _key_transform(node["ellipsoid"], scene._ellipsoid_at(c, S, delta))
    starts = [float(t[min(k, len(t) - 1)]) / speed * fps for k in plans.get("k", [])]
    for p, name in enumerate(plan_names):  # each plan visible from its solve to the next
        nxt = starts[p + 1] if p + 1 < len(starts) else None
        keys = [(0.0, starts[p] <= 0.0)] + ([(starts[p], True)] if starts[p] > 0 else [])
        keys += [(nxt, False)] if nxt is not None else []
        for fk, val in keys:
            with anim.at_frame(vis, fk) as fr:
                fr["plans"][name].set_property("visible", "boolean", bool(val))
    for k, n in enumerate(links):  # the static scene: the last frame
        vis["panda"][n].set_transform(link_T[-1, k])
    vis["payload"].set_transform(_T(P[-1]))
    scene.set_animation(anim, play=True, repetitions=1)
    return anim
