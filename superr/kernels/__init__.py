"""Compiled batch kernels (numba) beside the pure-NumPy reference, and the switch between them.

superr's hot loops — the quadrotor's RK4 with its Jacobians over all knots, the SO(3) state
helpers, the Riccati gains, the Ψ/Π/Θ recursions, process-noise propagation and sandwiches,
the back-off row variances, the cost's Gauss-Newton model and the in-place fill of the QP's
fixed pattern — each have two implementations: the NumPy code in their own module (the
tested reference) and a numba kernel here. Which one runs is one process-wide choice:

>>> import superr.kernels
>>> superr.kernels.set_kernels("numpy")     # the reference path
>>> with superr.kernels.use_kernels("numba"):   # compiled, for this block only
...     pass

``"auto"`` (the default) is ``"numba"`` when numba imports, else ``"numpy"``; the
environment variable ``SUPERR_KERNELS`` (``numpy``, ``numba`` or ``auto``) sets the
default of a new process. Both paths give the same results to rounding (the tests compare
them to 1e-9 on every model, source and constraint). Any other value of ``SUPERR_KERNELS``
warns once (a :class:`~superr.warnings.SuperrWarning` naming the variable and its value)
and means ``"auto"``: the variable is read lazily, by the first kernel call of a process,
deep inside whatever computation comes first, where an error would stop a controller or a
campaign over a choice that changes speed, never results.

Kernels are compiled on first use and cached on disk (``~/.cache/superr/numba`` or
``$SUPERR_KERNEL_CACHE``: :mod:`superr.kernels._jit`), so the compilation is paid once per
machine; a process that compiles on a cold cache says so in one line on stderr, and warns once
where no cache directory can be written (:mod:`superr.kernels._notice`; the kernels still run,
compiled once per process). ``python -m superr.kernels`` compiles them ahead of time (``make
install`` does). numba is imported only when a kernel first runs, never at ``import superr``.
"""

from __future__ import annotations

import contextlib
import os

import numpy as np

from ..exceptions import InputError, MissingExtraError

__all__ = ["set_kernels", "get_kernels", "use_kernels", "numba_available", "fast", "as_c",
           "plain"]

NAMES = ("numpy", "numba", "auto")

_state = {"name": None, "module": None, "available": None}


def numba_available() -> bool:
    """Whether numba can be imported (checked once)."""
    if _state["available"] is None:
        try:
            import numba  # noqa: F401
        except Exception:  # not installed, or broken against this numpy
            _state["available"] = False
        else:
            _state["available"] = True
    return _state["available"]


def _resolve(name: str) -> str:
    if name == "auto":
        return "numba" if numba_available() else "numpy"
    if name == "numba" and not numba_available():
        raise MissingExtraError("compiled kernels (kernels='numba')", "numba", "all")
    return name


def set_kernels(name: str) -> str:
    """Choose the kernels of this process: ``"numpy"``, ``"numba"`` or ``"auto"``.

    Returns the name that is now active (``"auto"`` resolved). ``"numba"`` without numba
    installed raises :class:`~superr.exceptions.MissingExtraError`.
    """
    if not isinstance(name, str) or name not in NAMES:
        raise InputError("kernels", f"one of {list(NAMES)}", repr(name))
    _state["name"] = _resolve(name)
    return _state["name"]


def get_kernels() -> str:
    """The active kernels' name, ``"numpy"`` or ``"numba"``."""
    if _state["name"] is None:
        raw = os.environ.get("SUPERR_KERNELS", "auto")
        env = raw.strip().lower() or "auto"
        if env not in NAMES:  # a warning, not an error: see the module docstring
            import warnings

            from ..warnings import SuperrWarning

            warnings.warn(f"SUPERR_KERNELS={raw!r} is not one of {list(NAMES)}: using "
                          "'auto'", SuperrWarning, stacklevel=2)
            env = "auto"
        set_kernels(env)
    return _state["name"]


@contextlib.contextmanager
def use_kernels(name: str):
    """Run a block with the given kernels, then restore the previous choice."""
    before = get_kernels()
    set_kernels(name)
    try:
        yield get_kernels()
    finally:
        _state["name"] = before


def fast():
    """The compiled kernels' namespace when ``"numba"`` is active, else None (NumPy path).

    The hot paths call this on every evaluation; it costs a dictionary look-up.
    """
    name = _state["name"]
    if name is None:
        name = get_kernels()
    if name != "numba":
        return None
    mod = _state["module"]
    if mod is None:
        from . import compiled as mod

        _state["module"] = mod
    return mod


_F8 = np.dtype(np.float64)


def as_c(a):
    """``a`` as a C-ordered float64 array, without a copy when it already is one (what the
    kernels take). A read-only array (a constant Jacobian, a weight) is passed as it is: the
    kernels only read their inputs, and numba keeps one more specialisation for it."""
    if type(a) is np.ndarray and a.dtype is _F8 and a.flags.c_contiguous:
        return a  # (dtype is the native float64 singleton)
    return np.array(a, dtype=np.float64, order="C")


def plain(*arrays) -> bool:
    """Whether every one of ``arrays`` is a float64 ndarray in C order: what a kernel takes
    as it is. The one guard in front of the kernels: a caller checks it (and the shapes the
    kernel indexes, beside it), else converts with :func:`as_c` or takes the NumPy path."""
    for a in arrays:
        if not (type(a) is np.ndarray and a.dtype is _F8 and a.flags.c_contiguous):
            return False
    return True
