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

``"auto"`` (the default) is ``"numba"`` when numba imports and its kernels are compiled for
this machine, else ``"numpy"``; the environment variable ``SUPERR_KERNELS`` (``numpy``,
``numba`` or ``auto``) sets the default of a new process. Both paths give the same results
to rounding (the tests compare them to 1e-9 on every model, source and constraint). Any
other value of ``SUPERR_KERNELS`` warns once (a :class:`~superr.warnings.SuperrWarning`
naming the variable and its value) and means ``"auto"``: the variable is read lazily, by the
first kernel call of a process, deep inside whatever computation comes first, where an error
would stop a controller or a campaign over a choice that changes speed, never results.

**The tiered start.** On a cold cache ``"auto"`` does not wait for the compiler: the process
starts one background compile for the machine, says so in one line on stderr and runs the
NumPy reference itself (``qp="auto"`` then solves with PIQP, then Clarabel); later processes
start compiled (:mod:`superr.kernels._background`; ``SUPERR_BACKGROUND_COMPILE=0`` turns it
off). The choice is made once per process, at its first kernel call, and kept: a process
never swaps kernels by itself. :func:`wait` (or ``set_kernels("numba")``) switches to the
compiled kernels now, waiting for a background compile that runs, else compiling them in the
foreground; ``superr bench`` does so (it times compiled kernels), and so do the experiments'
closed-loop trials (:func:`superr.experiments.closed_loop.run_trial`). An explicit
``qp="riccati"`` in such a process compiles its interior point (a numba kernel, with no NumPy
twin) in the foreground, with the compile notice; the process's other kernels stay NumPy.

Compiled kernels are cached on disk (``~/.cache/superr/numba`` or ``$SUPERR_KERNEL_CACHE``:
:mod:`superr.kernels._jit`), so the compilation is paid once per machine; a process that
compiles on a cold cache in the foreground says so in one line on stderr, and warns once
where no cache directory can be written (:mod:`superr.kernels._notice`; the kernels still
run, compiled once per process: there is no background compile to share then).
``python -m superr.kernels`` compiles them ahead of time and marks the cache ready (``make
install`` does). numba is imported only when a kernel first runs, never at ``import superr``.
"""

from __future__ import annotations

import contextlib
import os

import numpy as np

from ..exceptions import InputError, MissingExtraError

__all__ = ["set_kernels", "get_kernels", "use_kernels", "wait", "numba_available",
           "in_background", "fast", "as_c"]

NAMES = ("numpy", "numba", "auto")

_state = {"name": None, "module": None, "available": None, "background": False}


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


def _resolve(name: str, first: bool = False) -> str:
    """``name`` as the kernels to run; ``first``: the process's own choice (the tiered start
    of ``"auto"``, see the module docstring), not a call of :func:`set_kernels`."""
    _state["background"] = False
    if name == "auto":
        if not numba_available():
            return "numpy"
        if first:
            from . import _background

            _state["background"] = _background.start()
        return "numpy" if _state["background"] else "numba"
    if name == "numba":
        if not numba_available():
            raise MissingExtraError("compiled kernels (kernels='numba')", "numba", "all")
        from . import _background

        _background.wait()
    return name


def set_kernels(name: str) -> str:
    """Choose the kernels of this process: ``"numpy"``, ``"numba"`` or ``"auto"``.

    Returns the name that is now active (``"auto"`` resolved: ``"numba"`` when numba
    imports). ``"numba"`` waits for a background compile that runs (:func:`wait`); without
    numba installed it raises :class:`~superr.exceptions.MissingExtraError`.
    """
    if not isinstance(name, str) or name not in NAMES:
        raise InputError("kernels", f"one of {list(NAMES)}", repr(name))
    _state["name"] = _resolve(name)
    return _state["name"]


def wait(unless_numpy: bool = False) -> str:
    """Run the compiled kernels from now on: wait for the background compile when one runs
    (one line on stderr says so), else compile them in this process at their first use (with
    the compile notice).

    Parameters
    ----------
    unless_numpy : bool
        Keep the NumPy reference where it is chosen explicitly (``SUPERR_KERNELS=numpy``,
        ``set_kernels("numpy")``) or numba is not installed (what ``superr bench`` asks).

    Returns
    -------
    str
        The active kernels, ``"numba"`` (or ``"numpy"`` as ``unless_numpy`` allows); without
        numba installed and ``unless_numpy`` false it raises
        :class:`~superr.exceptions.MissingExtraError`.
    """
    if unless_numpy:
        if not numba_available():
            return get_kernels()
        name = _state["name"]
        if name is None and _requested() == "numpy" or name == "numpy" and \
                not _state["background"]:
            return get_kernels()
    return set_kernels("numba")


def in_background() -> bool:
    """Whether this process runs the NumPy reference because its compiled kernels were cold
    and compile in the background (the tiered start of ``"auto"``; makes the process's
    choice if it is not made yet). ``qp="auto"`` then leaves out the compiled Riccati
    interior point."""
    get_kernels()
    return _state["background"]


def get_kernels() -> str:
    """The active kernels' name, ``"numpy"`` or ``"numba"``."""
    if _state["name"] is None:
        _state["name"] = _resolve(_requested(warn=True), first=True)
    return _state["name"]


def _requested(warn: bool = False) -> str:
    """``SUPERR_KERNELS`` as one of :data:`NAMES` (``"auto"`` when unset or unknown: warned
    once, by the process's first kernel call, with ``warn``)."""
    raw = os.environ.get("SUPERR_KERNELS", "auto")
    env = raw.strip().lower() or "auto"
    if env not in NAMES:  # a warning, not an error: see the module docstring
        if warn:
            import warnings

            from ..warnings import SuperrWarning

            warnings.warn(f"SUPERR_KERNELS={raw!r} is not one of {list(NAMES)}: using "
                          "'auto'", SuperrWarning, stacklevel=3)
        env = "auto"
    return env


@contextlib.contextmanager
def use_kernels(name: str):
    """Run a block with the given kernels, then restore the previous choice."""
    before = get_kernels(), _state["background"]
    set_kernels(name)
    try:
        yield get_kernels()
    finally:
        _state["name"], _state["background"] = before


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
