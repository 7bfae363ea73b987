"""``jit``: numba's ``njit`` with an on-disk cache shared by every install on the machine.

Compiled kernels are cached by the content of their source file, in
``$SUPERR_KERNEL_CACHE`` or ``$XDG_CACHE_HOME/superr/numba`` (default ``~/.cache``): a
fresh clone, a new venv or a wheel install of the same kernels loads what another one
compiled, so compilation is paid once per machine. When that directory is not writable,
numba's own locations are tried (``__pycache__`` beside the source, numba's user-wide
cache; ``NUMBA_CACHE_DIR`` when set takes precedence over all of these); where nothing is
writable numba refuses ``cache=True`` at decoration time and the kernel is compiled once per
process instead — a read-only install works, only its first call is slower.
"""

from __future__ import annotations

import hashlib
import os
import sys

import numba

# fastmath stays off: the kernels reproduce the NumPy reference to rounding
_OPTS = {"nogil": True, "error_model": "numpy", "boundscheck": False}
_HERE = os.path.dirname(os.path.abspath(__file__))


def _cache_root() -> str:
    root = os.environ.get("SUPERR_KERNEL_CACHE")
    if not root:
        base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"),
                                                                  ".cache")
        root = os.path.join(base, "superr", "numba")
    return root


def _register_locator() -> None:
    """Put a content-addressed locator for this package's kernels first in numba's list
    (numba's caching internals: skipped silently if they change)."""
    try:
        from numba.core import caching
        from numba.core import config as nb_config

        base_cls = caching._CacheLocator
        mixin = caching._SourceFileBackedLocatorMixin
        impl = caching.CacheImpl
    except (ImportError, AttributeError):
        return

    class SuperrKernelLocator(mixin, base_cls):
        """``<cache root>/<python>-<sha256 of the kernel file>``: one directory per kernel
        source, whatever path the package is installed at."""

        def __init__(self, py_func, py_file):
            self._py_file = py_file
            self._lineno = py_func.__code__.co_firstlineno
            with open(py_file, "rb") as f:
                digest = hashlib.sha256(f.read()).hexdigest()[:20]
            tag = f"py{sys.version_info[0]}{sys.version_info[1]}"
            name = os.path.splitext(os.path.basename(py_file))[0]
            self._cache_path = os.path.join(_cache_root(), f"{tag}-{name}-{digest}")

        def get_cache_path(self):
            return self._cache_path

        @classmethod
        def from_function(cls, py_func, py_file):
            if nb_config.CACHE_DIR or os.path.dirname(os.path.abspath(py_file)) != _HERE:
                return None  # NUMBA_CACHE_DIR set, or not one of superr's kernels
            return super().from_function(py_func, py_file)

    classes = impl._locator_classes
    if not any(c.__name__ == "SuperrKernelLocator" for c in classes):
        classes.insert(0, SuperrKernelLocator)


_register_locator()


def jit(fn=None, *, inline: bool = False):
    """``numba.njit(fn, cache=True)``, falling back to no cache when none can be written;
    ``inline=True`` inlines a small helper into its callers (numba's ``inline="always"``)."""
    if fn is None:
        return lambda f: jit(f, inline=inline)
    opts = dict(_OPTS, inline="always") if inline else _OPTS
    try:
        return numba.njit(cache=True, **opts)(fn)
    except RuntimeError:  # "cannot cache function ...: no locator available"
        return numba.njit(cache=False, **opts)(fn)
