"""The compiled twins of :mod:`superr.solver`'s reductions: the relative step size
(:func:`step_size`) and the ℓ1 merit's hinge sum (:func:`hinge_sum`: NumPy's pairwise
summation, to the bit, one of the two places the architecture page asks for it)."""

from __future__ import annotations

import numpy as np

from ._jit import jit


@jit
def step_size(xs, us, dxs, dus, relative):
    """``max(|dx| (/ (1 + |x|) when ``relative``), |du| / (1 + |u|), 0)`` over the knots
    (superr.solver._step_size; ``xs`` (N+1, ≥ ndx), ``dxs`` (N+1, ndx))."""
    top = 0.0
    for k in range(dxs.shape[0]):
        for i in range(dxs.shape[1]):
            a = abs(dxs[k, i])
            if relative:
                a /= 1.0 + abs(xs[k, i])
            if a > top:
                top = a
    for k in range(dus.shape[0]):
        for i in range(dus.shape[1]):
            a = abs(dus[k, i]) / (1.0 + abs(us[k, i]))
            if a > top:
                top = a
    return top


@jit
def _pairwise_block(a, lo, n):
    """``a[lo:lo+n]`` for ``n ≤ 128`` summed as NumPy's ``add.reduce`` does (eight
    accumulators from eight elements on)."""
    if n < 8:
        s = a[lo] if n > 0 else 0.0
        for i in range(lo + 1, lo + n):
            s += a[i]
        return s
    r0, r1, r2, r3 = a[lo], a[lo + 1], a[lo + 2], a[lo + 3]
    r4, r5, r6, r7 = a[lo + 4], a[lo + 5], a[lo + 6], a[lo + 7]
    i = 8
    stop = n - n % 8
    while i < stop:
        j = lo + i
        r0 += a[j]
        r1 += a[j + 1]
        r2 += a[j + 2]
        r3 += a[j + 3]
        r4 += a[j + 4]
        r5 += a[j + 5]
        r6 += a[j + 6]
        r7 += a[j + 7]
        i += 8
    res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < n:
        res += a[lo + i]
        i += 1
    return res


@jit
def _pairwise(a, lo, n):
    """``a[lo:lo+n]`` summed as NumPy's ``add.reduce`` does, to the bit: blocks of at most
    128 (:func:`_pairwise_block`), larger ranges split in halves (multiples of 8) and their
    sums added, left + right. Walked with an explicit stack: numba's on-disk cache does not
    survive recursion."""
    if n <= 128:
        return _pairwise_block(a, lo, n)
    slo = np.empty(64, dtype=np.int64)
    sn = np.empty(64, dtype=np.int64)
    side = np.empty(64, dtype=np.int64)  # 0: left half pending, 1: right half pending
    left = np.empty(64)
    top = 0
    slo[0], sn[0], side[0] = lo, n, 0
    while True:
        m = sn[top]
        if m > 128:  # descend into the left half
            h = m // 2
            h -= h % 8
            slo[top + 1], sn[top + 1], side[top + 1] = slo[top], h, 0
            top += 1
            continue
        val = _pairwise_block(a, slo[top], m)
        top -= 1
        while top >= 0:  # hand the sum up: a left half waits for its right one
            if side[top] == 0:
                left[top] = val
                side[top] = 1
                h = sn[top] // 2
                h -= h % 8
                slo[top + 1], sn[top + 1], side[top + 1] = slo[top] + h, sn[top] - h, 0
                top += 1
                break
            val = left[top] + val
            top -= 1
        if top < 0:
            return val


@jit
def hinge_sum(gs, betas):
    """``Σ_c Σ max(g_c + β_c, 0)`` over a tuple of constraints' C-ordered (K, m) values and
    back-offs (superr.solver.Solver.merit: each constraint's sum as NumPy's, added in
    order; NaN propagates)."""
    n = 0
    for c in range(len(gs)):
        n = max(n, gs[c].size)
    work = np.empty(n)
    total = 0.0
    for c in range(len(gs)):
        g = gs[c].reshape(-1)
        b = betas[c].reshape(-1)
        for i in range(g.shape[0]):
            v = g[i] + b[i]
            work[i] = v if (v > 0.0 or v != v) else 0.0
        total += _pairwise(work, 0, g.shape[0])
    return total
