"""The arm's replay (issue 22): a short trial's record (``--record``), its hand and payload
position covariances against Monte Carlo, and ``superr viz --experiment arm --html`` rendered
in headless Chromium."""

from __future__ import annotations

import json
import os
import subprocess

import numpy as np
import pytest

from superr.cli import main
from superr.experiments import arm

CHROMIUM = "/usr/bin/chromium"
ORANGE = np.array([0xF7, 0x7F, 0x00]) / 255.0
SHORT = {"T": 0.16}  # 8 control steps


@pytest.fixture(scope="module")
def record(tmp_path_factory):
    out = tmp_path_factory.mktemp("arm_rec")
    spec = arm.specs(2, 2, 0, methods=["SuperR-MPC"], settings=SHORT, out=str(out))[0]
    r = arm.trial(spec)
    assert r["record_path"] == os.path.join(out, "arm", "SuperR-MPC", "trial_0000.json")
    with open(r["record_path"]) as f:
        return out, r, json.load(f)


def test_the_record_keeps_joint_states_plans_and_covariances(record):
    _, r, rec = record
    assert rec["model"] == "panda" and rec["experiment"] == "arm" and rec["trial"] == 0
    x, P = np.array(rec["x"]), rec["plans"]
    assert x.shape == (8, 14) and len(rec["t"]) == 8
    np.testing.assert_allclose(x[-1], r["x_final"], atol=0.05)  # the last instant's state
    assert P["k"] == [0, 5]
    N1 = arm.SETTINGS["N"] + 1
    for key in ("hand", "payload"):
        assert np.shape(P[key]) == (2, N1, 3)
    for key in ("Sx_pos", "Sx_payload"):
        S = np.array(P[key])
        assert S.shape == (2, N1, 3, 3)
        assert np.all(np.linalg.eigvalsh(S[:, 1:]) > 0)  # SuperR-MPC: uncertain knots
        assert np.trace(S[0, -1]) > np.trace(S[0, 1])  # growing along the plan
    ob = rec["scene"]["obstacles"][0]
    assert np.shape(ob["centers"]) == (8, 3) and np.shape(ob["cov"]) == (8, 3, 3)
    np.testing.assert_allclose(ob["centers"][0], arm.SETTINGS["obstacle"])


def test_position_covariance_is_j_sigma_jt_monte_carlo():
    from superr.experiments.arm_record import ArmRecorder
    from superr.experiments.arm_setup import ArmGeometry, load_arm

    s = arm.SETTINGS
    robot = load_arm(0.02, s)
    rec = ArmRecorder(robot.pin_model, None, None)
    q = robot.x0[:7]
    A = np.random.default_rng(1).standard_normal((7, 7))
    Sq = 1e-6 * (A @ A.T + np.eye(7))  # ≈ 1 mrad
    P, S = rec.frames(q, Sq)
    geom = ArmGeometry(robot.pin_model, s)
    np.testing.assert_allclose(P, geom.positions(q), atol=1e-12)
    qs = np.random.default_rng(2).multivariate_normal(q, Sq, 20000)
    pts = np.array([geom.positions(qk) for qk in qs])
    for j in range(2):
        C = np.cov(pts[:, j].T)
        assert np.linalg.norm(C - S[j]) < 0.05 * np.linalg.norm(S[j]), (C, S[j])


@pytest.mark.skipif(not os.access(CHROMIUM, os.X_OK),
                    reason=f"{CHROMIUM} not installed (run .ci/setup-chromium as root)")
def test_the_replay_page_renders_in_headless_chromium(record, tmp_path, capsys):
    out, _, _ = record
    html = tmp_path / "arm.html"
    assert main(["viz", str(out), "--trial", "0", "--experiment", "arm",
                 "--html", str(html)]) == 0
    assert "wrote" in capsys.readouterr().out
    page = html.read_text()
    assert len(page) > 5e6  # the meshes are inlined: a self-contained page
    png = tmp_path / "shot.png"
    cmd = [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--use-gl=angle",
           "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
           "--disable-background-networking", "--disable-component-update", "--disable-sync",
           "--no-first-run", "--host-resolver-rules=MAP * ~NOTFOUND",  # no network at all
           f"--user-data-dir={tmp_path / 'profile'}", "--window-size=800,600",
           "--virtual-time-budget=10000", f"--screenshot={png}", f"file://{html}"]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=240)
    assert png.exists(), res.stderr[-2000:]
    import matplotlib.image as mpimg

    im = mpimg.imread(png)[..., :3]
    assert len(np.unique((im.reshape(-1, 3) * 255).astype(np.uint8), axis=0)) > 100
    orange = np.linalg.norm(im - ORANGE, axis=-1) < 0.25  # the payload and the hand's plan
    assert orange.sum() > 200, f"only {orange.sum()} orange pixels"
    grey = (np.ptp(im, axis=-1) < 0.08) & (im.mean(-1) > 0.55)  # the Panda's white links
    assert grey.sum() > 2000, f"only {grey.sum()} link-grey pixels"
