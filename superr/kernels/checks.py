"""numba kernels of the cheap per-iteration checks (one pass instead of several reductions).

The NumPy reference is :func:`superr.solver._check_stack`.
"""

from __future__ import annotations

import math

from ._jit import jit


@jit
def stack_stats(S):
    """``(finite, smallest diagonal entry or 0)`` of a stack of square blocks (K, n, n).

    ``finite`` is False when an entry is NaN or inf or when the sum of all entries
    overflows (the reference's one-reduction test)."""
    K, n = S.shape[0], S.shape[1]
    total, lo = 0.0, 0.0
    ok = True
    for k in range(K):
        for i in range(n):
            for j in range(S.shape[2]):
                v = S[k, i, j]
                if not math.isfinite(v):
                    ok = False
                total += v
            d = S[k, i, i]
            if d < lo:
                lo = d
    return ok and math.isfinite(total), lo
