"""The tiered start of the default kernels: on a cold cache one background compile for the
machine, the NumPy reference meanwhile, compiled kernels once the cache is marked ready.

The background compile here is a stand-in (``_background.COMMAND``): a short Python process
that waits for the test's go-ahead and writes the ready marker as ``python -m superr.kernels``
does, so no test compiles the kernels or leaves a compile running.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from superr import kernels
from superr.bench.common import compiled_kernels

pytest.importorskip("numba")
from superr.kernels import _background  # noqa: E402  (imports numba)

ROOT = Path(__file__).resolve().parents[1]
STARTED = "superr: compiling its numba kernels for this machine in the background"
RUNNING = "superr: its numba kernels are compiling in the background (pid "
#: the stand-in compile: notes its start, waits (at most a minute) for ``go``, marks ready
FAKE = ("import os, sys, time\n"
        "open(sys.argv[1], 'a').write(f'{os.getpid()}\\n')\n"
        "t = time.monotonic()\n"
        "while not os.path.exists(sys.argv[2]) and time.monotonic() - t < 60:\n"
        "    time.sleep(0.05)\n"
        "from superr.kernels import _background\n"
        "_background.mark()\n")
#: what a process with the default kernels reports
PROBE = textwrap.dedent("""
    import sys
    import superr.kernels as k
    from superr.kernels import _background
    _background.COMMAND = [sys.executable, "-c", {fake!r}, {starts!r}, {go!r}]
    {before}
    name = k.get_kernels()
    from superr.qp.auto import AutoBackend
    print(name, k.in_background(), AutoBackend().fast is None, k.fast() is None)
""")


def _probe(tmp_path, before="", **env):
    code = PROBE.format(fake=FAKE, starts=str(tmp_path / "starts"), go=str(tmp_path / "go"),
                        before=before)
    full = {**os.environ, "PYTHONPATH": str(ROOT), "SUPERR_KERNEL_CACHE": str(tmp_path / "c"),
            "SUPERR_BACKGROUND_COMPILE": "1", **env}
    full.pop("SUPERR_KERNELS", None)
    full.pop("NUMBA_CACHE_DIR", None)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120, cwd=ROOT, env=full)
    assert out.returncode == 0, out.stderr[-3000:]
    lines = [ln for ln in out.stderr.splitlines() if ln.startswith("superr:")]
    return out.stdout.split(), lines


def _lock_pid(tmp_path) -> int:
    return int((tmp_path / "c" / _background.LOCK).read_text().split()[0])


@pytest.fixture
def go(tmp_path):
    """The go-ahead file of the stand-in compile; at the end, any stand-in still running is
    let go and then killed."""
    path = tmp_path / "go"
    yield path
    path.write_text("")
    starts = tmp_path / "starts"
    for pid in (starts.read_text().split() if starts.exists() else []):
        try:
            os.kill(int(pid), signal.SIGKILL)
        except ProcessLookupError:
            pass


def test_cold_processes_share_one_background_compile_then_start_compiled(tmp_path, go):
    # the first cold process starts the compile, says so in one line, runs the reference and
    # qp="auto" without the compiled interior point
    first, lines = _probe(tmp_path)
    assert first == ["numpy", "True", "True", "True"]
    assert len(lines) == 1 and lines[0].startswith(STARTED), lines
    assert str(tmp_path / "c") in lines[0] and "compile.log" in lines[0]
    assert "runs the NumPy reference meanwhile" in lines[0]
    pid = _lock_pid(tmp_path)
    # a second one while it runs: no second compile, the same one named
    second, lines = _probe(tmp_path)
    assert second == ["numpy", "True", "True", "True"]
    assert len(lines) == 1 and lines[0].startswith(f"{RUNNING}{pid},"), lines
    assert (tmp_path / "starts").read_text().split() == [str(pid)]
    assert not list((tmp_path / "c").glob("ready-*"))
    # wait(): this one waits for it (one line; the go-ahead comes a second later), then
    # runs compiled; the marker is there
    let_go = f"import threading; threading.Timer(1.0, open, ({str(go)!r}, 'w')).start()"
    waited, lines = _probe(tmp_path, before=f"{let_go}\nk.wait()")
    assert waited == ["numba", "False", "False", "False"]
    assert len(lines) == 1 and lines[0].startswith(
        f"superr: waiting for the background compile of its numba kernels (pid {pid}, "
        "started "), lines
    assert list((tmp_path / "c").glob("ready-*"))
    # with the marker, a new process runs compiled and says nothing
    later, lines = _probe(tmp_path)
    assert later == ["numba", "False", "False", "False"] and lines == []
    assert (tmp_path / "starts").read_text().split() == [str(pid)]


def test_a_stale_lock_is_taken_over(tmp_path, go):
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    (tmp_path / "c").mkdir()
    (tmp_path / "c" / _background.LOCK).write_text(f"{dead.pid} 2020-01-01T00:00:00\n")
    out, lines = _probe(tmp_path)
    assert out[0] == "numpy" and len(lines) == 1 and lines[0].startswith(STARTED), lines
    pid = _lock_pid(tmp_path)
    assert pid != dead.pid and (tmp_path / "starts").read_text().split() == [str(pid)]


@pytest.mark.parametrize("case", ["disabled", "unwritable", "failed"])
def test_no_background_compile_where_there_is_nothing_to_share(tmp_path, go, case):
    env = {}
    if case == "disabled":
        env = {"SUPERR_BACKGROUND_COMPILE": "0"}
    elif case == "unwritable":
        (tmp_path / "a-file").write_text("")
        env = {"SUPERR_KERNEL_CACHE": str(tmp_path / "a-file" / "c")}
    else:  # an earlier background compile failed: compile in the foreground, where it shows
        before = "open(_background.marker('failed'), 'w').close()"
        (tmp_path / "c").mkdir()
        out, lines = _probe(tmp_path, before=before)
    if case != "failed":
        out, lines = _probe(tmp_path, **env)
    assert out == ["numba", "False", "False", "False"] and lines == []
    assert not (tmp_path / "starts").exists()


def test_the_ready_marker_is_keyed_by_the_kernel_files(tmp_path, monkeypatch):
    monkeypatch.setenv("SUPERR_KERNEL_CACHE", str(tmp_path))
    assert not _background.is_ready()
    _background.mark(ok=False)
    _background.mark()
    assert _background.is_ready() and not os.path.exists(_background.marker("failed"))
    name = Path(_background.marker()).name
    assert name.startswith(f"ready-py{sys.version_info[0]}{sys.version_info[1]}-")
    from superr.kernels import _jit

    some = next(p for p in _jit._DIGESTS if not os.path.basename(p).startswith("_")
                and os.path.dirname(p) == _background._HERE)  # a kernel file changes
    monkeypatch.setitem(_jit._DIGESTS, some, "0" * 20)
    assert not _background.is_ready()


def test_bench_times_compiled_kernels_unless_numpy_is_chosen(monkeypatch):
    with kernels.use_kernels("numpy"):
        assert compiled_kernels() == "numpy"  # an explicit choice stays
        monkeypatch.setitem(kernels._state, "background", True)  # the tiered start's numpy
        assert compiled_kernels() == "numba" and not kernels.in_background()


class _Built(Exception):
    """Raised by a stand-in MPC builder: the trial got that far."""


@pytest.mark.parametrize("which", ["quadrotor", "arm"])
def test_a_closed_loop_trial_runs_compiled(monkeypatch, which):
    from superr.experiments import arm_trial, closed_loop

    seen = []

    def builder(*args, **kw):
        seen.append(kernels.get_kernels())
        raise _Built

    def trial():
        if which == "quadrotor":
            monkeypatch.setattr(closed_loop, "build_mpc", builder)
            closed_loop.run_trial(method="D-MPC", reference=None, keepout=None, scene=None,
                                  T=1.0, N=4, dt=0.05, control_dt=0.05, delta=0.1, Sp=None,
                                  p_true=None, x0=None, rng=None)
        else:
            monkeypatch.setattr(arm_trial, "load_arm", builder)
            arm_trial.run_arm_trial({"method": "D-MPC", "seed": 0}, {"dt": 0.05}, None)

    monkeypatch.setitem(kernels._state, "name", "numpy")  # a cold process's tiered start
    monkeypatch.setitem(kernels._state, "background", True)
    with pytest.raises(_Built):
        trial()
    kernels.set_kernels("numpy")  # the reference chosen: kept
    with pytest.raises(_Built):
        trial()
    assert seen == ["numba", "numpy"]
