"""The example scripts run in their fast mode and do what they claim."""

from __future__ import annotations

import runpy
from pathlib import Path

import numpy as np
import pytest

import superr
from superr.actions import ActionModelNumDiff, IntegratedActionModelEuler
from superr.constraints import SphereObstacle

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


@pytest.fixture(scope="module")
def diff_drive():
    return runpy.run_path(str(EXAMPLES / "diff_drive.py"), run_name="diff_drive_example")


@pytest.fixture(scope="module")
def toy_quickstart():
    return runpy.run_path(str(EXAMPLES / "toy_quickstart.py"), run_name="toy_quickstart")


@pytest.mark.parametrize("integrator", ["rk4", "euler"])
def test_diff_drive_derivatives_match_numdiff(diff_drive, integrator, rng):
    model = (diff_drive["make_model"](0.1) if integrator == "rk4"
             else IntegratedActionModelEuler(diff_drive["DiffDriveDynamics"](), 0.1))
    num = ActionModelNumDiff(model)
    d, dn = model.create_data(), num.create_data()
    for _ in range(10):
        x = rng.normal(size=3) * [1.0, 1.0, 3.0]
        u = rng.uniform(-15.0, 15.0, size=2)
        p = np.array([0.05 + 0.005 * rng.normal()])
        model.calc_diff(d, x, u, p)
        num.calc_diff(dn, x, u, p)
        assert np.allclose(d.xnext, model.step(x, u, p))
        for name in ("Fx", "Fu", "Fp"):
            assert np.allclose(getattr(d, name), getattr(dn, name), rtol=1e-6, atol=1e-7), name


def test_diff_drive_superr_beats_dto(diff_drive, capsys):
    out = diff_drive["main"](fast=True)
    printed = capsys.readouterr().out
    assert "D-TO" in printed and "SuperR-TO" in printed
    det, rob = out["D-TO"], out["SuperR-TO"]
    assert det["status"] == rob["status"] == "solved"
    assert rob["success"] > det["success"] + 0.3
    assert rob["success"] >= 0.85 and det["success"] < 0.7
    # both plans respect the (estimated) obstacle; SuperR-TO keeps a margin
    assert det["clearance"] >= -1e-6
    assert rob["clearance"] > 0.03
    assert rob["plan"].backoffs[0].min() > 0.0
    # wheel speeds within bounds, and the goal is reached
    bound = diff_drive["OMEGA_MAX"]
    for r in (det, rob):
        assert r["max_wheel_speed"] <= bound + 1e-6
        assert np.linalg.norm(r["plan"].xs[-1, :2] - diff_drive["GOAL"][:2]) < 0.1
    assert rob["cost"] > det["cost"]  # robustness costs something
    assert set(rob["plan"].contributions) == {"state_estimate", "parameters",
                                              "obstacle_estimate[obstacle]"}


def test_diff_drive_html_through_the_standard_viewer(diff_drive, tmp_path, capsys):
    """``--html FILE``: the standard scene and replay draw the robot's box, both plans and
    the obstacle with its δ ellipsoid; no second server, same success numbers."""
    import base64
    import re

    import umsgpack

    pytest.importorskip("meshcat")
    html = tmp_path / "diff_drive.html"
    out = diff_drive["main"](fast=True, html=str(html))
    printed = capsys.readouterr().out
    assert f"wrote {html}" in printed
    assert "success  40.0% of 200" in printed and "success  95.0% of 200" in printed
    text = html.read_text(encoding="utf-8")
    blobs = re.findall(r'base64,([A-Za-z0-9+/=]+)"\)', text)
    cmds = [umsgpack.unpackb(base64.b64decode(b)) for b in blobs]
    objs = {c["path"]: c["object"]["geometries"][0]["type"] for c in cmds
            if c["type"] == "set_object" and c["object"].get("geometries")}
    assert objs["/meshcat/robot/body"] == "BoxGeometry"
    assert {"/meshcat/lines/D-TO", "/meshcat/plan/history/plan0000",
            "/meshcat/obstacles/obstacle0/body",
            "/meshcat/obstacles/obstacle0/ellipsoid"} <= set(objs)
    assert any(c["type"] == "set_animation" for c in cmds)
    assert "_SERVER" not in diff_drive and "show_plain" not in diff_drive
    assert out["SuperR-TO"]["success"] == 0.95


def test_diff_drive_obstacle_source_validates(diff_drive):
    problem, solver, sources = diff_drive["build"]()
    stray = diff_drive["ObstacleEstimate"](SphereObstacle([0.0, 0.0], 0.1), covs=1e-4)
    with pytest.raises(superr.InputError, match="constraint"):
        solver.solve(diff_drive["X0"], sources=[stray], delta=0.1)


def test_toy_quickstart(toy_quickstart, capsys):
    out = toy_quickstart["main"](fast=True)
    printed = capsys.readouterr().out
    assert "D-TO" in printed and "SuperR-TO" in printed
    det, rob = out["D-TO"], out["SuperR-TO"]
    assert det["status"] == rob["status"] == "solved"
    assert rob["plan"].delta == 0.1 and det["plan"].delta == 0.5
    assert rob["cost"] >= det["cost"]
    assert rob["success"] > det["success"] + 0.2
    problem = toy_quickstart["build"]()[0]
    assert problem.max_violation(det["plan"].xs, det["plan"].us) < 1e-6
