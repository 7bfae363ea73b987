"""``jit``: numba's ``njit`` with an on-disk cache where one is writable (imports numba).

``cache=True`` writes compiled code next to the source (``__pycache__``) or, for a
read-only install, to numba's user-wide cache directory; where neither is writable numba
refuses ``cache=True`` at decoration time, and the kernel is compiled per process instead.
"""

from __future__ import annotations

import numba

# fastmath stays off: the kernels reproduce the NumPy reference to rounding
_OPTS = {"nogil": True, "error_model": "numpy", "boundscheck": False}


def jit(fn):
    """``numba.njit(fn, cache=True)``, falling back to no cache when none can be written."""
    try:
        return numba.njit(cache=True, **_OPTS)(fn)
    except RuntimeError:  # "cannot cache function ...: no locator available"
        return numba.njit(cache=False, **_OPTS)(fn)
