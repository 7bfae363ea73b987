"""The paper's 2-D toy system (eq. 28), discretised by explicit Euler.

.. math::
    \\dot x = A x + B(p) u,\\quad
    A = \\begin{bmatrix}0.1 & 0\\\\ 0 & 0.2\\end{bmatrix},\\quad
    B(p) = \\begin{bmatrix}1 & 0.1 + p_1\\\\ 0.1 & 1 + p_2\\end{bmatrix}

State ``x = [x, y]`` [m], input ``u`` [m/s], parameters ``p = [p1, p2]`` (nominal 0.1, 0.25).
"""

from __future__ import annotations

import numpy as np

from ..exceptions import InputError
from ..kernels import as_c, fast
from .base import DifferentialActionModelAbstract, IntegratedActionModelEuler
from .visual import Visual, planar_poses


class LinearToyDynamics(DifferentialActionModelAbstract):
    """Continuous-time eq. 28, in both forms: per knot and for all knots at once (what the
    integrators call; :class:`LinearToyModel` has its own compiled Euler step)."""

    parameter_names = ("p1", "p2")

    def __init__(self, p_nominal=(0.1, 0.25)):
        super().__init__(2, nu=2, npar=2, p_nominal=p_nominal)
        self.A = np.diag([0.1, 0.2])  # [1/s]

    def B(self, p):
        """Input matrix ``B(p)`` (2, 2) of eq. 28."""
        return np.array([[1.0, 0.1 + p[0]], [0.1, 1.0 + p[1]]])

    def calc(self, data, x, u, p):
        """Fill ``data.xdot`` (2,) [m/s] with ``A x + B(p) u``."""
        data.xdot[:] = self.A @ x + self.B(p) @ u

    def calc_diff(self, data, x, u, p):
        """Fill ``data.xdot`` and its Jacobians ``fx = A``, ``fu = B(p)``, ``fp`` (2, 2)."""
        self.calc(data, x, u, p)
        data.fx[:] = self.A
        data.fu[:] = self.B(p)
        data.fp[:] = ((0.0, 0.0), (0.0, 0.0))
        data.fp[0, 0] = u[1]
        data.fp[1, 1] = u[1]

    def calc_batch(self, bdata, xs, us, p):
        """Fill ``bdata.xdot`` (n, 2) with ``A x + B(p) u`` at the rows of ``xs``, ``us``."""
        bdata.xdot[:] = xs @ self.A.T + us @ self.B(p).T

    def calc_diff_batch(self, bdata, xs, us, p):
        """Fill ``bdata.xdot`` and ``fx`` (n, 2, 2) ``= A``, ``fu`` ``= B(p)``, ``fp``."""
        B = self.B(p)
        bdata.xdot[:] = xs @ self.A.T + us @ B.T
        bdata.fx[:], bdata.fu[:] = self.A, B
        bdata.fp[:, 0, 0] = bdata.fp[:, 1, 1] = us[:, 1]  # the off-diagonal entries stay 0


class LinearToyModel(IntegratedActionModelEuler):
    """Eq. 28 with explicit Euler at step ``dt`` [s] (the paper uses 0.01 s)."""

    def __init__(self, dt: float = 0.01, p_nominal=(0.1, 0.25)):
        super().__init__(LinearToyDynamics(p_nominal), dt)

    def pose(self, x):
        """The point ``(x, y, 0)`` [m] with the identity attitude (w, x, y, z) = (1, 0, 0, 0)."""
        x = np.asarray(x, dtype=float)
        if x.shape != (2,):
            raise InputError("x", "shape (2,)", str(x.shape))
        pos, quat = planar_poses(x[None])
        return pos[0], quat[0]

    def poses(self, xs):
        """Positions (K, 3) ``(x, y, 0)`` [m] and identity quaternions (K, 4) of ``xs`` (K, 2)."""
        xs = np.asarray(xs, dtype=float)
        if xs.ndim != 2 or xs.shape[1] != 2:
            raise InputError("xs", "states of shape (K, 2)", str(xs.shape))
        return planar_poses(xs)

    def visual(self):
        """A 3 cm sphere (the paper's toy obstacle has a radius of 0.175 m)."""
        return Visual("sphere", (0.03,))

    def _constants(self, bdata, p):
        """``(Aᵀ, Bᵀ, I + dt A, dt B)`` at ``p``: the Jacobians do not depend on the knot, so
        they are made once per parameter value and ``A`` (which a user may change), and kept
        in the batch data (the model is never changed)."""
        A = self.differential.A
        key = (float(p[0]), float(p[1]))
        kept = getattr(bdata, "toy_constants", None)
        if (kept is None or kept[0] != key or kept[1] is not A
                or not np.logical_and.reduce(kept[2] == A, axis=None)):
            B = self.differential.B(p)
            kept = bdata.toy_constants = (key, A, A.copy(), *(np.ascontiguousarray(M) for M in (
                A.T, B.T, np.eye(2) + self.dt * A, self.dt * B)))
        return kept[3:]

    def _compiled(self, bdata, xs, us, p, jac) -> bool:
        """The batch step through :func:`superr.kernels.toy.toy_euler` (plain (n, 2) rows
        filling the buffers); False when the kernels are off or the arrays do not fit."""
        nb = fast()
        if (nb is None or type(xs) is not np.ndarray or type(us) is not np.ndarray
                or xs.shape != bdata.xnext.shape or us.shape != xs.shape):
            return False
        At, Bt, Fx, Fu = self._constants(bdata, p)
        nb.toy_euler(as_c(xs), as_c(us), At, Bt, self.dt, Fx, Fu, bdata.xnext, bdata.Fx,
                     bdata.Fu, bdata.Fp, jac)
        return True

    def calc_diff_batch(self, bdata, xs, us, p):
        """Vectorised :meth:`calc_diff` over the rows of ``xs`` (n, 2) and ``us`` (n, 2)."""
        if self._compiled(bdata, xs, us, p, True):
            return
        dt = self.dt
        At, Bt, Fx, Fu = self._constants(bdata, p)
        bdata.xnext[:] = xs + dt * (xs @ At + us @ Bt)
        bdata.Fx[:] = Fx
        bdata.Fu[:] = Fu
        bdata.Fp[:] = 0.0
        bdata.Fp[:, 0, 0] = dt * us[:, 1]
        bdata.Fp[:, 1, 1] = bdata.Fp[:, 0, 0]

    def calc_batch(self, bdata, xs, us, p):
        """Vectorised :meth:`calc` over the rows of ``xs`` (n, 2) and ``us`` (n, 2)."""
        if self._compiled(bdata, xs, us, p, False):
            return
        At, Bt = self._constants(bdata, p)[:2]
        bdata.xnext[:] = xs + self.dt * (xs @ At + us @ Bt)
