"""Bad plugins and unreadable campaign files fail in words (issue 24, items 3 and 4).

Plugins: fake distributions (a ``*.dist-info`` folder with ``entry_points.txt``) on a temporary
``PYTHONPATH``, read by a fresh ``superr`` process. Campaign files: each damaged file is one
line ``superr: error: …`` naming it, exit status 2, found before the work where it can be.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from superr.warnings import SuperrWarning

REPO = Path(__file__).resolve().parents[1]

BAD_MODULE = '''
import sys
from superr.uncertainty import Contribution, UncertaintySource

NUMBER = 3


def a_function():
    return None


class NotASource:
    """A class, but no uncertainty source."""


class Abstract(UncertaintySource):
    """Forgets to implement contribute."""


class Good(UncertaintySource):
    """A fine source that adds nothing."""

    def contribute(self, ctx, data):
        return Contribution()
'''

ENTRY_POINTS = """[superr.uncertainty]
bad_int = superr_bad:NUMBER
bad_function = superr_bad:a_function
bad_class = superr_bad:NotASource
bad_abstract = superr_bad:Abstract
bad_exit = superr_bad_exit:Thing
bad_raise = superr_bad_raise:Thing
state_estimate = superr_bad:Good
not-an-identifier = superr_bad:Good
good_after_the_bad = superr_bad:Good
"""
BAD = ("bad_int", "bad_function", "bad_class", "bad_abstract", "bad_exit", "bad_raise",
       "state_estimate", "not-an-identifier")
WHY = {"bad_int": "not a class", "bad_function": "not a class",
       "bad_class": "not an UncertaintySource subclass", "bad_abstract": "abstract",
       "bad_exit": "sys.exit", "bad_raise": "boom", "state_estimate": "taken by",
       "not-an-identifier": "not an identifier"}


def _dist(site: Path, name: str, entry_points: str) -> None:
    info = site / f"{name.replace('-', '_')}-0.1.0.dist-info"
    info.mkdir()
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {name}\nVersion: 0.1.0\n")
    (info / "entry_points.txt").write_text(entry_points)


@pytest.fixture(scope="module")
def bad_site(tmp_path_factory):
    """A folder with a distribution of broken plugins and a copy of superr-wind."""
    site = tmp_path_factory.mktemp("site")
    (site / "superr_bad.py").write_text(BAD_MODULE)
    (site / "superr_bad_exit.py").write_text("import sys\nsys.exit(3)\n")
    (site / "superr_bad_raise.py").write_text("raise RuntimeError('boom')\n")
    _dist(site, "superr-bad-plugins", ENTRY_POINTS)
    shutil.copytree(REPO / "plugins" / "superr-wind" / "superr_wind", site / "superr_wind",
                    ignore=shutil.ignore_patterns("__pycache__"))
    _dist(site, "superr-wind", "[superr.uncertainty]\nwind_gust = superr_wind:WindGust\n")
    return site


def _superr(site, *args, code=None):
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(str(p) for p in (site, REPO) if p)}
    env.pop("SUPERR_DEBUG", None)
    cmd = [sys.executable, "-c", code] if code else [sys.executable, "-m", "superr.cli", *args]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=120, env=env)


def test_sources_warns_once_per_bad_plugin_and_lists_the_rest(bad_site):
    out = _superr(bad_site, "sources")
    assert out.returncode == 0, out.stderr
    listed = {ln.split()[0] for ln in out.stdout.splitlines() if ln[:1].strip()}
    assert {"wind_gust", "good_after_the_bad", "state_estimate", "parameters"} <= listed
    assert not listed & (set(BAD) - {"state_estimate"})
    warnings = [ln for ln in out.stderr.splitlines() if ln.strip()]
    assert all(ln.startswith("superr: warning: skipping uncertainty source plugin")
               for ln in warnings), out.stderr
    for name in BAD:
        mine = [ln for ln in warnings if f"plugin {name!r}" in ln]
        assert len(mine) == 1, (name, out.stderr)
        assert WHY[name] in mine[0] and "superr-bad-plugins" in mine[0], mine[0]
    assert len(warnings) == len(BAD)
    # the built-in state_estimate is still the built-in one
    assert "superr.uncertainty.sources" in next(ln for ln in out.stdout.splitlines()
                                                if ln.startswith("state_estimate"))


def test_bad_plugins_never_reach_a_lookup_and_warn_once(bad_site):
    code = """
import warnings
import superr, superr.uncertainty as su
with warnings.catch_warnings(record=True) as w:
    warnings.simplefilter("always")
    names = su.available_sources()
    names2 = su.available_sources()
    assert su.get_source("wind_gust").__name__ == "WindGust"
    assert su.get_source("good_after_the_bad").__name__ == "Good"
    for bad in ("bad_int", "bad_function", "bad_class", "bad_abstract", "bad_exit"):
        try:
            su.get_source(bad)
        except superr.UnknownNameError as exc:
            assert "wind_gust" in str(exc)
        else:
            raise AssertionError(bad)
assert names == names2
assert sum(issubclass(x.category, superr.warnings.PluginWarning) for x in w) == 8, w
print("ok")
"""
    out = _superr(bad_site, code=code)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip() == "ok"


@pytest.mark.parametrize("name", ["bad_int", "bad_class", "bad_exit", "not-an-identifier"])
def test_cli_source_check_refuses_a_bad_plugin(bad_site, name):
    out = _superr(bad_site, "racetrack", "--trials", "1", "--source", name, "--quiet",
                  "--no-record", "--out", str(bad_site / "results"))
    assert out.returncode == 2, out.stderr
    err = [ln for ln in out.stderr.splitlines() if ln.startswith("superr: error")]
    assert len(err) == 1 and "--source" in err[0] and "wind_gust" in err[0], out.stderr


# ---------------------------------------------------------------------------------------------
# campaign files
# ---------------------------------------------------------------------------------------------
def _main(capsys, *argv):
    from superr.cli import main

    code = main(list(argv))
    out = capsys.readouterr()
    return code, out.out, [ln for ln in out.err.splitlines() if ln.startswith("superr:")]


def _toy(tmp_path, *extra):
    return ("toy", "--trials", "250", "--workers", "1", "--out", str(tmp_path), *extra)


def _toy_dir(tmp_path):
    from superr.qp import DEFAULT_QP

    return tmp_path / f"toy_0_250_{DEFAULT_QP}"


@pytest.fixture
def no_solving(monkeypatch):
    """Make any solve an AssertionError: a check that comes after solving fails the test."""
    from superr.experiments import toy

    def refuse(*a, **k):
        raise AssertionError("solved before checking the campaign files")

    monkeypatch.setattr(toy, "build", refuse)


def test_errored_toy_chunk_is_rerun_and_a_failing_one_names_its_file(tmp_path, capsys,
                                                                     monkeypatch):
    import json

    from superr.experiments import toy

    code, _, _ = _main(capsys, *_toy(tmp_path, "--quiet", "--json", str(tmp_path / "a.json")))
    assert code == 0
    f = sorted(_toy_dir(tmp_path).glob("toy_D-TO*.jsonl"))[0]
    lines = f.read_text().splitlines()
    rec = json.loads(lines[0])
    rec["result"] = {"error": "MemoryError()", "traceback": ""}
    f.write_text("\n".join([json.dumps(rec)] + lines[1:]) + "\n")
    with pytest.warns(SuperrWarning, match="rerunning 1 trial") as w:
        code, out, err = _main(capsys, *_toy(tmp_path, "--quiet", "--json",
                                             str(tmp_path / "b.json")))
    assert code == 0, err
    assert str(f) in str(w[0].message) and "MemoryError" in str(w[0].message)
    assert "error" not in f.read_text()
    res = [json.loads((tmp_path / n).read_text())["results"] for n in ("a.json", "b.json")]
    assert [r["success_rate"] for r in res[0]] == [r["success_rate"] for r in res[1]]
    f.write_text("\n".join([json.dumps(rec)] + lines[1:]) + "\n")

    def boom(spec):
        raise RuntimeError("disk on fire")

    monkeypatch.setattr(toy, "rollout_chunk", boom)
    with pytest.warns(SuperrWarning, match="rerunning"):
        code, _, err = _main(capsys, *_toy(tmp_path, "--quiet"))
    assert code == 1 and len(err) == 1, err
    assert "disk on fire" in err[0] and str(f) in err[0] and "rerun" in err[0]
    monkeypatch.undo()
    with pytest.warns(SuperrWarning, match="rerunning"):  # not blocked by the failure
        code, _, err = _main(capsys, *_toy(tmp_path, "--quiet"))
    assert code == 0, err


def test_resume_is_announced_unless_quiet(tmp_path, capsys):
    assert _main(capsys, *_toy(tmp_path, "--quiet"))[0] == 0
    from superr.cli import main

    assert main(list(_toy(tmp_path))) == 0
    err = capsys.readouterr().err
    said = [ln for ln in err.splitlines() if ln.startswith("resumed")]
    assert said and all("finished trials from" in ln and str(_toy_dir(tmp_path)) in ln
                        for ln in said), err
    assert _main(capsys, *_toy(tmp_path, "--quiet"))[0] == 0
    assert "resumed" not in capsys.readouterr().err


def test_malformed_toy_result_names_file_and_line(tmp_path, capsys):
    import json

    assert _main(capsys, *_toy(tmp_path, "--quiet"))[0] == 0
    f = sorted(_toy_dir(tmp_path).glob("toy_SuperR-TO*.jsonl"))[0]
    lines = f.read_text().splitlines()
    rec = json.loads(lines[0])
    rec["result"]["success"] = "yes"
    f.write_text("\n".join([lines[1], json.dumps(rec)] + lines[2:]) + "\n")
    code, _, err = _main(capsys, *_toy(tmp_path, "--quiet"))
    assert code == 2 and len(err) == 1, err
    assert f"{f}, line 2" in err[0] and "success" in err[0] and "delete that line" in err[0]


def test_toy_folder_and_files_checked_before_solving(tmp_path, capsys, no_solving):
    _toy_dir(tmp_path).write_text("not a folder")
    code, _, err = _main(capsys, *_toy(tmp_path, "--quiet"))
    assert code == 2 and len(err) == 1, err
    assert str(_toy_dir(tmp_path)) in err[0] and "it is a file" in err[0]
    _toy_dir(tmp_path).unlink()
    (_toy_dir(tmp_path) / "toy_D-TO_0.5000.jsonl").mkdir(parents=True)
    code, _, err = _main(capsys, *_toy(tmp_path, "--quiet"))
    assert code == 2 and len(err) == 1, err
    assert "toy_D-TO_0.5000.jsonl is a directory" in err[0]


@pytest.fixture
def no_trials(monkeypatch):
    """Any closed-loop trial is an AssertionError (the checks must come first)."""
    from superr.experiments import closed_loop

    def refuse(**kw):
        raise AssertionError("a trial ran before the campaign files were checked")

    for mod in ("racetrack", "obstacle"):
        monkeypatch.setattr(f"superr.experiments.{mod}.run_trial", refuse)
    monkeypatch.setattr(closed_loop, "run_trial", refuse)


def _mpc(tmp_path, name="racetrack", *extra):
    return (name, "--trials", "1", "--workers", "1", "--quiet", "--methods", "D-MPC",
            "--out", str(tmp_path), *extra)


def test_results_file_that_is_a_directory(tmp_path, capsys, no_trials):
    from superr.qp import DEFAULT_QP

    jsonl = tmp_path / f"obstacle_0_1_{DEFAULT_QP}.jsonl"
    jsonl.mkdir()
    code, _, err = _main(capsys, *_mpc(tmp_path, "obstacle", "--no-record"))
    assert code == 2 and len(err) == 1, err
    assert f"{jsonl} is a directory" in err[0] and "--out" in err[0]


def test_record_folder_that_cannot_be_written(tmp_path, capsys, no_trials):
    (tmp_path / "racetrack").write_text("")
    code, _, err = _main(capsys, *_mpc(tmp_path))
    assert code == 2 and len(err) == 1, err
    assert str(tmp_path / "racetrack") in err[0] and "cannot write" in err[0]


@pytest.mark.parametrize("content", ["{\"t\": [0.0", "[1, 2]", ""])
def test_corrupt_trial_record_on_a_rerun(tmp_path, capsys, no_trials, content):
    rec = tmp_path / "racetrack" / "D-MPC" / "trial_0000.json"
    rec.parent.mkdir(parents=True)
    rec.write_text(content)
    code, _, err = _main(capsys, *_mpc(tmp_path))
    assert code == 2 and len(err) == 1, err
    assert str(rec) in err[0] and "delete it" in err[0] and "--no-record" in err[0]


def test_viz_html_into_a_directory(tmp_path, capsys):
    code, _, err = _main(capsys, "viz", str(tmp_path), "--trial", "0", "--html", str(tmp_path))
    assert code == 2 and len(err) == 1, err
    assert "--html" in err[0] and "directory" in err[0] and "replay.html" in err[0]
    from superr.viz.replay import record_to_html

    with pytest.raises(superr_input_error()):
        record_to_html({"t": [0.0], "x": [[0.0] * 13]}, tmp_path)


def superr_input_error():
    from superr.exceptions import InputError

    return InputError
