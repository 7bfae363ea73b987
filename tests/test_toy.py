"""The toy experiment: statistics, determinism across worker counts, CLI contract."""

import json

import numpy as np
import pytest

from superr import cli
from superr.experiments import toy


@pytest.fixture(scope="module")
def plans():
    problem, solver, sources, x0 = toy.build()
    det = solver.solve(x0)
    rob = solver.solve(x0, sources=sources, delta=0.1, xs=det.xs, us=det.us)
    return det, rob


def test_robust_plan_succeeds_more_often(plans):
    det, rob = plans
    sd = toy.evaluate(det, 2000, seed=3, workers=1, progress=False)
    sr = toy.evaluate(rob, 2000, seed=3, workers=1, progress=False)
    # paper: D-TO "nearly half fail", SuperR-TO (0.1) 88.4 %
    assert 0.35 < sd["success_rate"] < 0.65
    assert sr["success_rate"] > 0.8
    assert sr["success_rate"] > sd["success_rate"] + 0.25
    assert sd["obstacle_failures"] > sd["wall_failures"]  # "primarily due to collisions"


def test_numbers_do_not_depend_on_worker_count(plans):
    det, _ = plans
    a = toy.evaluate(det, 500, seed=11, workers=1, progress=False, chunk=50)
    b = toy.evaluate(det, 500, seed=11, workers=2, progress=False, chunk=50)
    np.testing.assert_array_equal(a["success_flags"], b["success_flags"])
    c = toy.evaluate(det, 500, seed=12, workers=1, progress=False, chunk=50)
    assert not np.array_equal(a["success_flags"], c["success_flags"])


def test_cli_toy_writes_the_json_contract(tmp_path, capsys):
    out = tmp_path / "r.json"
    rc = cli.main(["toy", "--trials", "200", "--seed", "1", "--workers", "1", "--quiet",
                   "--out", str(tmp_path), "--json", str(out)])
    assert rc == 0
    text = capsys.readouterr().out
    assert "88.4%" in text and "lowest feasible delta" in text
    r = json.loads(out.read_text())
    assert r["experiment"] == "toy"
    methods = [row["method"] for row in r["results"]]
    assert methods[0] == "D-TO" and "SuperR-TO" in methods
    for row in r["results"]:
        assert {"method", "delta", "feasible", "trials", "successes", "success_rate",
                "plan"} <= set(row)
        assert {"x", "u", "cost"} <= set(row["plan"])
        assert np.shape(row["plan"]["x"]) == (21, 2) and np.shape(row["plan"]["u"]) == (20, 2)
        if row["feasible"]:
            assert row["trials"] == 200 and row["successes"] == round(200 * row["success_rate"])
    assert 0.045 <= r["lowest_feasible_delta"] <= 0.052
    assert r["paper"]["lowest_feasible_delta"] == 0.048
    assert (tmp_path / "toy_fig2.png").stat().st_size > 10000


def test_cli_reports_superr_errors_cleanly(capsys):
    assert cli.main(["toy", "--trials", "10", "--qp", "nope", "--quiet"]) == 2
    assert "qp: expected one of" in capsys.readouterr().err
