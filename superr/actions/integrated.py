"""Integrators: a differential model over one time step ``dt``, Jacobians chained.

:class:`IntegratedActionModelEuler` and :class:`IntegratedActionModelRK4` wrap a
:class:`~superr.actions.DifferentialActionModelAbstract`. Per knot (``calc``,
``calc_diff``) they call its per-knot methods; over a horizon (``calc_batch``,
``calc_diff_batch``, what a :class:`~superr.ShootingProblem` calls) they call its batch
methods for all knots at once — Euler one ``calc_diff_batch``; RK4 one ``calc_batch`` per
stage (the stage states), then one ``calc_diff_batch`` on the four stages' states stacked
(4n rows) — and chain the Jacobians for every knot at once: the stage Jacobians
``[f_x f_u f_p]`` (n, ndx, ndx + nu + npar) are carried as one stack through batched
products (``matmul`` over the knot axis), through the manifold's ``Jintegrate_batch``
(skipped for Euclidean space, where it is the identity).

The stages' buffers live in the integrated model's batch data (:class:`IntegratedBatchData`,
which a problem keeps), so a linearisation allocates none; the batch derivative is not
marked ``writes_all`` for that reason (new arrays at each call would mean new stage buffers
too, which cost more than the problem's four copies). A subclass that overrides ``calc`` /
``calc_diff`` without the batch form gets batch methods that loop over its per-knot ones.
"""

from __future__ import annotations

import numpy as np

from .base import ActionBatchData, ActionDataAbstract, ActionModelAbstract
from .differential import DifferentialActionModelAbstract
from .state import StateVector


class _IntegratedData(ActionDataAbstract):
    def __init__(self, model, n_stages, **buffers):
        super().__init__(model, **buffers)
        self.stages = [model.differential.create_data() for _ in range(n_stages)]


class IntegratedBatchData(ActionBatchData):
    """:class:`~superr.actions.ActionBatchData` of an integrated model, with the
    differential model's batch buffers of each stage (``stages``)."""

    def __init__(self, model, n: int):
        super().__init__(model, n)
        self.stages = model._stage_buffers(n)


class _IntegratedActionModel(ActionModelAbstract):
    """A differential model integrated over ``dt`` with ``n_stages`` evaluations per step."""

    n_stages = 1

    def __init__(self, differential: DifferentialActionModelAbstract, dt: float):
        self.differential = differential
        self.parameter_names = differential.parameter_names
        super().__init__(differential.state, differential.nu, differential.npar, dt,
                         p_nominal=differential.p_nominal)
        S = self.state  # Euclidean: ⊕ is + and both Jacobians of integrate are I
        self._euclidean = (isinstance(S, StateVector)
                           and type(S).integrate_batch is StateVector.integrate_batch)
        self._eye = np.eye(self.ndx)

    def __init_subclass__(cls, **kwargs):
        """A subclass that overrides a per-knot method but not its batch twin gets the loop."""
        super().__init_subclass__(**kwargs)
        own = vars(cls)
        for one, many in (("calc", "calc_batch"), ("calc_diff", "calc_diff_batch")):
            if one in own and many not in own:
                setattr(cls, many, getattr(ActionModelAbstract, many))

    def create_data(self, **buffers):
        """One knot's buffers, with the differential model's data of each stage."""
        return _IntegratedData(self, self.n_stages, **buffers)

    def create_batch_data(self, n: int) -> IntegratedBatchData:
        """Stacked buffers of ``n`` knots, with each stage's (:class:`IntegratedBatchData`)."""
        return IntegratedBatchData(self, n)

    def _stages(self, bdata, n):
        """The stages' batch buffers of ``bdata`` if it has them for ``n`` rows, else new."""
        st = getattr(bdata, "stages", None)
        return self._stage_buffers(n) if st is None or st[0].n != n else st

    def _stage_buffers(self, n):
        """The differential model's batch buffers of ``n`` rows for each stage."""
        return [self.differential.create_batch_data(n) for _ in range(self.n_stages)]

    def _stage_jacobian(self, xs, d, G, c):
        """``∂(xs ⊕ d)/∂[x, u, p] = [Jx 0 0] + c Jd G`` (n, ndx, ndx + nu + npar) of a step
        ``d = c k`` from ``xs``, ``G`` = ``∂k/∂[x, u, p]``."""
        if self._euclidean:
            Dx = c * G
            Dx[:, :, :self.ndx] += self._eye
            return Dx
        Jx, Jd = self.state.Jintegrate_batch(xs, d)
        Dx = Jd @ (c * G)
        Dx[:, :, :self.ndx] += Jx
        return Dx

    def _write(self, bdata, xnext, F):
        """``xnext`` (n, nx) and ``F = [Fx Fu Fp]`` (n, ndx, ·) into the leading rows."""
        n, nd, nu = len(xnext), self.ndx, self.nu
        if n == len(bdata.xnext):
            bdata.xnext[:] = xnext
            if F is not None:
                bdata.Fx[:], bdata.Fu[:] = F[:, :, :nd], F[:, :, nd:nd + nu]
                bdata.Fp[:] = F[:, :, nd + nu:]
            return
        bdata.xnext[:n] = xnext
        if F is not None:
            bdata.Fx[:n], bdata.Fu[:n], bdata.Fp[:n] = (F[:, :, :nd], F[:, :, nd:nd + nu],
                                                        F[:, :, nd + nu:])

    def pose(self, x):
        """The differential model's :meth:`~ActionModelAbstract.pose` (same state)."""
        return self.differential.pose(x)

    def poses(self, xs):
        """The differential model's :meth:`~ActionModelAbstract.poses` (same state)."""
        return self.differential.poses(xs)

    def visual(self):
        """The differential model's :meth:`~ActionModelAbstract.visual`."""
        return self.differential.visual()


class IntegratedActionModelEuler(_IntegratedActionModel):
    """Explicit Euler on the manifold: ``x⁺ = x ⊕ dt f_c(x, u, p)``."""

    def calc(self, data, x, u, p):
        """Fill ``data.xnext`` with ``x ⊕ dt f_c(x, u, p)``."""
        s = data.stages[0]
        self.differential.calc(s, x, u, p)
        data.xnext[:] = self.state.integrate(x, self.dt * s.xdot)

    def calc_diff(self, data, x, u, p):
        """Fill ``data.xnext`` and the Jacobians ``Fx``, ``Fu``, ``Fp`` of the Euler step."""
        s = data.stages[0]
        self.differential.calc_diff(s, x, u, p)
        dx = self.dt * s.xdot
        data.xnext[:] = self.state.integrate(x, dx)
        Jx, Jd = self.state.Jintegrate(x, dx)
        data.Fx[:] = Jx + self.dt * (Jd @ s.fx)
        data.Fu[:] = self.dt * (Jd @ s.fu)
        data.Fp[:] = self.dt * (Jd @ s.fp)

    def calc_batch(self, bdata, xs, us, p):
        """``bdata.xnext`` at every row of ``xs`` (n, nx), ``us`` (n, nu): one call of the
        differential model's ``calc_batch``."""
        s = self._stages(bdata, len(xs))[0]
        self.differential.calc_batch(s, xs, us, p)
        self._write(bdata, self.state.integrate_batch(xs, self.dt * s.xdot), None)

    def calc_diff_batch(self, bdata, xs, us, p):
        """``bdata.xnext``, ``Fx``, ``Fu``, ``Fp`` at every row: one ``calc_diff_batch`` of
        the differential model, its Jacobians chained for all knots at once."""
        s = self._stages(bdata, len(xs))[0]
        self.differential.calc_diff_batch(s, xs, us, p)
        d = self.dt * s.xdot
        self._write(bdata, self.state.integrate_batch(xs, d),
                    self._stage_jacobian(xs, d, s.J, self.dt))


class IntegratedActionModelRK4(_IntegratedActionModel):
    """Classical 4th-order Runge-Kutta on the manifold (stage states by ⊕ from ``x``)."""

    _c = (0.5, 0.5, 1.0)
    n_stages = 4

    def _stage_buffers(self, n):
        """Four stages' buffers of ``n`` rows and one of ``4 n`` (the stages' Jacobians)."""
        D = self.differential
        return [D.create_batch_data(n) for _ in range(4)] + [D.create_batch_data(4 * n)]

    def calc(self, data, x, u, p):
        """Fill ``data.xnext`` with the RK4 step from ``x``."""
        st, dt, S = data.stages, self.dt, self.state
        self.differential.calc(st[0], x, u, p)
        for i, c in enumerate(self._c):
            xi = S.integrate(x, c * dt * st[i].xdot)
            self.differential.calc(st[i + 1], xi, u, p)
        k = [s.xdot for s in st]
        data.xnext[:] = S.integrate(x, dt / 6.0 * (k[0] + 2 * k[1] + 2 * k[2] + k[3]))

    def calc_diff(self, data, x, u, p):
        """Fill ``data.xnext`` and ``Fx``, ``Fu``, ``Fp``, chained through the four stages."""
        st, dt, S, D = data.stages, self.dt, self.state, self.differential
        D.calc_diff(st[0], x, u, p)
        dk_dx, dk_du, dk_dp = [st[0].fx], [st[0].fu], [st[0].fp]
        for i, c in enumerate(self._c):
            d = c * dt * st[i].xdot
            xi = S.integrate(x, d)
            Jx, Jd = S.Jintegrate(x, d)
            dxi_dx = Jx + c * dt * (Jd @ dk_dx[i])
            dxi_du = c * dt * (Jd @ dk_du[i])
            dxi_dp = c * dt * (Jd @ dk_dp[i])
            s = st[i + 1]
            D.calc_diff(s, xi, u, p)
            dk_dx.append(s.fx @ dxi_dx)
            dk_du.append(s.fx @ dxi_du + s.fu)
            dk_dp.append(s.fx @ dxi_dp + s.fp)
        w = (dt / 6.0, dt / 3.0, dt / 3.0, dt / 6.0)
        d = sum(wi * s.xdot for wi, s in zip(w, st, strict=True))
        data.xnext[:] = S.integrate(x, d)
        Jx, Jd = S.Jintegrate(x, d)
        data.Fx[:] = Jx + Jd @ sum(wi * a for wi, a in zip(w, dk_dx, strict=True))
        data.Fu[:] = Jd @ sum(wi * a for wi, a in zip(w, dk_du, strict=True))
        data.Fp[:] = Jd @ sum(wi * a for wi, a in zip(w, dk_dp, strict=True))

    def _forward(self, st, xs, us, p):
        """The four stages' ``calc_batch`` from ``xs`` (n, nx): the stage states ``X_i``
        (i = 1..3), the steps ``d_i`` they are reached by, and the RK4 step ``d``."""
        dt, S, D = self.dt, self.state, self.differential
        D.calc_batch(st[0], xs, us, p)
        X, d = [], []
        for i, c in enumerate(self._c):
            d.append((c * dt) * st[i].xdot)
            X.append(S.integrate_batch(xs, d[-1]))
            D.calc_batch(st[i + 1], X[-1], us, p)
        k = [s.xdot for s in st[:4]]
        d.append((dt / 6.0) * (k[0] + 2.0 * (k[1] + k[2]) + k[3]))
        return X, d

    def calc_batch(self, bdata, xs, us, p):
        """``bdata.xnext`` at every row of ``xs`` (n, nx), ``us`` (n, nu): four calls of the
        differential model's ``calc_batch``, one per stage."""
        d = self._forward(self._stages(bdata, len(xs)), xs, us, p)[1]
        self._write(bdata, self.state.integrate_batch(xs, d[-1]), None)

    def calc_diff_batch(self, bdata, xs, us, p):
        """``bdata.xnext``, ``Fx``, ``Fu``, ``Fp`` at every row of ``xs`` (n, nx), ``us``.

        The stage states come from four ``calc_batch`` of the differential model (one per
        stage), their Jacobians from one ``calc_diff_batch`` over the 4n stacked stage
        states; the stages' ``∂k_i/∂[x, u, p]`` are then chained for all knots at once.
        """
        n, dt, nd = len(xs), self.dt, self.ndx
        st = self._stages(bdata, n)
        X, d = self._forward(st, xs, us, p)
        H = st[4]  # the four stages' Jacobians, stacked: rows i n .. (i + 1) n - 1
        self.differential.calc_diff_batch(H, np.concatenate((xs, *X)),
                                          np.concatenate((us, us, us, us)), p)
        H = H.J.reshape(4, n, nd, -1)
        G = H[0]  # ∂k_0/∂[x, u, p]
        Gsum = G.copy()
        for i, c in enumerate(self._c):
            Dx = self._stage_jacobian(xs, d[i], G, c * dt)  # ∂X_i/∂[x, u, p]
            G = H[i + 1, :, :, :nd] @ Dx  # ∂k/∂[x, u, p] = f_x ∂X/∂[x, u, p] + [0 f_u f_p]
            G[:, :, nd:] += H[i + 1, :, :, nd:]
            Gsum += G if i == 2 else 2.0 * G
        self._write(bdata, self.state.integrate_batch(xs, d[-1]),
                    self._stage_jacobian(xs, d[-1], Gsum, dt / 6.0))
