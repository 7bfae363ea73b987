"""Figures, meshcat scenes, static HTML replays (checked in headless Chromium) and the CLI."""

from __future__ import annotations

import json
import os
import shutil
import subprocess

import numpy as np
import pytest

CHROMIUM = "/usr/bin/chromium"
ORANGE = np.array([0xF7, 0x7F, 0x00]) / 255.0


def make_dummy_record(experiment="racetrack", method="SuperR-MPC", trial=0, *, success=True,
                      T=120, dt=0.05, n_plans=4, N=10, obstacles=None, delta=0.02,
                      nominal=False, seed=0):
    """A trial record in the ``--out DIR`` format: a noisy lap (racetrack), or a straight
    line past an obstacle (obstacle, crossing), with stored plans and covariances."""
    rng = np.random.default_rng(seed)
    t = np.arange(T) * dt
    s = t / t[-1]
    if experiment == "racetrack":
        a = -np.pi / 2 + 2 * np.pi * s  # a lap of radius 1.1 around (1, 1)
        c = np.stack([1.0 + 1.1 * np.cos(a), 1.0 + 1.1 * np.sin(a), np.ones(T)], 1)
        walls = [{"center": [1.0, 1.0], "radius": 0.55, "side": "outside", "height": 2.0},
                 {"center": [1.0, 1.0], "radius": 1.65, "side": "inside", "height": 2.0}]
        waypoints = [[0, 2, 1], [2, 2, 1], [2, 0, 1], [0, 0, 1]]
        obstacles = [] if obstacles is None else obstacles
    else:
        c = np.stack([1.5 * s, 0.35 * np.sin(np.pi * s), np.ones(T)], 1)
        walls, waypoints = [], [[1.5, 0.0, 1.0]]
        if obstacles is None:
            moving = experiment == "crossing"
            y = np.linspace(-1.0, 1.0, T) if moving else np.zeros(T)
            oc = np.stack([np.full(T, 0.75), y - (0.35 if not moving else 0.0), np.zeros(T)], 1)
            obstacles = [{"radius": 0.3, "centers": oc.tolist(),
                          "cov": np.tile(np.diag([4e-3, 2e-3, 1e-4]), (T, 1, 1)).tolist()}]
    c = c + rng.normal(0, 0.02, c.shape).cumsum(0) * 0.1
    x = np.zeros((T, 13))
    x[:, :3] = c
    x[:, 3:6] = np.gradient(c, dt, axis=0)
    yaw = 0.3 * np.sin(2 * np.pi * s)
    x[:, 6], x[:, 9] = np.cos(yaw / 2), np.sin(yaw / 2)
    ks = np.linspace(0, T - N - 2, n_plans).astype(int) if n_plans else np.zeros(0, int)
    xs = np.stack([x[k:k + N + 1] for k in ks]) if n_plans else np.zeros((0, N + 1, 13))
    growth = (1e-3 * (1 + np.arange(N + 1)))[None, :, None, None]
    Sx = growth * np.eye(3) * np.array([1.0, 0.6, 0.3])[:, None] if n_plans else np.zeros(0)
    Sx = np.broadcast_to(Sx, (len(ks), N + 1, 3, 3)) if n_plans else np.zeros((0, N + 1, 3, 3))
    rec = {"experiment": experiment, "method": method, "trial": trial, "delta": delta,
           "dt": dt, "success": bool(success),
           "outcome": "success" if success else ("wall" if experiment == "racetrack"
                                                 else "obstacle"),
           "t": t.tolist(), "x": x.tolist(), "x_est": (x + 1e-3).tolist(),
           "plans": {"k": ks.tolist(), "xs": xs.tolist(), "Sx_pos": Sx.tolist()},
           "scene": {"walls": walls, "obstacles": obstacles, "robot_radius": 0.35,
                     "waypoints": waypoints}}
    if nominal:
        rec["nominal"] = True
    return rec


def write_records(root, records):
    paths = []
    for r in records:
        d = os.path.join(root, r["experiment"], r["method"])
        os.makedirs(d, exist_ok=True)
        paths.append(os.path.join(d, f"trial_{r['trial']:04d}.json"))
        with open(paths[-1], "w") as f:
            json.dump(r, f)
    return paths


def _not_one_colour(png):
    import matplotlib.image as mimg

    im = mimg.imread(png)[..., :3]
    assert im.ndim == 3 and im.shape[0] > 50 and im.shape[1] > 50
    assert float(im.reshape(-1, 3).std(0).max()) > 0.02, f"{png} is (nearly) one colour"
    return im


# -- matplotlib figures ----------------------------------------------------------------------
@pytest.fixture(scope="module")
def records():
    methods = ["D-MPC", "PS-MPC", "SuperR-MPC"]
    return {e: {m: [make_dummy_record(e, m, k, success=k % 3 != 0, seed=k, nominal=k == 1)
                    for k in range(4)] for m in methods}
            for e in ("racetrack", "obstacle", "crossing")}


def test_figures_render_non_empty_pngs(tmp_path, records):
    from superr.viz import plots

    rows = [{"method": m, "N": N, "median_ms": 2.0 + 0.1 * N,
             "phases_ms": {"derivatives": 0.5, "sensitivities": 0.05 * N, "qp_solve": 1.0}}
            for m in ("D-MPC", "SuperR-MPC") for N in (8, 20)]
    made = [plots.racetrack_figure(records["racetrack"], tmp_path / "fig4.png"),
            plots.obstacle_figure(records["obstacle"], tmp_path / "fig5.png"),
            plots.crossing_figure(records["crossing"]["SuperR-MPC"], tmp_path / "fig1.png"),
            plots.timing_figure(rows, tmp_path / "timing.png"),
            plots.timing_figure({"rows": [{"method": "D-TO", "median_ms": 1.0,
                                           "phases_ms": {"qp": 0.7}}]}, tmp_path / "t2.png")]
    for png in made:
        assert os.path.getsize(png) > 5000
        _not_one_colour(png)


def test_toy_figure_still_renders(tmp_path):
    from types import SimpleNamespace

    from superr.viz.plots import toy_figure

    rng = np.random.default_rng(0)
    xs = np.stack([np.linspace(0, 1, 21), np.full(21, 0.1)], 1)
    stats = {"paths": xs[None] + rng.normal(0, 0.01, (10, 21, 2)),
             "success_flags": np.arange(10) % 2 == 0, "success_rate": 0.5, "trials": 10}
    settings = {"obstacle": (0.5, 0.2), "radius": 0.175, "y_max": 0.2, "target": (1.0, 0.1)}
    panels = [("D-TO", SimpleNamespace(xs=xs, delta=0.5), stats),
              ("SuperR-TO", SimpleNamespace(xs=xs, delta=0.1), stats)]
    _not_one_colour(toy_figure(panels, settings, str(tmp_path / "toy.png")))


# -- records and the CLI ---------------------------------------------------------------------
def test_find_record_and_clear_errors(tmp_path):
    from superr.exceptions import SuperrError
    from superr.viz.replay import find_record, load_record

    write_records(tmp_path, [make_dummy_record("racetrack", "D-MPC", k) for k in (0, 1, 2, 5)]
                  + [make_dummy_record("obstacle", "SuperR-MPC", 3)])
    p = find_record(tmp_path, 3)
    assert p.endswith(os.path.join("obstacle", "SuperR-MPC", "trial_0003.json"))
    rec = load_record(p)
    assert rec["x"].shape == (120, 13) and rec["plans"]["xs"].shape == (4, 11, 13)
    listing = r"obstacle/SuperR-MPC: trials 3; racetrack/D-MPC: trials 0-2,5"
    with pytest.raises(SuperrError, match=listing):
        find_record(tmp_path, 7)
    with pytest.raises(SuperrError, match="no trial 3 for experiment=racetrack"):
        find_record(tmp_path, 3, experiment="racetrack")
    write_records(tmp_path, [make_dummy_record("crossing", "SuperR-MPC", 3)])
    with pytest.raises(SuperrError, match="ambiguous"):
        find_record(tmp_path, 3)
    with pytest.raises(SuperrError, match="no trial records"):
        find_record(tmp_path / "empty", 0)
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"experiment": "obstacle"}))
    with pytest.raises(ValueError, match="without method, trial, t, x, scene"):
        load_record(bad)


def _viz_main(argv):
    import argparse

    from superr import cli

    parser = cli.build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    if "viz" not in sub.choices:  # until superr.cli registers it itself
        from superr.viz.replay import add_parser

        add_parser(sub)
    args = parser.parse_args(argv)
    try:
        return args.fn(args)
    except cli.SuperrError as exc:
        return f"superr: error: {exc}"


def _commands(html):
    """The meshcat commands embedded in a static page, decoded."""
    import base64
    import re

    import umsgpack

    blobs = re.findall(r'fetch\("data:application/octet-binary;base64,([A-Za-z0-9+/=]+)"\)',
                       html)
    return [umsgpack.unpackb(base64.b64decode(b)) for b in blobs]


def test_cli_viz_writes_offline_html(tmp_path, capsys):
    write_records(tmp_path, [make_dummy_record("crossing", "SuperR-MPC", 3)])
    html = tmp_path / "replay.html"
    assert _viz_main(["viz", str(tmp_path), "--trial", "3", "--html", str(html)]) == 0
    assert "wrote" in capsys.readouterr().out
    text = html.read_text()
    import re

    assert not re.search(r"<script[^>]*\bsrc\s*=", text), "external script"
    assert not re.search(r"<link[^>]*\bhref\s*=\s*[\"']?https?:", text)
    urls = set(re.findall(r"https?://[^\s\"'<>)]+", text))
    assert urls <= {"http://www.w3.org/1999/xhtml"}, urls
    cmds = _commands(text)
    kinds = {c["type"] for c in cmds}
    assert {"set_object", "set_transform", "set_animation"} <= kinds
    anim = next(c for c in cmds if c["type"] == "set_animation")["animations"]
    paths = {a["path"] for a in anim}
    assert "/meshcat/robot" in paths and "/meshcat/obstacles/obstacle0/body" in paths
    assert any(p.startswith("/meshcat/plan/history/") for p in paths)
    msg = _viz_main(["viz", str(tmp_path), "--trial", "9", "--html", str(html)])
    assert "no trial 9" in msg and "crossing/SuperR-MPC: trials 3" in msg


# -- meshcat: geometry, live scene, server binding -------------------------------------------
def test_ellipsoid_is_the_chance_constraint_level_set():
    from superr.tightening import chance_factor
    from superr.viz.meshcat import ellipsoid_transform, pose_matrix

    rng = np.random.default_rng(1)
    A = rng.normal(size=(3, 3))
    S = A @ A.T * 1e-2
    T = ellipsoid_transform([1.0, 2.0, 3.0], S, 0.02)
    M = T[:3, :3]
    assert np.allclose(M @ M.T, chance_factor(0.02) ** 2 * S)  # unit sphere -> level set
    assert np.linalg.det(M) > 0 and np.allclose(T[:3, 3], [1, 2, 3])
    P = pose_matrix([1, 2, 3], [np.cos(np.pi / 4), 0, 0, np.sin(np.pi / 4)])  # yaw 90°
    assert np.allclose(P[:3, :3] @ [1, 0, 0], [0, 1, 0]) and np.allclose(P[:3, 3], [1, 2, 3])


def test_missing_meshcat_says_what_to_install(monkeypatch):
    import sys

    from superr.viz.meshcat import MeshcatScene

    monkeypatch.setitem(sys.modules, "meshcat", None)
    with pytest.raises(ImportError, match="pip install"):
        MeshcatScene()


def _listening(pid):
    """(ip, port) of the TCP sockets process ``pid`` listens on."""
    try:
        import psutil
    except ImportError:
        psutil = None
    if psutil is not None:
        proc = psutil.Process(pid)
        conns = (proc.net_connections if hasattr(proc, "net_connections")
                 else proc.connections)(kind="inet")
        return {(c.laddr.ip, c.laddr.port) for c in conns if c.status == psutil.CONN_LISTEN}
    if shutil.which("ss") is None:
        pytest.skip("neither psutil nor ss is available to list listening sockets")
    out = subprocess.run(["ss", "-ltnpH"], capture_output=True, text=True).stdout
    found = set()
    for line in out.splitlines():
        if f"pid={pid}," in line:
            ip, _, port = line.split()[3].rpartition(":")
            found.add((ip.strip("[]"), int(port)))
    return found


def test_live_scene_listens_on_loopback_only_and_shuts_down(tmp_path):
    import warnings

    from superr.viz.meshcat import LiveViewer, MeshcatScene

    rec = make_dummy_record("obstacle", T=30, n_plans=2)
    with MeshcatScene() as scene:
        pid = scene.server_pid
        socks = _listening(pid)
        assert len(socks) >= 2, socks  # the zmq and the web socket
        assert {ip for ip, _ in socks} == {"127.0.0.1"}, socks
        assert scene.url().startswith("http://127.0.0.1:")
        scene.add_quadrotor("fallback", mesh_path=False)
        scene.add_walls([{"center": [0, 0], "radius": 1.0, "side": "inside"}])
        live = LiveViewer(scene, every=2)
        xs = np.asarray(rec["plans"]["xs"][0])
        S = np.asarray(rec["plans"]["Sx_pos"][0])
        ob = {"center": [0.75, -0.3, 0.0], "cov": np.eye(3) * 1e-3, "radius": 0.3}
        for k in range(4):
            live.update(np.asarray(rec["x"][k]), xs, S, [ob])
        assert live.calls == 4 and len(live._path) == 2 and 0 in scene._obstacles
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            live.update(np.asarray(rec["x"][5]), xs, S[:3])  # wrong Sx shape: warned, not raised
            live.update(np.asarray(rec["x"][6]), xs, S[:3])
            live.update(np.asarray(rec["x"][7]), xs, S[:3])
        assert len(caught) == 1 and "LiveViewer" in str(caught[0].message)
        html = scene.static_html()
        assert "MeshCat.Viewer" in html and len(_commands(html)) > 10
        from superr.viz.replay import load_record, play

        bare = make_dummy_record("racetrack", "D-MPC", n_plans=0, delta=None, T=20)
        bare_path = write_records(tmp_path, [bare])[0]
        play(load_record(bare_path), scene, speed=2.0)  # no plans, no obstacles, no δ
    import psutil

    assert not psutil.pid_exists(pid) or psutil.Process(pid).status() == psutil.STATUS_ZOMBIE


# -- models supply their pose and look; the scene and the replay use them --------------------
@pytest.fixture(scope="module")
def diff_drive():
    import runpy
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "examples" / "diff_drive.py"
    return runpy.run_path(str(path), run_name="diff_drive_example")


def _objects(cmds):
    """``{path: geometry type}`` of the ``set_object`` commands, and ``{path: 4×4}`` of the
    ``set_transform`` ones (meshcat's matrices are column-major)."""
    objs = {c["path"]: c["object"]["geometries"][0] for c in cmds
            if c["type"] == "set_object" and c["object"].get("geometries")}
    tfs = {c["path"]: np.asarray(c["matrix"]).reshape(4, 4).T for c in cmds
           if c["type"] == "set_transform"}
    return objs, tfs


def test_models_supply_their_poses(diff_drive, rng):
    from superr.actions import ActionModelNumDiff, IntegratedActionModelEuler, LinearToyModel
    from superr.actions.linear import LinearToyDynamics
    from superr.actions.quadrotor import QuadrotorModel, quat_to_rot
    from superr.actions.visual import PoseNotImplementedError, Visual
    from superr.exceptions import InputError
    from superr.viz.geometry import pose_matrix

    quad = QuadrotorModel(0.01)
    xs = np.array([quad.state.integrate(quad.state.zero(), rng.normal(size=12))
                   for _ in range(5)])
    xs[:, 6:10] *= 2.0  # not unit: the pose normalises
    pos, quat = quad.poses(xs)
    assert np.allclose(pos, xs[:, :3]) and np.allclose(np.linalg.norm(quat, axis=1), 1.0)
    for x, p, q in zip(xs, pos, quat, strict=True):
        T = pose_matrix(*quad.pose(x))
        assert np.allclose(T[:3, :3], quat_to_rot(x[6:10] / 2.0)) and np.allclose(T[:3, 3], p)
        assert np.allclose(quad.pose(x)[1], q)
    with pytest.raises(InputError, match=r"x: expected shape \(13,\)"):
        quad.pose(xs[0, :12])
    assert quad.visual().kind in ("mesh", "group")

    toy = LinearToyModel()
    p, q = toy.pose([0.3, -0.2])
    assert np.allclose(p, [0.3, -0.2, 0.0]) and np.allclose(q, [1, 0, 0, 0])
    P, Q = toy.poses(np.array([[0.0, 1.0], [2.0, 3.0]]))
    assert np.allclose(P, [[0, 1, 0], [2, 3, 0]]) and np.allclose(Q, [[1, 0, 0, 0]] * 2)
    assert toy.visual() == Visual("sphere", (0.03,))

    dd = diff_drive["make_model"](0.1)
    for th in (0.0, 0.7, np.pi / 2, -2.5, 7.0):  # θ unwrapped
        T = pose_matrix(*dd.pose([1.0, 2.0, th]))
        assert np.allclose(T[:3, 0], [np.cos(th), np.sin(th), 0.0])  # body x = heading
        assert np.allclose(T[:3, 3], [1.0, 2.0, 0.0])
    X = rng.normal(size=(6, 3))
    loop = [dd.pose(x) for x in X]
    assert np.allclose(dd.poses(X)[0], [a for a, _ in loop])
    assert np.allclose(dd.poses(X)[1], [b for _, b in loop])
    euler = IntegratedActionModelEuler(diff_drive["DiffDriveDynamics"](), 0.1)
    assert np.allclose(euler.pose([1.0, 2.0, 0.5])[1], dd.pose([1.0, 2.0, 0.5])[1])
    assert dd.visual().kind == "box"

    with pytest.raises(PoseNotImplementedError, match="LinearToyDynamics does not define"):
        IntegratedActionModelEuler(LinearToyDynamics(), 0.01).poses(np.zeros((2, 2)))
    class NoPose(IntegratedActionModelEuler):  # a model that says nothing about its pose
        pass

    with pytest.raises(NotImplementedError, match="Implement `def pose"):
        NoPose(LinearToyDynamics(), 0.01).pose([0.0, 0.0])
    p_nd, q_nd = ActionModelNumDiff(toy).pose([0.3, -0.2])   # the wrapped model's pose
    np.testing.assert_allclose(p_nd, [0.3, -0.2, 0.0])
    np.testing.assert_allclose(q_nd, [1.0, 0.0, 0.0, 0.0])
    with pytest.raises(InputError, match="Visual"):
        Visual("box", (0.1, 0.2))
    with pytest.raises(InputError, match="mesh_path"):
        Visual("mesh")


@pytest.fixture(scope="module")
def scene():
    from superr.viz.meshcat import MeshcatScene

    with MeshcatScene() as sc:
        yield sc


def test_scene_draws_a_toy_plan_and_a_diff_drive_robot(scene, diff_drive):
    from superr.actions import LinearToyModel
    from superr.viz.meshcat import LiveViewer

    toy = LinearToyModel()
    xs = np.stack([np.linspace(0.0, 1.0, 11), np.full(11, 0.1)], 1)
    S = np.tile(np.diag([1e-3, 4e-4]), (11, 1, 1))  # planar covariances
    live = LiveViewer(scene, every=1, delta=0.1, model=toy, robot="toy")
    live.update(xs[3], xs, S, [{"center": [0.5, 0.2], "radius": 0.175, "cov": S[0]}])
    assert not live.failed
    dd = diff_drive["make_model"](0.1)
    scene.set_state(dd, [1.0, -1.0, np.pi / 2], name="dd")
    objs, tfs = _objects(_commands(scene.static_html()))
    assert objs["/meshcat/toy/body"]["type"] == "SphereGeometry"
    assert objs["/meshcat/toy/body"]["radius"] == pytest.approx(0.03)
    assert np.allclose(tfs["/meshcat/toy"][:3, 3], [0.0 + 0.3, 0.1, 0.0])
    assert "/meshcat/plan/line" in objs and "/meshcat/plan/ellipsoids" in objs
    assert "/meshcat/obstacles/obstacle0/body" in objs
    box = objs["/meshcat/dd/body"]
    assert box["type"] == "BoxGeometry"
    assert (box["width"], box["height"], box["depth"]) == pytest.approx((0.26, 0.3, 0.1))
    T = tfs["/meshcat/dd"]
    assert np.allclose(T[:3, 3], [1.0, -1.0, 0.0]) and np.allclose(T[:3, 0], [0, 1, 0])
    from superr.exceptions import InputError

    with pytest.raises(InputError, match=r"positions of shape \(K, 3\)"):
        scene.set_plan(np.zeros((11, 13)))  # states are not positions: model.poses(xs)[0]


def _diff_drive_record(model, T=25):
    us = np.tile([9.0, 11.0], (T - 1, 1))  # a left turn
    xs = model.rollout([0.0, 0.0, 0.0], us)
    S = np.tile(np.diag([4e-4, 1e-4]), (T, 1, 1))
    return {"experiment": "diff_drive", "method": "SuperR-TO", "trial": 0, "model": "diff_drive",
            "dt": 0.1, "delta": 0.05, "t": 0.1 * np.arange(T), "x": xs,
            "plans": {"k": [0, 10], "xs": [xs[:11], xs[10:21]], "Sx_pos": [S[:11], S[:11]]},
            "scene": {"obstacles": [{"radius": 0.2, "centers": [[1.0, 0.5, 0.0]],
                                     "cov": [0.03**2 * np.eye(2)], "height": 0.3}]}}


def test_replay_of_a_diff_drive_record_to_html(tmp_path, diff_drive, scene):
    from superr.exceptions import InputError
    from superr.viz.replay import record_to_html

    model = diff_drive["make_model"](0.1)
    rec = _diff_drive_record(model)
    with pytest.raises(InputError, match="model="):  # not a model superr knows by name
        record_to_html(rec, tmp_path / "no.html", scene=scene)
    with pytest.raises(InputError, match="nx = 3"):
        record_to_html(rec, tmp_path / "no.html", scene=scene, model=_toy())
    html = record_to_html(rec, tmp_path / "dd.html", model=model)
    cmds = _commands(open(html, encoding="utf-8").read())
    objs, _ = _objects(cmds)
    assert objs["/meshcat/robot/body"]["type"] == "BoxGeometry"
    assert "/meshcat/obstacles/obstacle0/ellipsoid" in objs
    assert {"/meshcat/plan/history/plan0000", "/meshcat/plan/history/plan0001"} <= set(objs)
    anim = next(c for c in cmds if c["type"] == "set_animation")["animations"]
    robot = next(a for a in anim if a["path"] == "/meshcat/robot")["clip"]["tracks"]
    pos = next(t for t in robot if t["name"] == ".position")
    quat = next(t for t in robot if t["name"] == ".quaternion")
    last = np.asarray(pos["keys"][-1]["value"])
    assert np.allclose(last, [*rec["x"][-1, :2], 0.0], atol=1e-6)
    qx, qy, qz, qw = quat["keys"][-1]["value"]  # three.js order
    assert np.isclose(2 * np.arctan2(qz, qw), rec["x"][-1, 2]) and abs(qx) + abs(qy) < 1e-9
    knots = [a["path"] for a in anim if a["path"].startswith("/meshcat/plan/knots/")]
    assert len(knots) == 11  # the δ ellipsoid at every knot of a plan


def _toy():
    from superr.actions import LinearToyModel

    return LinearToyModel()


# -- the static HTML in a real browser -------------------------------------------------------
@pytest.mark.skipif(not os.access(CHROMIUM, os.X_OK),
                    reason=f"{CHROMIUM} not installed (run .ci/setup-chromium as root)")
def test_static_html_renders_in_headless_chromium(tmp_path):
    from superr.viz.replay import record_to_html

    rec_path = write_records(tmp_path, [make_dummy_record("racetrack", trial=1)])[0]
    html = record_to_html(rec_path, tmp_path / "replay.html")
    png = tmp_path / "shot.png"
    cmd = [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--use-gl=angle",
           "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
           "--disable-background-networking", "--disable-component-update", "--disable-sync",
           "--no-first-run", "--host-resolver-rules=MAP * ~NOTFOUND",  # no network at all
           f"--user-data-dir={tmp_path / 'profile'}", "--window-size=800,600",
           "--virtual-time-budget=10000", f"--screenshot={png}",
           f"file://{os.path.abspath(html)}"]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=90)
    assert png.exists(), res.stderr[-2000:]
    im = _not_one_colour(png)
    assert len(np.unique((im.reshape(-1, 3) * 255).astype(np.uint8), axis=0)) > 100
    orange = np.linalg.norm(im - ORANGE, axis=-1) < 0.25  # the robot and its plan
    assert orange.sum() > 200, f"only {orange.sum()} orange pixels"


def test_live_hook_follows_a_closed_loop_trial():
    """`--viz`: the live hook draws short trials; the server is loopback-only; a viewer error
    never reaches the loop."""
    from superr.experiments import obstacle
    from superr.experiments import racetrack as rt
    from superr.viz.live import LiveHook
    from superr.warnings import SuperrWarning

    hook = LiveHook(every=5)
    scene = hook.scene
    empty = len(scene.static_html())
    try:
        out = rt.trial(rt.specs(trials=1, methods=["SuperR-MPC"], settings={"T": 0.3})[0],
                       hooks=[hook])
        assert out["success"]
        viewer = hook.viewer
        assert viewer.calls == 30 and not viewer.failed and not hook.failed
        assert len(scene.static_html()) > empty + 5000  # robot, plan, ellipsoids, walls
        assert scene.url().startswith("http://127.0.0.1:")
        spec = obstacle.specs(trials=1, methods=["SuperR-MPC"], settings={"T": 0.1})[0]
        assert obstacle.trial(spec, hooks=[hook])["success"]
        assert hook.viewer is not viewer and hook.viewer.calls == 5
        assert 0 in scene._obstacles  # drawn where the plan predicted it
    finally:
        scene.close()

    class Broken:  # a scene that fails: warned once, the trial goes on
        def add_walls(self, walls):
            raise RuntimeError("no display")

    bad = LiveHook(every=1, scene=Broken())
    with pytest.warns(SuperrWarning, match="no display"):
        out = rt.trial(rt.specs(trials=1, methods=["D-MPC"], settings={"T": 0.05})[0],
                       hooks=[bad])
    assert out["success"] and bad.failed and bad.viewer is None
