"""What a user is told while superr's kernels compile, and when they cannot be cached.

A process that finds no compiled kernels of a file in the cache (a new machine, a new version
of superr, an emptied cache) prints one line on stderr when that file's first kernel starts
compiling, saying what happens, about how long it takes and where the machine code goes::

    superr: compiling its numba kernels for this machine, once (about 80 s; cached in
    /home/me/.cache/superr/numba; `python -m superr.kernels` does it ahead of time)

One line per wait: the files compiled in one stretch (a kernel of one file calling another's)
share it. A process that only compiles a new specialisation of already cached kernels (an
array of another dtype, a read-only array) says nothing: that takes a second or two. Where no
cache directory can be written, a :class:`~superr.warnings.SuperrWarning` says so once per
process (every process then compiles again).

With the default kernels on a cold cache the compile goes to the background instead
(:mod:`superr.kernels._background`) and the line says that, once per process::

    superr: compiling its numba kernels for this machine in the background (about 140 s, once;
    into /home/me/.cache/superr/numba, log .../compile.log); this process runs the NumPy
    reference meanwhile, later ones start compiled (superr.kernels.wait() waits for them)
"""

from __future__ import annotations

import glob
import os
import sys
import time
import warnings

from ..warnings import SuperrWarning

#: typical cold compile time [s] of the kernels of each file that one run needs (measured on
#: a 2-core machine with an empty cache; the line rounds their sum)
ABOUT_S = {"constraints": 2, "linalg": 35, "ipm": 45, "quadrotor": 60}
#: compiles less than this apart [s] are one wait (one line)
GAP_S = 3.0

_state = {"depth": 0, "last": -1e9, "seen": set(), "unwritable": False, "listening": False,
          "muted": False}


def mute() -> None:
    """No compile notice in this process (``python -m superr.kernels`` prints its own)."""
    _state["muted"] = True


def cache_unwritable(root: str) -> None:
    """Warn once per process that no cache directory can be written (called by ``jit``)."""
    if _state["unwritable"]:
        return
    _state["unwritable"] = True
    warnings.warn(f"superr cannot write its compiled kernels to {root} or any numba cache "
                  "directory: every process compiles them again (tens of seconds); set "
                  "SUPERR_KERNEL_CACHE to a writable directory", SuperrWarning, stacklevel=3)


def _kernel_file(dispatcher) -> str | None:
    """``linalg``, ``ipm``, ... for one of superr's kernels, else None."""
    module = getattr(dispatcher.py_func, "__module__", "") or ""
    if not module.startswith("superr.kernels."):
        return None
    return module.rsplit(".", 1)[1]


def _cold(cache_dir: str | None) -> bool:
    """Whether a kernel file has nothing compiled in its cache directory (no index)."""
    return cache_dir is None or not glob.glob(os.path.join(glob.escape(cache_dir), "*.nbi"))


def message(names, cache_dir: str | None) -> str:
    """The one line announcing the compilation of the kernel files ``names``."""
    if cache_dir is None:
        where = "not cached: no writable cache directory"
    else:
        where = f"cached in {os.path.dirname(cache_dir)}"
    return (f"superr: compiling its numba kernels for this machine, once ({about(names)}; {where}; "
            "`python -m superr.kernels` does it ahead of time)")


def about(names=None) -> str:
    """``about N s``: the typical cold compile of the kernel files ``names`` (all: None)."""
    seconds = sum(ABOUT_S.get(n, 5) for n in names) if names is not None else \
        sum(ABOUT_S.values())
    return f"about {max(10, round(seconds, -1)):.0f} s"


def background(root: str, log: str, pid: str, started: bool) -> None:
    """The one line of a process that runs the NumPy reference while the kernels compile in
    the background (``started`` by this process, else by process ``pid``)."""
    if started:
        what = (f"compiling its numba kernels for this machine in the background ({about()}, "
                f"once; into {root}, log {log})")
    else:
        what = (f"its numba kernels are compiling in the background (pid {pid}, log {log})")
    print(f"superr: {what}; this process runs the NumPy reference meanwhile, later ones start "
          "compiled (superr.kernels.wait() waits for them)", file=sys.stderr, flush=True)


def waiting(pid: str, log: str, age: float | None = None) -> None:
    """The line of a process that waits for the background compile (``wait()``), started
    ``age`` seconds ago (None: unknown)."""
    since = "" if age is None or age < 0 else f"started {age:.0f} s ago, "
    print(f"superr: waiting for the background compile of its numba kernels (pid {pid}, "
          f"{since}{about()} in all; log {log})", file=sys.stderr, flush=True)


def _on_start(dispatcher) -> None:
    name = _kernel_file(dispatcher)
    if name is None:
        return
    now = time.monotonic()
    in_wait = _state["depth"] > 0 or now - _state["last"] < GAP_S
    _state["depth"] += 1
    if name in _state["seen"]:
        return
    _state["seen"].add(name)
    cache_dir = getattr(getattr(dispatcher, "_cache", None), "cache_path", None)
    if in_wait or _state["muted"] or not _cold(cache_dir):
        return
    # this file and the others still cold that its kernels call (a toy solve compiles
    # linalg, ipm and constraints in one go; the quadrotor's model kernels come on their own)
    names = [name]
    if name != "quadrotor":
        names += [n for n in ABOUT_S if n not in _state["seen"] and n != "quadrotor"
                  and _cold(_sibling(cache_dir, n))]
    print(message(names, cache_dir), file=sys.stderr, flush=True)


def _sibling(cache_dir: str | None, name: str) -> str | None:
    """The cache directory of kernel file ``name`` if ``cache_dir`` is one of superr's own
    (``<root>/<python>-<file>-<digest>``), else None (numba's locations: unknown)."""
    from ._jit import _digest, cache_root

    if cache_dir is None or os.path.dirname(cache_dir) != cache_root():
        return None
    tag = os.path.basename(cache_dir).split("-", 1)[0]
    source = os.path.join(os.path.dirname(os.path.abspath(__file__)), f"{name}.py")
    return os.path.join(cache_root(), f"{tag}-{name}-{_digest(source)}")


def _on_end(dispatcher) -> None:
    if _kernel_file(dispatcher) is None:
        return
    _state["depth"] = max(0, _state["depth"] - 1)
    _state["last"] = time.monotonic()


def listen() -> None:
    """Register the notice with numba's compile events (once; numba fires them only for a
    compilation, never for a kernel loaded from the cache)."""
    if _state["listening"]:
        return
    from numba.core import event

    class _Listener(event.Listener):
        def on_start(self, ev):
            _on_start(ev.data["dispatcher"])

        def on_end(self, ev):
            _on_end(ev.data["dispatcher"])

    event.register("numba:compile", _Listener())
    _state["listening"] = True
