"""What a newcomer meets first: the compile notice, the CLI's help, the figures' method order.

The notice tests run a tiny kernel (``scatter1``) in a subprocess with an empty cache, so they
compile for a second or two, not the whole hot path.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from superr import cli

ROOT = Path(__file__).resolve().parents[1]
NOTICE = "superr: compiling its numba kernels for this machine, once"
TINY = ("import numpy as np\nfrom superr.kernels import linalg\n"
        "d = np.zeros(3); linalg.scatter1(d, np.array([2]), np.array([1.0]))\n"
        "assert d[2] == 1.0\nprint('ran')\n")


def _run(code, env):
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=300, cwd=ROOT, env={**os.environ, "PYTHONPATH": str(ROOT), **env})
    assert out.returncode == 0, out.stderr[-3000:]
    assert out.stdout.strip().endswith("ran")
    return out.stderr


def test_a_cold_cache_is_announced_once_and_a_warm_one_not(tmp_path):
    pytest.importorskip("numba")
    env = {"SUPERR_KERNEL_CACHE": str(tmp_path / "cache"), "SUPERR_KERNELS": "numba"}
    env.pop("NUMBA_CACHE_DIR", None)
    first = _run(TINY, {**env, "NUMBA_CACHE_DIR": ""})
    lines = [ln for ln in first.splitlines() if ln.startswith("superr:")]
    assert len(lines) == 1 and lines[0].startswith(NOTICE), first
    assert str(tmp_path / "cache") in lines[0] and " s;" in lines[0]
    assert list((tmp_path / "cache").glob("*-linalg-*/*.nbi")), "nothing was cached"
    second = _run(TINY, {**env, "NUMBA_CACHE_DIR": ""})
    assert NOTICE not in second, second


def test_no_writable_cache_warns_once_and_still_runs(tmp_path):
    pytest.importorskip("numba")
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    code = ("import warnings\nwarnings.simplefilter('always')\n"
            "from numba.core import caching\nimport superr.kernels._jit as J\n"
            # only superr's own locator: numba's fallbacks (__pycache__ in this checkout)
            # would be writable here
            "caching.CacheImpl._locator_classes[:] = [c for c in caching.CacheImpl."
            "_locator_classes if c.__name__ == 'SuperrKernelLocator']\n" + TINY)
    err = _run(code, {"SUPERR_KERNEL_CACHE": str(blocker / "cache"), "SUPERR_KERNELS": "numba",
                      "NUMBA_CACHE_DIR": ""})
    warned = [ln for ln in err.splitlines() if "cannot write its compiled kernels" in ln]
    assert len(warned) == 1, err
    assert str(blocker / "cache") in warned[0] and "SUPERR_KERNEL_CACHE" in warned[0]
    assert "not cached: no writable cache directory" in err


def test_cli_help_and_sources_print_no_restructuredtext(capsys):
    for argv in (["--help"], ["sources"]):
        with pytest.raises(SystemExit) if argv == ["--help"] else _nothing():
            cli.main(argv)
        out = capsys.readouterr().out
        assert out.strip()
        assert "``" not in out and ":class:" not in out and ":func:" not in out, out
    assert cli.plain(":class:`~superr.uncertainty.Parameters` and ``x``") == "Parameters and x"


class _nothing:
    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False


def test_every_cli_option_has_help():
    missing = []

    def walk(parser, path):
        for action in parser._actions:
            if isinstance(action, argparse._SubParsersAction):
                for name, sub in action.choices.items():
                    walk(sub, [*path, name])
            elif not action.help and not isinstance(action, (argparse._HelpAction,
                                                               argparse._VersionAction)):
                missing.append(" ".join([*path, *(action.option_strings or [action.dest])]))

    walk(cli.build_parser(), ["superr"])
    assert missing == []


def test_figures_order_the_methods_as_the_paper_and_keep_the_legend_off_the_obstacle(
        monkeypatch, tmp_path):
    pytest.importorskip("matplotlib")
    from test_viz import make_dummy_record

    from superr.viz import plots

    names = ["Adaptive-SuperR-MPC", "D-MPC", "PS-MPC", "SuperR-MPC"]  # alphabetical
    assert list(plots.ordered({m: [] for m in names})) == [
        "D-MPC", "PS-MPC", "SuperR-MPC", "Adaptive-SuperR-MPC"]
    recs = {m: [make_dummy_record("obstacle", m, k, seed=k) for k in range(2)] for m in names}
    figs = []
    monkeypatch.setattr(plots, "_save", lambda fig, path: figs.append(fig) or path)
    plots.obstacle_figure(recs, tmp_path / "fig5.png")
    fig = figs[0]
    fig.canvas.draw()
    axes = fig.axes
    assert [ax.get_title().split(":")[0] for ax in axes] == [
        "D-MPC", "PS-MPC", "SuperR-MPC", "Adaptive-SuperR-MPC"]
    renderer = fig.canvas.get_renderer()
    for ax in axes:
        legend = ax.get_legend().get_window_extent(renderer)
        obstacles = [p for p in ax.patches if p.get_label() == "obstacle"]
        assert obstacles
        for patch in obstacles:
            assert not legend.overlaps(patch.get_window_extent(renderer))
        assert not legend.overlaps(ax.get_window_extent(renderer)) or \
            legend.y1 <= ax.get_window_extent(renderer).y0 + 1
    assert np.isfinite(fig.get_size_inches()).all()


def test_ahead_of_time_compile_runs_every_stage():
    """``python -m superr.kernels`` (what ``make install`` runs) goes through all its stages and
    says the kernels are ready (with the machine's cache warm, in seconds), marking the cache
    ready."""
    out = subprocess.run([sys.executable, "-m", "superr.kernels"], capture_output=True,
                         text=True, timeout=900)
    assert out.returncode == 0, out.stderr[-2000:]
    text = out.stdout + out.stderr
    assert "[4/4]" in text and "kernels ready" in text
    from superr.kernels import _background  # the default kernels now start compiled

    assert _background.is_ready()
