"""The command line never ends in a traceback (issue 11, items 4, 5 and 9).

Every argument is checked before any work: a bad one is one line ``superr: error: …`` and
exit status 2. A campaign in which trials errored exits non-zero and names the first error.
"""

import json
import os
import time

import pytest

from superr import cli
from superr.qp import DEFAULT_QP


def run(argv, capsys):
    """Exit status and stderr lines of ``superr ARGV`` (argparse errors included)."""
    try:
        code = cli.main(argv)
    except SystemExit as exc:
        code = exc.code
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    return code, err


def one_line_error(code, err, *words):
    assert code == 2, (code, err)
    assert len(err) == 1 and err[0].startswith("superr: error:"), err
    for w in words:
        assert w in err[0], (w, err[0])


@pytest.mark.parametrize("argv,words", [
    (["toy", "--trials", "0"], ["--trials", "positive"]),
    (["toy", "--trials", "-1"], ["--trials"]),
    (["toy", "--seed", "-1"], ["--seed", "non-negative"]),
    (["toy", "--workers", "0"], ["--workers"]),
    (["toy", "--qp", "nonsense"], ["--qp", "piqp"]),
    (["racetrack", "--trials", "1", "--source", "process_noise:nan"], ["--source", "SQ"]),
    (["racetrack", "--trials", "1", "--source", "no_such_source"], ["--source"]),
    (["racetrack", "--trials", "1", "--scheduler", "nonsense"], ["--scheduler", "tcp://"]),
    (["bench", "toy", "--repeats", "0"], ["--repeats"]),
    (["bench", "nothing"], ["target"]),
    (["reproduce", "--seed", "-2"], ["--seed"]),
])
def test_bad_arguments_are_one_line_and_exit_2(argv, words, capsys, tmp_path):
    t = time.perf_counter()
    code, err = run(argv + (["--out", str(tmp_path)] if argv[0] != "bench" else []), capsys)
    one_line_error(code, err, *words)
    assert time.perf_counter() - t < 30  # rejected before any work (a generous bound)


def test_out_naming_a_file_and_json_naming_a_directory(capsys, tmp_path):
    f = tmp_path / "a_file"
    f.write_text("x")
    one_line_error(*run(["toy", "--trials", "5", "--out", str(f)], capsys), "--out", "file")
    one_line_error(*run(["toy", "--trials", "5", "--out", str(tmp_path), "--json",
                         str(tmp_path)], capsys), "--json", "directory")
    one_line_error(*run(["bench", "toy", "--repeats", "1", "--json", str(tmp_path)], capsys),
                   "--json")


def test_unreachable_scheduler_is_rejected_quickly(capsys, tmp_path):
    pytest.importorskip("distributed")
    t = time.perf_counter()
    code, err = run(["racetrack", "--trials", "1", "--out", str(tmp_path), "--scheduler",
                     "tcp://127.0.0.1:1"], capsys)
    one_line_error(code, err, "--scheduler", "reachable")
    assert time.perf_counter() - t < 15


def test_toy_is_a_resumable_campaign(capsys, tmp_path):
    """0.1: `superr toy` wrote no per-trial records, so it could not resume."""
    argv = ["toy", "--trials", "200", "--quiet", "--out", str(tmp_path), "--json",
            str(tmp_path / "a.json"), "--workers", "1"]
    assert cli.main(argv) == 0
    folder = tmp_path / f"toy_0_200_{DEFAULT_QP}"
    files = sorted(os.listdir(folder))
    assert files and all(f.endswith(".jsonl") for f in files)
    first = json.loads((tmp_path / "a.json").read_text())["results"]
    # a run killed halfway: drop the second half of one plan's chunks, then resume
    path = folder / files[-1]
    lines = path.read_text().splitlines()
    path.write_text("\n".join(lines[: len(lines) // 2]) + "\n")
    argv2 = argv[:-2] + ["--workers", "2", "--json", str(tmp_path / "b.json")]
    assert cli.main(argv2) == 0
    second = json.loads((tmp_path / "b.json").read_text())["results"]
    assert [r["success_rate"] for r in first] == [r["success_rate"] for r in second]
    assert len(path.read_text().splitlines()) == len(lines)


def test_a_campaign_with_errored_trials_exits_non_zero(capsys, tmp_path, monkeypatch):
    from superr.experiments import racetrack

    def broken(spec, hooks=()):
        raise RuntimeError("broken trial")

    monkeypatch.setattr(racetrack, "trial", broken)
    code = cli.main(["racetrack", "--trials", "1", "--workers", "1", "--quiet", "--no-record",
                     "--out", str(tmp_path)])
    err = capsys.readouterr().err
    assert code == 1
    assert "trials failed" in err and "broken trial" in err and "Traceback" not in err
