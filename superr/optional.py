"""Optional dependencies (the extras of ``pyproject.toml``) with one clear message.

The core install (numpy, scipy, pin, qpsolvers, piqp) solves every problem; the extras add
the viewer and figures (``viz``), further QP backends (``solvers``) and Dask campaigns
(``cluster``). :func:`require` imports a module of an extra or raises a
:class:`~superr.exceptions.MissingExtraError` saying what to install.
"""

from __future__ import annotations

import importlib

from .exceptions import MissingExtraError

#: module (top-level import name) -> extra that provides it
EXTRAS = {
    "meshcat": "viz",
    "matplotlib": "viz",
    "example_robot_data": "viz",
    "tqdm": "viz",
    "zmq": "viz",
    "proxsuite": "solvers",
    "osqp": "solvers",
    "daqp": "solvers",
    "clarabel": "solvers",
    "distributed": "cluster",
}


def require(module: str, feature: str):
    """Import ``module`` or raise :class:`MissingExtraError` naming ``feature`` and the extra."""
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        top = module.split(".")[0]
        extra = EXTRAS.get(top, "all")
        raise MissingExtraError(feature, top, extra) from exc


def available(module: str) -> bool:
    """Whether ``module`` can be imported (no error)."""
    try:
        importlib.import_module(module)
    except ImportError:
        return False
    return True


class _NoBar:
    """Stand-in for a tqdm bar when tqdm (extra ``viz``) is not installed."""

    def __init__(self, *a, **k):
        pass

    def update(self, n=1):
        pass

    def set_postfix(self, *a, **k):
        pass

    def close(self):
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False


def progress_bar(**kw):
    """A tqdm progress bar, or a silent stand-in without the ``viz`` extra."""
    try:
        from tqdm.auto import tqdm
    except ImportError:
        return _NoBar(**kw)
    return tqdm(**kw)
