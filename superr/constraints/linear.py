"""Half-space state constraints ``A x[idx] ≤ b`` (walls, corridors: eq. 24-25)."""

from __future__ import annotations

import numpy as np

from ..exceptions import InputError
from ..types import as_vector
from .base import ConstraintAbstract, ConstraintValues, check_position_indices


class HalfSpace(ConstraintAbstract):
    """``A @ x[indices] <= b`` with ``A`` (m, d) (a single ``a`` (d,) is one row).

    >>> HalfSpace([0, 1], 0.2)          # y <= 0.2 on a 2-D state
    >>> HalfSpace([[0, 1], [0, -1]], [0.2, 0.0])   # 0 <= y <= 0.2
    """

    def __init__(self, A, b, indices=None, **kw):
        A = np.atleast_2d(np.asarray(A, dtype=float))
        if A.ndim != 2 or not np.all(np.isfinite(A)):
            raise InputError("A", "a finite (m, d) matrix or (d,) vector", str(np.shape(A)))
        b = as_vector("b", np.atleast_1d(b), A.shape[0])
        super().__init__(A.shape[0], **kw)
        self.A, self.b = A, b
        self._indices = indices

    def bind(self, model):
        idx = (np.arange(self.A.shape[1]) if self._indices is None
               else check_position_indices("indices", self._indices, model))
        if idx.size != self.A.shape[1]:
            raise InputError("A", f"{idx.size} columns (one per index)", str(self.A.shape[1]))
        self.indices = idx
        self._Gx = np.zeros((self.nrows, model.ndx))
        self._Gx[:, idx] = self.A

    def evaluate(self, xs, us, ks, ndx, nu):
        g = xs[:, self.indices] @ self.A.T - self.b
        K = len(ks)
        if getattr(self, "_GxK", None) is None or len(self._GxK) != K:  # constant Jacobian
            self._GxK = np.broadcast_to(self._Gx, (K,) + self._Gx.shape)
        return ConstraintValues(g=g, Gx=self._GxK)
