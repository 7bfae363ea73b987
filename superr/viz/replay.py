"""Replay stored trials (``--out DIR`` records) in meshcat, live or as a static HTML file.

A record is one JSON file per trial, ``DIR/<experiment>/<method>/trial_NNNN.json``, holding
the true and estimated states ``x``/``x_est`` (T, nx) at times ``t``, the stored plans
(``plans.k`` indices into ``t``, ``plans.xs`` (P, N+1, nx), ``plans.Sx_pos`` (P, N+1, 3, 3)
or planar (P, N+1, 2, 2)) and the scene (walls, obstacles with centres (T, 3) and
covariances (T, 3, 3), the robot radius and the waypoints). An obstacle may add ``"shape"``
(``"cylinder"``, the default, a vertical cylinder from the ground, or ``"sphere"``) and
``"height"`` [m] (default 2); a record may flag ``"nominal": true``.

The replay reads no state layout: positions and attitudes come from a model's
``poses(xs)`` and the robot's look from its ``visual()``. A record may name its model
(``"model"``: ``"quadrotor"``, the default when absent, or ``"linear_toy"``); any other
model (an example's, a user's) is passed as ``model=`` to :func:`build_scene`, :func:`play`
or :func:`record_to_html`; an arm trial's record (``"model": "panda"``, ``superr arm
--record``) is drawn by :mod:`superr.viz.arm_replay`. ``superr viz DIR --trial N --html
FILE`` writes one replay; without ``--html`` it serves it live on 127.0.0.1.
"""

from __future__ import annotations

import glob
import json
import os
import re

import numpy as np

from ..exceptions import InputError, SuperrError

__all__ = ["load_record", "as_record", "record_model", "find_records", "find_record",
           "build_scene", "play", "record_to_html", "add_parser", "cmd_viz"]

_REQUIRED = ("experiment", "method", "trial", "t", "x", "scene")
_TRIAL = re.compile(r"trial_(\d+)\.json$")


def load_record(path) -> dict:
    """Read one trial record; the trajectories become float arrays (see :func:`as_record`)."""
    try:
        with open(path, encoding="utf-8") as f:
            rec = json.load(f)
    except (OSError, json.JSONDecodeError) as exc:
        raise InputError("record", "a readable trial JSON file", f"{path}: {exc}") from None
    return as_record(rec, path)


def as_record(rec: dict, source="record") -> dict:
    """A record dict (as stored, or built in memory) with its trajectories as float arrays.

    Raises :class:`~superr.exceptions.InputError` if a required key is missing or ``x`` is
    not (T, nx) with T = len(t).
    """
    missing = [k for k in _REQUIRED if k not in rec]
    if missing:
        raise InputError("record", f"the keys {', '.join(_REQUIRED)}",
                         f"{source} without {', '.join(missing)}")
    rec = dict(rec)
    rec["t"] = np.asarray(rec["t"], dtype=float)
    rec["x"] = np.asarray(rec["x"], dtype=float)
    if rec["x"].ndim != 2 or rec["x"].shape[0] != len(rec["t"]) or len(rec["t"]) == 0:
        raise InputError("record x", f"shape ({len(rec['t'])}, nx)", str(rec["x"].shape))
    if "x_est" in rec:
        rec["x_est"] = np.asarray(rec["x_est"], dtype=float)
    plans = rec.get("plans") or {}
    rec["plans"] = {**plans, "k": np.asarray(plans.get("k", []), dtype=int),
                    "xs": np.asarray(plans.get("xs", []), dtype=float),
                    "Sx_pos": np.asarray(plans.get("Sx_pos", []), dtype=float)}
    rec["scene"] = dict(rec["scene"])
    obstacles = [dict(ob) for ob in rec["scene"].get("obstacles", [])]
    for ob in obstacles:
        ob["centers"] = np.asarray(ob["centers"], dtype=float)
        if ob.get("cov") is not None:
            ob["cov"] = np.asarray(ob["cov"], dtype=float)
    rec["scene"]["obstacles"] = obstacles
    return rec


def _known_models(dt):
    from ..actions.linear import LinearToyModel
    from ..actions.quadrotor import QuadrotorModel

    return {"quadrotor": lambda: QuadrotorModel(dt), "linear_toy": lambda: LinearToyModel(dt)}


def record_model(record, model=None):
    """The model whose ``poses`` / ``visual`` replay ``record``: ``model`` if given, else
    the one the record names (``"model"``; absent: the quadrotor of the experiments).

    Raises :class:`~superr.exceptions.InputError` for a name superr does not know (pass
    ``model=``) or a model whose ``nx`` is not the record's state size.
    """
    if model is None:
        name = record.get("model") or "quadrotor"
        known = _known_models(float(record.get("dt") or 0.01))
        if name not in known:
            raise InputError("record model", f"one of {', '.join(known)}, or the model "
                             "passed as model= (e.g. record_to_html(path, html, model=m))",
                             repr(name))
        model = known[name]()
    nx = np.shape(record["x"])[1]
    if getattr(model, "nx", None) != nx:
        raise InputError("model", f"a model with nx = {nx} (the record's states)",
                         f"{type(model).__name__} with nx = {getattr(model, 'nx', None)}")
    return model


def _poses(record, model):
    """Positions (T, 3), quaternions (T, 4) of the executed states and plan positions
    (P, N+1, 3) [m], from ``model.poses``."""
    pos, quat = model.poses(record["x"])
    xs = record["plans"]["xs"]
    plan = (model.poses(xs.reshape(-1, xs.shape[-1]))[0].reshape(*xs.shape[:2], 3)
            if len(record["plans"]["k"]) else np.zeros((0, 0, 3)))
    return pos, quat, plan


def find_records(root) -> list[tuple[str, str, int, str]]:
    """All ``(experiment, method, trial, path)`` under ``root``, sorted."""
    out = []
    for p in glob.glob(os.path.join(root, "**", "trial_*.json"), recursive=True):
        m = _TRIAL.search(p)
        if m:
            method_dir = os.path.dirname(p)
            out.append((os.path.basename(os.path.dirname(method_dir)),
                        os.path.basename(method_dir), int(m.group(1)), p))
    return sorted(out)


def find_record(root, trial, method=None, experiment=None) -> str:
    """The path of trial ``trial`` in ``root``; a clear error listing what exists otherwise."""
    allr = find_records(root)
    hits = [r for r in allr if r[2] == int(trial) and (method is None or r[1] == method)
            and (experiment is None or r[0] == experiment)]
    if len(hits) == 1:
        return hits[0][3]
    if not allr:
        raise SuperrError(f"no trial records (*/*/trial_NNNN.json) under {os.fspath(root)!r}; "
                          "run an experiment with --out DIR first")
    groups = {}
    for e, m, k, _ in allr:
        groups.setdefault((e, m), []).append(k)
    listing = "; ".join(f"{e}/{m}: trials {_ranges(ks)}" for (e, m), ks in sorted(groups.items()))
    if not hits:
        raise SuperrError(f"no trial {trial} for experiment={experiment or 'any'}, "
                          f"method={method or 'any'} under {os.fspath(root)!r}. Found {listing}")
    raise SuperrError(f"trial {trial} is ambiguous under {os.fspath(root)!r} (give --experiment "
                      "and/or --method): " + ", ".join(f"{e}/{m}" for e, m, _, _ in hits))


def _ranges(ks) -> str:
    ks, out, i = sorted(set(ks)), [], 0
    while i < len(ks):
        j = i
        while j + 1 < len(ks) and ks[j + 1] == ks[j] + 1:
            j += 1
        out.append(str(ks[i]) if i == j else f"{ks[i]}-{ks[j]}")
        i = j + 1
    return ",".join(out)


def _delta(record) -> float:
    """The record's risk level; none (or 0.5) means deterministic: no ellipsoids."""
    d = record.get("delta")
    return 0.5 if d is None else float(d)


def _obstacle_at(ob, i):
    centers = ob["centers"]
    cov = ob.get("cov")
    j = min(i, len(centers) - 1)
    return centers[j], (None if cov is None or len(cov) == 0 else cov[min(i, len(cov) - 1)])


def build_scene(record, scene, *, at=-1, model=None):
    """Draw a record's (a dict, see :func:`as_record`) static world into ``scene``, with the
    robot (``model``'s visual and pose, see :func:`record_model`), obstacles and plan at
    sample ``at`` (default the last) and the whole executed path."""
    record = as_record(record)
    model = record_model(record, model)
    pos, quat, plan = _poses(record, model)
    sc, delta = record["scene"], _delta(record)
    i = at % len(pos)
    scene.add_walls(sc.get("walls", []))
    if sc.get("waypoints"):
        scene.add_waypoints(sc["waypoints"])
    for j, ob in enumerate(sc.get("obstacles", [])):
        c, S = _obstacle_at(ob, i)
        scene.add_obstacle(j, ob["radius"], c, S, delta, shape=ob.get("shape", "cylinder"),
                           height=ob.get("height", 2.0))
    scene.add_robot(model, "robot")
    scene.set_robot_pose(pos[i], quat[i])
    scene.set_path(pos)
    P = record["plans"]
    if len(P["k"]):
        p = _plan_index(P, i)
        S = P["Sx_pos"][p] if len(P["Sx_pos"]) else None
        scene.set_plan(plan[p], S, delta)
    _aim_camera(scene, pos, sc)
    return scene


def _aim_camera(scene, pos, sc) -> None:
    """Look at the path, the waypoints and the walls from the south-east, above."""
    pts = [pos]
    if sc.get("waypoints"):
        pts.append(np.asarray(sc["waypoints"], float).reshape(-1, 3))
    for w in sc.get("walls", []):  # the walls' bounding boxes at mid height
        c, r = np.asarray(w["center"], float)[:2], float(w["radius"])
        pts.append(np.array([[*(c - r), 1.0], [*(c + r), 1.0]]))
    pts = np.concatenate(pts)
    lo, hi = pts.min(0), pts.max(0)
    span = max(float(np.max(hi - lo)), 2.0)  # [m]
    mid = 0.5 * (lo + hi)
    scene.set_camera(mid, mid + np.array([0.5, -0.9, 0.8]) * span)


def _key_transform(node, T) -> None:
    """Key position, rotation *and scale* of a 4×4 ``T`` = [R diag(s) | p] at a frame
    (meshcat's own ``set_transform`` in an animation keys no scale)."""
    from meshcat.transformations import quaternion_from_matrix

    s = np.linalg.norm(T[:3, :3], axis=0)
    R = np.eye(4)
    R[:3, :3] = T[:3, :3] / s
    w, qx, qy, qz = quaternion_from_matrix(R)
    node.set_property("position", "vector3", T[:3, 3].tolist())
    node.set_property("quaternion", "quaternion", [float(qx), float(qy), float(qz), float(w)])
    node.set_property("scale", "vector3", s.tolist())


def _plan_index(P, i) -> int:
    """The last plan stored at or before sample ``i``."""
    return max(int(np.searchsorted(P["k"], i, side="right")) - 1, 0)


def play(record, scene, speed=1.0, fps=30, *, model=None):
    """Load a meshcat animation of ``record`` into ``scene``: the robot pose (from
    ``model``, see :func:`record_model`), the obstacles with their δ ellipsoids, and each
    stored plan (line, shown from its solve until the next one, and the chance-constraint
    ellipsoid at every knot), at ``speed`` × real time. When it ends it stays on the last
    frame, which is also the scene's static state."""
    if not speed > 0:
        raise InputError("speed", "a positive factor", repr(speed))
    if record.get("model") == "panda":  # an arm trial (superr arm --record)
        from .arm_replay import play_arm

        return play_arm(record, scene, speed=speed, fps=fps)
    from meshcat.animation import Animation

    from .meshcat import COLORS, ellipsoid_transform, pose_matrix

    record = as_record(record)
    model = record_model(record, model)
    build_scene(record, scene, model=model)
    pos, quat, plan = _poses(record, model)
    t = record["t"] - record["t"][0]
    sc, delta = record["scene"], _delta(record)
    obstacles, P, vis = sc.get("obstacles", []), record["plans"], scene.vis
    has_S = bool(len(P["k"]) and len(P["Sx_pos"]) and delta < 0.5)
    anim = Animation(default_framerate=fps)
    n_frames = int(np.floor(t[-1] / speed * fps)) + 1
    idx = np.minimum(np.searchsorted(t, np.arange(n_frames) * speed / fps), len(t) - 1)
    if len(P["k"]):  # the static plan of build_scene gives way to the animated ones
        vis["plan"]["line"].delete()
        vis["plan"]["ellipsoids"].delete()
    if has_S:
        for k in range(P["xs"].shape[1]):
            vis["plan"]["knots"][f"ellipsoid{k}"].set_object(
                scene._g.Sphere(1.0), scene._mat(COLORS["ellipsoid"], 0.25, depthWrite=False))
    for f, i in enumerate(idx):
        with anim.at_frame(vis, f) as fr:
            fr["robot"].set_transform(pose_matrix(pos[i], quat[i]))
            for j, ob in enumerate(obstacles):
                c, S = _obstacle_at(ob, i)
                node = fr["obstacles"][f"obstacle{j}"]
                node["body"].set_transform(scene.obstacle_body_transform(j, c))
                if S is not None and delta < 0.5:
                    _key_transform(node["ellipsoid"], scene._ellipsoid_at(c, S, delta))
            if has_S:
                p = _plan_index(P, i)
                for k, (ck, Sk) in enumerate(zip(plan[p], P["Sx_pos"][p], strict=True)):
                    _key_transform(fr["plan"]["knots"][f"ellipsoid{k}"],
                                   ellipsoid_transform(ck, Sk, delta))
    # one line per stored plan, visible from its solve until the next one
    starts = [float(t[min(k, len(t) - 1)]) / speed * fps for k in P["k"]] + [None]
    for p, ps in enumerate(plan):
        name = f"plan{p:04d}"
        scene._line(vis["plan"]["history"][name], ps, COLORS["plan"], 3.0)
        nxt = starts[p + 1]
        if nxt is not None and nxt <= starts[p]:  # superseded at once: never shown
            keys = [(0.0, False)]
        else:
            keys = [(0.0, starts[p] <= 0.0)] + ([(starts[p], True)] if starts[p] > 0 else [])
            keys += [(nxt, False)] if nxt is not None else []
        for fk, val in keys:
            with anim.at_frame(vis, fk) as fr:
                fr["plan"]["history"][name].set_property("visible", "boolean", bool(val))
    scene.set_animation(anim, play=True, repetitions=1)
    return anim


def record_to_html(record, html_path, *, speed=1.0, scene=None, model=None) -> str:
    """Write a self-contained HTML replay of ``record`` (a record file's path, or a record
    dict) to ``html_path``; ``model`` places and draws the robot (see :func:`record_model`).
    Without ``scene`` a local meshcat server is started for it and stopped after."""
    from .meshcat import MeshcatScene

    _check_html_path(html_path)
    rec = as_record(record) if isinstance(record, dict) else load_record(record)
    if rec.get("model") != "panda":  # (an arm trial: superr.viz.arm_replay poses the Panda)
        model = record_model(rec, model)  # fail before starting a server
    own = scene is None
    scene = MeshcatScene() if own else scene
    try:
        play(rec, scene, speed=speed, model=model)
        return scene.save_html(html_path)
    finally:
        if own:
            scene.close()


def _check_html_path(path, argument: str = "html_path") -> None:
    """``path`` names a file that can be written (not a directory), else an InputError."""
    p = os.fspath(path)
    if os.path.isdir(p) or p.endswith(os.sep):
        raise InputError(argument, "the name of an HTML file to write",
                         f"{p!r}, which is a directory (add a file name, e.g. "
                         f"{os.path.join(p, 'replay.html')!r})")
    folder = os.path.dirname(os.path.abspath(p))
    if os.path.exists(folder) and not os.path.isdir(folder):
        raise InputError(argument, "a path whose folder is a directory", f"{p!r}")


def cmd_viz(a) -> int:
    """Run ``superr viz``: replay the trial live (until Ctrl-C) or write ``--html``; returns 0."""
    if a.html is not None:
        _check_html_path(a.html, "--html")
    path = find_record(a.dir, a.trial, a.method, a.experiment)
    if a.html is None:
        from .meshcat import MeshcatScene

        scene = MeshcatScene(open=a.open)
        play(load_record(path), scene, speed=a.speed)
        print(f"replaying {path} at {scene.url()} (Ctrl-C to stop)")
        try:
            import time

            while True:
                time.sleep(1.0)
        except KeyboardInterrupt:
            pass
        finally:
            scene.close()
        return 0
    out = record_to_html(path, a.html, speed=a.speed)
    print(f"wrote {out} (replay of {path})")
    return 0


def add_parser(subparsers):
    """Add ``superr viz DIR --trial N [--method M] [--experiment E] [--html FILE]``."""
    v = subparsers.add_parser("viz", help="replay a stored trial in meshcat / as static HTML")
    v.add_argument("dir", help="the --out DIR of an experiment")
    v.add_argument("--trial", type=int, required=True, help="trial number")
    v.add_argument("--method", default=None, help="e.g. SuperR-MPC (needed if ambiguous)")
    v.add_argument("--experiment", default=None,
                   help="racetrack, obstacle, crossing, arm or arm_crossing")
    v.add_argument("--html", default=None,
                   help="write a self-contained HTML file (default: serve it live on 127.0.0.1)")
    v.add_argument("--speed", type=float, default=1.0, help="playback speed (default 1)")
    v.add_argument("--open", action="store_true", help="open a browser (live mode)")
    v.set_defaults(fn=cmd_viz)
    return v
