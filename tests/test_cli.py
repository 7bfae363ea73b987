"""CLI: reproduce's table and JSON, bench contracts (no timing assertions), listings."""

import json

import pytest

from superr import bench, cli


def test_reproduce_prints_one_table_beside_the_paper(tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(cli.QUICK, "toy", 100)
    for name in ("racetrack", "obstacle", "crossing"):
        monkeypatch.setitem(cli.QUICK, name, 1)
    from superr.experiments import arm_cli

    monkeypatch.setattr(arm_cli, "QUICK", {"payloads": 1, "seeds": 1})  # the arm: 1 trial
    out = tmp_path / "rep.json"
    assert cli.main(["reproduce", "--quick", "--quiet", "--workers", "2", "--out",
                     str(tmp_path), "--json", str(out)]) == 0
    text = capsys.readouterr().out
    for token in ("toy", "racetrack", "obstacle", "crossing", "SuperR-MPC", "95% CI",
                  "88.4%", "93.0%", "8.48 ms", "13.57 ms", "beyond the paper: superr arm"):
        assert token in text, token
    r = json.loads(out.read_text())
    exps = {row["experiment"] for row in r["table"]}
    assert exps == {"toy", "racetrack", "obstacle", "crossing"}
    assert [row["method"] for row in r["beyond_the_paper"]] == [
        "D-MPC", "PS-MPC", "SuperR-MPC", "Adaptive-SuperR-MPC"]
    for row in r["table"]:
        if row["experiment"] != "toy":
            assert row["iter_ms"] > 0 and row["ci"][0] <= row["ours"] <= row["ci"][1]
    # the campaign files are resumable: a second run re-uses every finished trial
    lines = {p.name: p.read_text().count("\n") for p in tmp_path.glob("*.jsonl")}
    from superr.experiments.closed_loop import ALL_METHODS

    assert len(lines) == 4 and all(v == len(ALL_METHODS) for v in lines.values())
    assert cli.main(["reproduce", "--quick", "--quiet", "--workers", "1", "--out",
                     str(tmp_path)]) == 0
    assert {p.name: p.read_text().count("\n") for p in tmp_path.glob("*.jsonl")} == lines


@pytest.mark.parametrize("fn,kw", [(bench.bench_toy, {"repeats": 3}),
                                   (bench.bench_quadrotor, {"repeats": 3, "Ns": (8,)}),
                                   (bench.bench_obstacle, {"repeats": 3, "counts": (1, 2)})])
def test_bench_json_contract(fn, kw):
    r = fn(**kw)
    assert r["benchmark"] in ("toy", "quadrotor", "obstacle") and r["rows"]
    for row in r["rows"]:
        assert {"method", "median_ms", "p90_ms", "phases_ms"} <= set(row)
        assert set(row["phases_ms"]) == {"derivatives", "gains", "sensitivities", "qp_build",
                                         "qp_solve", "other"}
        assert row["phases_ms"]["other"] >= 0.0  # the rest of each step: phases add up
        assert row["p90_ms"] >= row["median_ms"] > 0
    print(bench.format_rows(r))


def test_listings(capsys):
    from superr.qp import available_backends

    assert cli.main(["backends", "--repeats", "1", "--steps", "5"]) == 0
    rows = {ln.split()[0]: ln.split() for ln in capsys.readouterr().out.splitlines()[1:]}
    assert set(rows) == set(available_backends())
    costs = {float(r[-1]) for r in rows.values()}  # every backend, the same optimum
    assert max(costs) - min(costs) < 1e-5 and all(r[-2] == "solved" for r in rows.values())
    assert cli.main(["sources"]) == 0
    out = capsys.readouterr().out
    assert "state_estimate" in out and "obstacle_estimate" in out
    with pytest.raises(SystemExit) as exc:   # argparse's choices, in the one-line format
        cli.main(["bench", "nothing"])
    assert exc.value.code == 2
    assert capsys.readouterr().err.startswith("superr: error: argument target")
