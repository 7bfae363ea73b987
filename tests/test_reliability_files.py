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
