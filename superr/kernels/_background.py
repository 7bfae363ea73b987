"""The tiered start: on a cold cache, compile the kernels in the background, run NumPy meanwhile.

With the default kernels (``"auto"``) a process decides once, at its first kernel call,
whether it runs compiled. When the cache holds a **ready marker** for the kernels of this
checkout (``<cache root>/ready-<python>-<key>``, the key a hash of every kernel file's
digest, :func:`superr.kernels._jit._digest`, and of numba's version: written by ``python -m
superr.kernels`` when it has compiled them all) it does. When it does not, the process does
not wait for the compiler: it starts one background compile for the machine, a detached
``python -m superr.kernels --background`` at a lower priority writing its output to
``<cache root>/compile.log``, says so in one line on stderr, and runs the NumPy reference
itself (``qp="auto"`` then solves with PIQP, then Clarabel: the Riccati interior point is
compiled). Later processes find the marker and start compiled.

**One compile per machine.** The background compile holds an exclusive ``flock`` on
``<cache root>/compile.lock`` (the file also names its pid) for its lifetime: a second cold
process finds it held and runs NumPy without starting another; a lock left by a compile that
died is no longer held and the next cold process takes it over. A compile that failed leaves
``failed-<python>-<key>`` beside the log: later processes then compile in the foreground,
where the error shows.

**Where there is nothing to share** — no writable cache directory, ``NUMBA_CACHE_DIR`` set
(numba's own cache, which superr does not mark), no ``fcntl`` (Windows) — or with
``SUPERR_BACKGROUND_COMPILE=0``, ``"auto"`` compiles in the process as before, with the
compile notice (:mod:`superr.kernels._notice`).
"""

from __future__ import annotations

import contextlib
import glob
import hashlib
import os
import subprocess
import sys
import threading
import time

from . import _notice

try:
    import fcntl
except ImportError:  # Windows: no background compile
    fcntl = None

_HERE = os.path.dirname(os.path.abspath(__file__))
#: the command of the background compile (tests put a short stand-in here)
COMMAND = [sys.executable, "-m", "superr.kernels", "--background"]
#: the background compile's priority offset (``os.nice``)
NICE = 10
LOCK, LOG = "compile.lock", "compile.log"

_state = {"proc": None}


def enabled() -> bool:
    """Whether a background compile may be started or waited for (``SUPERR_BACKGROUND_COMPILE``
    is not ``0``/``no``/``off``/``false``, ``NUMBA_CACHE_DIR`` is unset, ``fcntl`` exists)."""
    flag = os.environ.get("SUPERR_BACKGROUND_COMPILE", "1").strip().lower()
    return (fcntl is not None and flag not in ("0", "no", "off", "false")
            and not os.environ.get("NUMBA_CACHE_DIR"))


def _root() -> str:
    from ._jit import cache_root

    return cache_root()


def key() -> str:
    """``<python>-<hash>`` of every kernel file of this package (any ``*.py`` here not
    starting with ``_``, by :func:`~superr.kernels._jit._digest`, which also covers the
    compile options) and of numba's version: what the markers are named by."""
    import numba

    from ._jit import _digest

    h = hashlib.sha256(numba.__version__.encode())
    for path in sorted(glob.glob(os.path.join(glob.escape(_HERE), "*.py"))):
        name = os.path.basename(path)
        if not name.startswith("_"):
            h.update(f"{name}:{_digest(path)};".encode())
    return f"py{sys.version_info[0]}{sys.version_info[1]}-{h.hexdigest()[:20]}"


def marker(kind: str = "ready") -> str:
    """The path of the ``ready`` (or ``failed``) marker of these kernels."""
    return os.path.join(_root(), f"{kind}-{key()}")


def is_ready() -> bool:
    """Whether the cache holds every kernel of this checkout, compiled (the ready marker)."""
    return os.path.exists(marker())


def mark(ok: bool = True) -> None:
    """Write the ready marker (``ok``) or the failed one (``python -m superr.kernels``, at
    its end); silently nothing where the cache root cannot be written."""
    path = marker("ready" if ok else "failed")
    try:
        os.makedirs(os.path.dirname(path), exist_ok=True)
        if ok:
            with contextlib.suppress(FileNotFoundError):
                os.remove(marker("failed"))
        with open(path, "w") as f:
            f.write(f"{time.strftime('%Y-%m-%dT%H:%M:%S')} pid {os.getpid()}\n")
    except OSError:
        pass


def _open_lock(root: str):
    """The lock file's descriptor (created), or None where the root cannot be written."""
    try:
        os.makedirs(root, exist_ok=True)
        return os.open(os.path.join(root, LOCK), os.O_RDWR | os.O_CREAT, 0o644)
    except OSError:
        return None


def _holder(root: str) -> str:
    """The pid written in the lock file ("?" when unreadable)."""
    try:
        with open(os.path.join(root, LOCK)) as f:
            return f.read().split()[0]
    except (OSError, IndexError):
        return "?"


def _age(root: str) -> float | None:
    """Seconds since the compile named in the lock file started (None when unreadable)."""
    try:
        with open(os.path.join(root, LOCK)) as f:
            stamp = f.read().split()[1]
        return time.time() - time.mktime(time.strptime(stamp, "%Y-%m-%dT%H:%M:%S"))
    except (OSError, IndexError, ValueError, OverflowError):
        return None


def start() -> bool:
    """Called by ``"auto"`` at a process's first kernel call: True when this process is to
    run the NumPy reference (a background compile now runs, started here or by another
    process), False when it runs compiled (ready, or nothing to share: see the module
    docstring). Prints the one line on stderr in the first case."""
    if not enabled() or is_ready() or os.path.exists(marker("failed")):
        return False
    root = _root()
    fd = _open_lock(root)
    if fd is None:
        return False  # unwritable: compile here (``jit`` warns once)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:  # another process's compile runs
            _notice.background(root, os.path.join(root, LOG), _holder(root), started=False)
            return True
        if is_ready():  # finished between the first look and the lock
            return False
        try:
            pid = _spawn(root, fd)
        except OSError:
            return False
        _notice.background(root, os.path.join(root, LOG), str(pid), started=True)
        return True
    finally:
        os.close(fd)  # the lock stays held by the child's copy of the descriptor


def _spawn(root: str, fd: int) -> int:
    """Start the compile holding the lock ``fd`` (inherited); its pid is written into the
    lock file."""
    env = dict(os.environ, SUPERR_KERNELS="numba", SUPERR_BACKGROUND_COMPILE="0")
    package_parent = os.path.dirname(os.path.dirname(_HERE))
    env["PYTHONPATH"] = os.pathsep.join(p for p in (package_parent, env.get("PYTHONPATH"))
                                        if p)
    with open(os.path.join(root, LOG), "ab") as log:
        proc = subprocess.Popen(COMMAND, stdin=subprocess.DEVNULL, stdout=log, stderr=log,
                                env=env, pass_fds=(fd,), start_new_session=True)
    os.ftruncate(fd, 0)
    os.pwrite(fd, f"{proc.pid} {time.strftime('%Y-%m-%dT%H:%M:%S')}\n".encode(), 0)
    _state["proc"] = proc
    threading.Thread(target=proc.wait, daemon=True).start()  # reaped when it ends
    return proc.pid


def wait() -> None:
    """Block until a background compile that runs has finished (one line on stderr when this
    waits); nothing when none runs."""
    if not enabled():
        return
    root = _root()
    if not os.path.exists(os.path.join(root, LOCK)):
        return
    fd = _open_lock(root)
    if fd is None:
        return
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            _notice.waiting(_holder(root), os.path.join(root, LOG), _age(root))
            fcntl.flock(fd, fcntl.LOCK_EX)
    finally:
        os.close(fd)
