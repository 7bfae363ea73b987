"""Checks of the ``superr`` command's arguments, all made before any work starts.

Counts must be positive, seeds non-negative, output paths writable (``--out`` a directory,
``--json`` a file), the QP backend known, a Dask scheduler reachable within 10 s, extra
sources constructible. A bad argument raises :class:`ArgumentError` (a
:class:`~superr.SuperrError`), which the command prints as one line ``superr: error: …``
and exit status 2.
"""

from __future__ import annotations

import argparse
import os
import socket
from urllib.parse import urlparse

from .exceptions import InputError

SCHEDULER_TIMEOUT = 10.0  # [s]


class ArgumentError(InputError):
    """A command-line argument that superr cannot use."""


def _integer(text: str, minimum: int, what: str) -> int:
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None
    if n < minimum:
        raise argparse.ArgumentTypeError(f"expected {what}, got {n}")
    return n


def positive_int(text: str) -> int:
    """``type=`` for counts (``--trials``, ``--repeats``): an integer ≥ 1."""
    return _integer(text, 1, "a positive integer")


def seed(text: str) -> int:
    """``type=`` for ``--seed``: an integer ≥ 0."""
    return _integer(text, 0, "a non-negative integer")


def probability(text: str) -> float:
    """``type=`` for ``--budget``: a probability strictly between 0 and 1."""
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a probability in (0, 1), got {text!r}") \
            from None
    if not 0.0 < v < 1.0:
        raise argparse.ArgumentTypeError(f"expected a probability in (0, 1), got {text!r}")
    return v


def check_out_dir(path: str, flag: str = "--out") -> str:
    """``path`` is (or can be made) a writable directory; made now."""
    if os.path.exists(path) and not os.path.isdir(path):
        raise ArgumentError(flag, "a directory", f"{path!r}, which is a file")
    try:
        os.makedirs(path, exist_ok=True)
    except OSError as exc:
        raise ArgumentError(flag, "a directory superr can create", f"{path!r} ({exc.strerror})") \
            from None
    if not os.access(path, os.W_OK | os.X_OK):
        raise ArgumentError(flag, "a writable directory", repr(path))
    return path


def check_json_file(path: str | None, flag: str = "--json") -> str | None:
    """``path`` is None or a file superr may write (not a directory; its folder writable)."""
    if path is None:
        return None
    if os.path.isdir(path) or path.endswith(os.sep):
        raise ArgumentError(flag, "a file name", f"{path!r}, which is a directory")
    folder = os.path.dirname(os.path.abspath(path))
    check_out_dir(folder, flag)
    if os.path.exists(path) and not os.access(path, os.W_OK):
        raise ArgumentError(flag, "a writable file", repr(path))
    return path


def check_backend(name: str) -> str:
    """A QP backend name superr can make (see ``superr backends``)."""
    from .qp import available_backends

    names = available_backends()
    generic = name.split(":", 1)[1] if name.startswith("qpsolvers:") else None
    if name in names or (generic is not None and generic in names):
        return name
    from .exceptions import UnknownNameError

    raise UnknownNameError("--qp", name, names)


def check_scheduler(address: str | None, timeout: float = SCHEDULER_TIMEOUT) -> str | None:
    """A ``tcp://HOST:PORT`` Dask scheduler that accepts a connection within ``timeout``."""
    if address is None:
        return None
    from .optional import require

    require("distributed", "--scheduler")
    u = urlparse(address)
    if u.scheme != "tcp" or not u.hostname or u.port is None:
        raise ArgumentError("--scheduler", "an address tcp://HOST:PORT", repr(address))
    try:
        with socket.create_connection((u.hostname, u.port), timeout=timeout):
            pass
    except OSError as exc:
        raise ArgumentError("--scheduler", f"a scheduler reachable within {timeout:g} s",
                            f"{address} ({exc.strerror or exc})") from None
    return address


def check_common(a) -> None:
    """Checks shared by every command that takes the options (those absent are skipped)."""
    if getattr(a, "workers", None) is not None and a.workers < 1:
        raise ArgumentError("--workers", "a positive integer", str(a.workers))
    if hasattr(a, "qp"):  # `bench qp` compares a comma-separated list
        names = a.qp.split(",") if getattr(a, "target", None) == "qp" else [a.qp]
        for name in names:
            check_backend(name.strip())
    if hasattr(a, "out"):
        check_out_dir(a.out)
    check_json_file(getattr(a, "json_file", None))
    speed = getattr(a, "speed", None)
    if speed is not None and not (speed > 0 and speed < float("inf")):  # NaN fails too
        raise ArgumentError("--speed", "a finite positive factor", str(speed))
    check_scheduler(getattr(a, "scheduler", None))
    if getattr(a, "source", None):
        from .experiments.racetrack import extra_sources

        try:
            extra_sources(a.source)
        except InputError as exc:
            raise ArgumentError("--source", "a registered source NAME or NAME:NUMBER it "
                                f"accepts ({exc})", repr(a.source)) from None
