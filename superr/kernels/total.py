"""The compiled twin of the value checks of :mod:`superr.uncertainty.total`: a stack's
diagonal range and finiteness (:func:`diagonal_range`) and the first failing stack of a tuple
(:func:`first_failing`, the test of :func:`superr.uncertainty.total.check_values`)."""

from __future__ import annotations

import numpy as np

from ._jit import jit


@jit
def diagonal_range(S):
    """``(min(0, min diag), max(0, max diag), all finite)`` of a C-ordered stack (K, n, n)
    (superr.solver.diagonal_range). Finiteness from the bits: an entry is NaN or ±inf
    exactly when its exponent bits are all set (an integer max, which vectorises)."""
    lo, hi = 0.0, 0.0
    for k in range(S.shape[0]):
        for i in range(S.shape[1]):
            d = S[k, i, i]
            if d < lo:
                lo = d
            if d > hi:
                hi = d
    bits = S.reshape(-1).view(np.int64)
    top = np.int64(0)
    for i in range(bits.size):
        top = max(top, bits[i] & 0x7FF0000000000000)
    return lo, hi, top != 0x7FF0000000000000


@jit
def first_failing(stacks):
    """Index of the first stack of a tuple that is not finite or has a diagonal below
    ``-1e-12 max(1, largest diagonal, |smallest|)``, or -1 (superr.solver._check_values)."""
    for t in range(len(stacks)):
        if not _passes(stacks[t]):
            return t
    return -1


@jit
def _passes(S):
    """A C-ordered stack (K, n, n) is finite with no diagonal entry below
    ``-1e-12 max(1, largest diagonal, |smallest|)`` (:func:`first_failing`'s test)."""
    lo, hi, ok = diagonal_range(S)
    return ok and not (lo < 0.0 and lo < -1e-12 * max(1.0, hi, -lo))
