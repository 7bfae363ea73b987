"""Half-space state constraints ``A x[idx] ≤ b`` (walls, corridors: eq. 24-25)."""

from __future__ import annotations

import numpy as np

from ..exceptions import InputError, ShapeError
from ..kernels import as_c, fast
from ..validation import as_vector
from .base import ConstraintAbstract, ConstraintValues, check_position_indices


class HalfSpace(ConstraintAbstract):
    """``A @ x[indices] <= b`` with ``A`` (m, d) (a single ``a`` (d,) is one row).

    ``indices`` are the state (and tangent) indices ``A``'s columns act on; default the first
    ``d``.

    >>> HalfSpace([0, 1], 0.2)          # y <= 0.2 on a 2-D state
    >>> HalfSpace([[0, 1], [0, -1]], [0.2, 0.0])   # 0 <= y <= 0.2
    """

    def __init__(self, A, b, indices=None, **kw):
        try:
            A = np.atleast_2d(np.asarray(A, dtype=float))
        except (TypeError, ValueError):
            raise InputError("A", "a finite (m, d) matrix or (d,) vector", repr(A)) from None
        if A.ndim != 2 or A.size == 0 or not np.all(np.isfinite(A)):
            raise InputError("A", "a finite (m, d) matrix or (d,) vector", str(np.shape(A)))
        b = as_vector("b", np.atleast_1d(b), A.shape[0])
        if indices is not None:
            idx = np.asarray(indices)
            if idx.ndim != 1 or idx.size != A.shape[1]:
                raise ShapeError("indices", f"{A.shape[1]} indices (one per column of A)",
                                 str(idx.shape))
        super().__init__(A.shape[0], **kw)
        self.A, self.b = A, b
        self.A.flags.writeable = self.b.flags.writeable = False
        self.indices = None if indices is None else np.asarray(indices, dtype=int)

    def create_data(self, model, N):
        """Checks ``A``'s columns against the model; the constant Jacobian ``Gx``."""
        data = super().create_data(model, N)
        idx = (np.arange(self.A.shape[1]) if self.indices is None
               else check_position_indices("indices", self.indices, model))
        if idx.max() >= model.ndx:
            raise InputError("A", f"at most ndx={model.ndx} columns (one per state index)",
                             str(self.A.shape[1]))
        data.indices = data.support = idx
        data.idx64 = np.ascontiguousarray(idx, dtype=np.int64)
        data.Gx = np.zeros((self.nrows, model.ndx))
        data.Gx[:, idx] = self.A
        data.Gx_knots = data.constant("Gx", data.Gx)  # per knot, made once
        return data

    def evaluate(self, data, xs, us):
        """``g = A x[indices] - b`` with a constant ``Gx``."""
        nb = fast()
        if nb is not None and type(xs) is np.ndarray and xs.ndim == 2:
            g = np.empty((len(xs), self.nrows))
            nb.halfspace(as_c(xs), data.idx64, as_c(self.A), as_c(self.b), g)
        else:
            g = xs[:, data.indices] @ self.A.T - self.b
        return ConstraintValues(g, data.Gx_knots)
