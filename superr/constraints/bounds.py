"""Input bounds ``lower ≤ u ≤ upper`` as linear chance constraints on Σ^u (eq. 7, 25)."""

from __future__ import annotations

import numpy as np

from ..exceptions import InputError
from .base import ConstraintAbstract, ConstraintValues


class InputBounds(ConstraintAbstract):
    """Rows ``u - upper ≤ 0`` then ``lower - u ≤ 0`` (2·nu rows per knot)."""

    def __init__(self, lower, upper, **kw):
        lo = np.atleast_1d(np.asarray(lower, dtype=float))
        up = np.atleast_1d(np.asarray(upper, dtype=float))
        lo, up = np.broadcast_arrays(lo, up)
        if lo.ndim != 1 or not (np.all(np.isfinite(lo)) and np.all(np.isfinite(up))):
            raise InputError("lower/upper", "finite vectors or scalars", f"{lo} / {up}")
        if np.any(lo >= up):
            raise InputError("lower", "lower < upper elementwise", f"{lo} >= {up}")
        self.lower, self.upper = lo.copy(), up.copy()
        super().__init__(2 * lo.size, uses_input=True, **kw)

    def bind(self, model):
        n = model.nu
        if self.lower.size == 1 and n > 1:
            self.lower = np.full(n, self.lower[0])
            self.upper = np.full(n, self.upper[0])
            self.nrows = 2 * n
        if self.lower.size != n:
            raise InputError("lower", f"{n} entries (nu)", str(self.lower.size))
        self._Gu = np.vstack([np.eye(n), -np.eye(n)])
        self._Gx = np.zeros((2 * n, model.ndx))

    def x_support(self, ndx):
        return np.zeros(0, dtype=int)

    def evaluate(self, xs, us, ks, ndx, nu):
        K = len(ks)
        g = np.hstack([us - self.upper, self.lower - us])
        if getattr(self, "_JK", None) is None or len(self._JK[0]) != K:  # constant Jacobians
            self._JK = (np.broadcast_to(self._Gx, (K,) + self._Gx.shape),
                        np.broadcast_to(self._Gu, (K,) + self._Gu.shape))
        return ConstraintValues(g=g, Gx=self._JK[0], Gu=self._JK[1])
