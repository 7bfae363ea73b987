"""Finite-difference twin of any action model (Crocoddyl's ``ActionModelNumDiff``).

Central differences in the tangent space: ``Fx[:, i] ≈ (f(x ⊕ h e_i) ⊖ f(x ⊖ h e_i)) / 2h``,
with the difference taken at ``f(x)``. Used by the tests against every ``calc_diff``.
"""

from __future__ import annotations

import numpy as np

from .base import ActionModelAbstract


class ActionModelNumDiff(ActionModelAbstract):
    """Wraps ``model``; ``calc_diff`` fills Jacobians by central differences of ``calc``."""

    def __init__(self, model: ActionModelAbstract, h: float = 1e-6):
        self.model = model
        self.h = float(h)
        super().__init__(model.state, model.nu, model.npar, model.dt, p_nominal=model.p_nominal)

    def create_data(self, **buffers):
        """A data object that also holds the wrapped model's data (``inner``)."""
        d = super().create_data(**buffers)
        d.inner = self.model.create_data()
        return d

    def calc(self, data, x, u, p):
        """Fill ``data.xnext`` with the wrapped model's ``f(x, u, p)``."""
        self.model.calc(data.inner, x, u, p)
        data.xnext[:] = data.inner.xnext

    def _f(self, data, x, u, p):
        self.model.calc(data.inner, x, u, p)
        return data.inner.xnext.copy()

    def calc_diff(self, data, x, u, p):
        """Fill ``data.xnext`` and ``Fx``, ``Fu``, ``Fp`` by central differences of ``calc``.

        Steps: ``h`` along each tangent direction of ``x``, ``h max(1, |u_i|)`` and
        ``h max(1, |p_i|)`` for inputs and parameters.
        """
        S, h = self.state, self.h
        f0 = self._f(data, x, u, p)
        data.xnext[:] = f0
        for i in range(self.ndx):
            e = np.zeros(self.ndx)
            e[i] = h
            fp_ = self._f(data, S.integrate(x, e), u, p)
            fm_ = self._f(data, S.integrate(x, -e), u, p)
            data.Fx[:, i] = (S.difference(f0, fp_) - S.difference(f0, fm_)) / (2 * h)
        for i in range(self.nu):
            e = np.zeros(self.nu)
            e[i] = h * max(1.0, abs(u[i]))
            fp_ = self._f(data, x, u + e, p)
            fm_ = self._f(data, x, u - e, p)
            data.Fu[:, i] = (S.difference(f0, fp_) - S.difference(f0, fm_)) / (2 * e[i])
        for i in range(self.npar):
            e = np.zeros(self.npar)
            e[i] = h * max(1.0, abs(p[i]))
            fp_ = self._f(data, x, u, p + e)
            fm_ = self._f(data, x, u, p - e)
            data.Fp[:, i] = (S.difference(f0, fp_) - S.difference(f0, fm_)) / (2 * e[i])

    def pose(self, x):
        """The wrapped model's pose (finite differences change nothing about where it is)."""
        return self.model.pose(x)

    def poses(self, xs):
        """The wrapped model's poses."""
        return self.model.poses(xs)

    def visual(self):
        """The wrapped model's look."""
        return self.model.visual()
