"""Tests of superr.experiments.campaign (resume, kill, Dask) and superr.experiments.report."""

from __future__ import annotations

import contextlib
import json
import os
import pathlib
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))  # workers import it too
import _campaign_worker as cw  # noqa: E402

from superr.exceptions import InputError, MissingExtraError, SuperrError
from superr.experiments import report
from superr.experiments.campaign import (
    CampaignMismatchError,
    load_results,
    rng_for,
    run_campaign,
    to_jsonable,
    trial_seeds,
)
from superr.warnings import SuperrWarning

TESTS = pathlib.Path(__file__).resolve().parent


def _lines(path) -> list[dict]:
    return [json.loads(x) for x in pathlib.Path(path).read_text().splitlines()]


@pytest.fixture(scope="module")
def reference():
    """The uninterrupted, in-memory, in-process run of 24 trials."""
    return run_campaign(cw.noisy_trial, cw.make_specs(24), workers=1, progress=False)


# ---------------------------------------------------------------- seeds and conversion


def test_trial_seeds_are_stable():
    assert trial_seeds(7, 3) == [1693125408465869867, 2021251017632032385, 8779501138110131270]
    assert trial_seeds(7, 5)[:3] == trial_seeds(7, 3)
    a = rng_for({"seed": trial_seeds(7, 1)[0]}).normal(size=3)
    b = rng_for({"seed": trial_seeds(7, 1)[0]}).normal(size=3)
    np.testing.assert_array_equal(a, b)
    with pytest.raises(InputError):
        rng_for({"key": "x"})


def test_to_jsonable():
    out = to_jsonable({"a": np.float32(1.5), "b": np.arange(3), "c": (np.bool_(True), None),
                       1: {np.int64(2): pathlib.Path("/x")}})
    assert out == {"a": 1.5, "b": [0, 1, 2], "c": [True, None], "1": {"2": "/x"}}
    json.dumps(out)
    with pytest.raises(TypeError, match=r"result\['o'\]"):
        to_jsonable({"o": object()})


# ---------------------------------------------------------------- determinism and resume


def test_same_results_for_any_worker_count(reference):
    two = run_campaign(cw.noisy_trial, cw.make_specs(24), workers=2, progress=False)
    assert two == reference
    assert [r["key"] for r in two] == [f"t{i:03d}" for i in range(24)]
    assert isinstance(two[0]["result"]["success"], bool)
    assert two[0]["result"]["draws"] == reference[0]["result"]["draws"]


def test_resume_skips_finished_trials(tmp_path, reference):
    path, log = tmp_path / "r.jsonl", tmp_path / "calls.log"
    specs = cw.make_specs(10, log=str(log))
    first = run_campaign(cw.logging_trial, specs[:5], path, workers=2, progress=False)
    assert len(_lines(path)) == 5
    before = path.read_bytes()
    full = run_campaign(cw.logging_trial, specs, path, workers=2, progress=False)
    assert sorted(log.read_text().split()) == [s["key"] for s in specs]  # each run once
    assert path.read_bytes().startswith(before)
    assert sorted(r["key"] for r in _lines(path)) == [s["key"] for s in specs]
    assert full[:5] == first
    assert [r["result"] for r in full] == [r["result"] for r in reference[:10]]
    again = run_campaign(cw.logging_trial, specs, path, workers=2, progress=False)
    assert again == full and len(log.read_text().split()) == 10
    assert load_results(path) == _lines(path)


def _start_victim(path, n_lines: int) -> subprocess.Popen:
    """Start a 2-worker campaign of 24 slow trials in a subprocess; wait for ``n_lines``."""
    env = {**os.environ, "SUPERR_TEST_SLEEP": "0.15",
           "PYTHONPATH": os.pathsep.join([str(TESTS), os.environ.get("PYTHONPATH", "")])}
    code = ("import signal, sys; signal.signal(signal.SIGINT, signal.default_int_handler); "
            "import _campaign_worker as w; w.main(sys.argv[1:])")
    proc = subprocess.Popen([sys.executable, "-c", code, str(path), "24"], env=env,
                            stderr=subprocess.PIPE, start_new_session=True)
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline and proc.poll() is None:
        if path.exists() and path.read_bytes().count(b"\n") >= n_lines:
            return proc
        time.sleep(0.02)
    _reap(proc)
    pytest.fail(f"the campaign ended (rc={proc.returncode}) before writing {n_lines} lines")


def _reap(proc: subprocess.Popen) -> None:
    """Kill what is left of the victim's process group (it is a session of its own)."""
    with contextlib.suppress(ProcessLookupError):
        os.killpg(proc.pid, signal.SIGKILL)
    proc.communicate(timeout=10)


def test_killed_campaign_loses_nothing(tmp_path, reference):
    path = tmp_path / "killed.jsonl"
    proc = _start_victim(path, 4)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(10)
    _reap(proc)
    data = path.read_bytes()
    written = data[: data.rfind(b"\n") + 1]  # the finished trials' lines
    n_written = written.count(b"\n")
    assert 4 <= n_written < 24
    partial = len(data) > len(written)  # killed mid-write: the partial line is dropped
    with pytest.warns(SuperrWarning) if partial else contextlib.nullcontext():
        out = run_campaign(cw.slow_trial, cw.make_specs(24), path, workers=2, progress=False)
    final = path.read_bytes()
    assert final.startswith(written)  # lines written before the kill kept verbatim
    keys = [r["key"] for r in _lines(path)]
    assert sorted(keys) == [f"t{i:03d}" for i in range(24)] and len(set(keys)) == 24
    assert out == reference


def test_keyboard_interrupt_keeps_written_trials(tmp_path, reference):
    path = tmp_path / "interrupted.jsonl"
    proc = _start_victim(path, 3)
    os.kill(proc.pid, signal.SIGINT)
    try:
        _, err = proc.communicate(timeout=15)
    finally:
        _reap(proc)
    assert proc.returncode != 0 and b"KeyboardInterrupt" in err
    n_written = len(_lines(path))  # every line complete and valid
    assert 3 <= n_written < 24
    before = path.read_bytes()
    assert run_campaign(cw.slow_trial, cw.make_specs(24), path, progress=False) == reference
    assert path.read_bytes().startswith(before) and len(_lines(path)) == 24


def test_corrupt_last_line_is_dropped_and_rewritten(tmp_path, reference):
    path = tmp_path / "r.jsonl"
    specs = cw.make_specs(24)
    run_campaign(cw.noisy_trial, specs[:6], path, workers=1, progress=False)
    good = path.read_bytes()
    with open(path, "ab") as f:
        f.write(b'{"key":"t006","spec":{"key":"t0')
    with pytest.warns(SuperrWarning, match=r"line\(s\) \[7\].*rerun"):
        out = run_campaign(cw.noisy_trial, specs[:8], path, workers=1, progress=False)
    assert path.read_bytes().startswith(good)
    assert [r["key"] for r in _lines(path)] == [s["key"] for s in specs[:8]]
    assert out == reference[:8]
    # a complete record whose newline was lost is kept, and the next line starts cleanly
    path.write_bytes(path.read_bytes().rstrip(b"\n"))
    out = run_campaign(cw.noisy_trial, specs[:9], path, workers=1, progress=False)
    assert [r["key"] for r in _lines(path)] == [s["key"] for s in specs[:9]]
    assert out == reference[:9]


def test_mismatched_spec_raises(tmp_path):
    path = tmp_path / "r.jsonl"
    run_campaign(cw.noisy_trial, cw.make_specs(3, seed=1), path, workers=1, progress=False)
    with pytest.raises(CampaignMismatchError, match="different campaign") as info:
        run_campaign(cw.noisy_trial, cw.make_specs(3, seed=2), path, workers=1, progress=False)
    assert isinstance(info.value, SuperrError) and isinstance(info.value, ValueError)


def test_corrupt_middle_line_is_reported_and_its_trial_rerun(tmp_path, reference):
    """0.1: a corrupt record in the middle crashed every cached rerun."""
    path = tmp_path / "r.jsonl"
    specs = cw.make_specs(24)
    run_campaign(cw.noisy_trial, specs[:3], path, workers=1, progress=False)
    lines = path.read_text().splitlines()
    path.write_text("\n".join([lines[0], lines[1][:40] + "garbage", lines[2]]) + "\n")
    with pytest.warns(SuperrWarning, match=r"line\(s\) \[2\].*rerun"):
        out = run_campaign(cw.noisy_trial, specs[:3], path, workers=1, progress=False)
    assert out == reference[:3]
    assert sorted(r["key"] for r in _lines(path)) == [s["key"] for s in specs[:3]]


def test_moved_results_folder_still_resumes(tmp_path):
    """0.1: the campaign identity stored the --out path, so a moved folder did not resume."""
    a, b = tmp_path / "a", tmp_path / "b"
    specs = [dict(s, out=str(a)) for s in cw.make_specs(4)]
    first = run_campaign(cw.noisy_trial, specs, a / "r.jsonl", workers=1, progress=False)
    a.rename(b)
    moved = [dict(s, out=str(b)) for s in cw.make_specs(4)]
    calls = []
    again = run_campaign(lambda s: calls.append(s) or {}, moved, b / "r.jsonl", workers=1,
                         progress=False)
    assert calls == [] and [r["result"] for r in again] == [r["result"] for r in first]


def test_failing_trial_is_recorded(tmp_path):
    path = tmp_path / "r.jsonl"
    out = run_campaign(cw.failing_trial, cw.make_specs(6), path, workers=2, progress=False)
    bad = out[3]["result"]
    assert "ValueError('trial t003 exploded')" == bad["error"]
    assert "failing_trial" in bad["traceback"]
    assert all("error" not in r["result"] for i, r in enumerate(out) if i != 3)
    assert len(_lines(path)) == 6
    rows = report.summarise(out)
    assert sum(r["errors"] for r in rows) == 1 and sum(r["trials"] for r in rows) == 5


def test_bad_inputs():
    with pytest.raises(InputError, match="unique"):
        run_campaign(cw.noisy_trial, [{"key": "a", "seed": 1}] * 2, progress=False)
    with pytest.raises(InputError, match="key"):
        run_campaign(cw.noisy_trial, [{"seed": 1}], progress=False)
    with pytest.raises(InputError, match="workers"):
        run_campaign(cw.noisy_trial, cw.make_specs(2), workers=0, progress=False)
    with pytest.raises(InputError, match="picklable"):
        run_campaign(lambda s: {}, cw.make_specs(2), workers=2, progress=False)


# ---------------------------------------------------------------- Dask


def test_missing_distributed_says_how_to_install(monkeypatch):
    monkeypatch.setitem(sys.modules, "distributed", None)
    with pytest.raises(MissingExtraError, match=r"pip install 'superr\[cluster\]'"):
        run_campaign(cw.noisy_trial, cw.make_specs(2), scheduler="tcp://127.0.0.1:1",
                     progress=False)


def test_dask_cluster_matches_local_run(tmp_path, reference):
    distributed = pytest.importorskip("distributed", reason="needs superr[cluster] (distributed)")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, host="127.0.0.1",
                                  processes=True, dashboard_address=None) as cluster:
        path = tmp_path / "dask.jsonl"
        run_campaign(cw.noisy_trial, cw.make_specs(24)[:10], path,
                     scheduler=cluster.scheduler_address, progress=False)
        out = run_campaign(cw.noisy_trial, cw.make_specs(24), path,
                           scheduler=cluster.scheduler_address, progress=False)
    assert out == reference
    assert sorted(r["key"] for r in _lines(path)) == [r["key"] for r in reference]


# ---------------------------------------------------------------- report


def test_wilson_interval():
    lo, hi = report.wilson_interval(50, 100)
    assert lo == pytest.approx(0.4038, abs=1e-4) and hi == pytest.approx(0.5962, abs=1e-4)
    assert report.wilson_interval(0, 10)[0] == 0.0 and report.wilson_interval(10, 10)[1] == 1.0
    assert report.wilson_interval(95, 100, 0.99)[0] < report.wilson_interval(95, 100)[0]
    assert report.wilson_interval(0, 0) == (0.0, 1.0)
    with pytest.raises(InputError):
        report.wilson_interval(11, 10)


def test_summarise_percentiles_and_table(reference):
    rows = report.summarise(reference, by="method")
    assert [r["method"] for r in rows] == ["a", "b"]
    assert sum(r["trials"] for r in rows) == 24
    succ = sum(r["result"]["success"] for r in reference if r["result"]["method"] == "a")
    assert rows[0]["successes"] == succ and rows[0]["success_rate"] == succ / 12
    assert rows[0]["ci95"] == report.wilson_interval(succ, 12)
    flat = report.summarise([{"method": "x", "success": True}, {"method": "x", "success": False}])
    assert flat[0]["success_rate"] == 0.5
    with pytest.raises(InputError):
        report.summarise([{"method": "x"}])
    p = report.percentiles_ms([0.001, 0.002, 0.003, 0.004])
    assert p == pytest.approx({"mean": 2.5, "median": 2.5, "p90": 3.7})
    table = report.format_table(
        [{"exp": "toy", "ours": report.format_ci(0.95, (0.93, 0.966)), "paper": 0.96, "ms": 1.234},
         {"exp": "quadruped", "ours": "-", "paper": None, "ms": 12.5}],
        ["exp", "ours", "paper", "ms"], ["experiment", "ours (95% CI)", "paper", "ms"],
        formats={"ms": ".1f"})
    assert table.splitlines() == [
        "experiment  ours (95% CI)         paper    ms",
        "----------  --------------------  -----  ----",
        "toy         0.950 [0.930, 0.966]   0.96   1.2",
        "quadruped   -                         -  12.5",
    ]
