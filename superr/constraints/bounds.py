"""Input bounds ``lower ≤ u ≤ upper`` as linear chance constraints on Σ^u (eq. 7, 25)."""

from __future__ import annotations

import numpy as np

from ..exceptions import InputError
from ..kernels import as_c, fast
from .base import ConstraintAbstract, ConstraintData, ConstraintValues


class InputBounds(ConstraintAbstract):
    """Rows ``u - upper ≤ 0`` then ``lower - u ≤ 0`` (2·nu rows per knot).

    Scalar bounds apply to every input of whatever model the constraint is used with; vector
    bounds must have one entry per input. The hard limits of the MPC's commands.
    """

    def __init__(self, lower, upper, **kw):
        try:
            lo = np.atleast_1d(np.asarray(lower, dtype=float))
            up = np.atleast_1d(np.asarray(upper, dtype=float))
            lo, up = np.broadcast_arrays(lo, up)
        except (TypeError, ValueError):
            raise InputError("lower/upper", "numeric vectors or scalars of one size",
                             f"{lower!r} / {upper!r}") from None
        if lo.ndim != 1 or not (np.all(np.isfinite(lo)) and np.all(np.isfinite(up))):
            raise InputError("lower/upper", "finite vectors or scalars", f"{lo} / {up}")
        if np.any(lo >= up):
            raise InputError("lower", "lower < upper elementwise", f"{lo} >= {up}")
        self.lower, self.upper = lo.copy(), up.copy()
        self.lower.flags.writeable = self.upper.flags.writeable = False
        super().__init__(2 * lo.size, uses_input=True, **kw)

    def rows(self, model) -> int:
        """``2 nu`` rows per knot."""
        return 2 * model.nu

    def limits(self, nu: int) -> tuple[np.ndarray, np.ndarray]:
        """``(lower (nu,), upper (nu,))`` for a model with ``nu`` inputs (scalars broadcast)."""
        if self.lower.size == 1:
            return np.full(nu, self.lower[0]), np.full(nu, self.upper[0])
        if self.lower.size != nu:
            raise InputError(f"{self.name}.lower", f"{nu} entries (the model's nu) or a scalar",
                             str(self.lower.size))
        return self.lower.copy(), self.upper.copy()

    def create_data(self, model, N):
        """Bounds sized for ``model.nu`` and the constant Jacobians."""
        data = super().create_data(model, N)
        n = model.nu
        data.lower, data.upper = self.limits(n)
        data.support = np.zeros(0, dtype=int)
        data.Gu = np.vstack([np.eye(n), -np.eye(n)])
        data.Gx = np.zeros((2 * n, model.ndx))
        # per knot, made once: a zero broadcast and a contiguous tile (the kernels' reads)
        data.Gx_knots, data.Gu_knots = data.broadcast("Gx", data.Gx), data.constant("Gu", data.Gu)
        return data

    def evaluate(self, data: ConstraintData, xs, us):
        """``g = [u - upper, lower - u]`` with constant ``Gu``."""
        nb = fast()
        if (nb is not None and type(us) is np.ndarray and us.ndim == 2
                and us.shape[1] == data.upper.shape[0]):
            g = np.empty((len(us), 2 * us.shape[1]))
            nb.box_rows(as_c(us), data.lower, data.upper, g)
        else:
            g = np.concatenate((us - data.upper, data.lower - us), axis=1)  # hstack, inlined
        return ConstraintValues(g, data.Gx_knots, data.Gu_knots)  # positional, cheaper
