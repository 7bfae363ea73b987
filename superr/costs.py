"""Quadratic tracking costs on the state manifold (eq. 29 and its tracking generalisation).

.. math::
    J = r_N^T Q_T r_N + \\sum_{k=0}^{N-1} \\big(r_k^T Q r_k + (u_k - u^{ref}_k)^T R (u_k - u^{ref}_k)\\big),
    \\qquad r_k = x_k \\ominus x^{ref}_k

(no factor ½, as in the paper). The SQP uses the Gauss-Newton Hessian ``2 Jᵀ Q J`` with
``J = ∂(x ⊖ x_ref)/∂x``.
"""

from __future__ import annotations

import numpy as np

from .exceptions import InputError, ShapeError
from .types import as_matrix


def _weight(name, W, n):
    if W is None:
        return np.zeros((n, n))
    W = np.asarray(W, dtype=float)
    if W.ndim == 0:
        W = float(W) * np.eye(n)
    elif W.ndim == 1:
        W = np.diag(W) if W.size == n else W
    W = as_matrix(name, W, (n, n))
    if not np.allclose(W, W.T) or np.linalg.eigvalsh(W)[0] < -1e-12:
        raise InputError(name, "a symmetric positive semi-definite weight", "an indefinite one")
    return 0.5 * (W + W.T)


class QuadraticCost:
    """Stage weights ``Q`` (ndx) and ``R`` (nu), terminal ``QT`` (ndx); references by knot.

    Weights accept a matrix, a diagonal vector or a scalar. ``x_ref`` is (nx,) or (N+1, nx)
    (its last row is the terminal target), ``u_ref`` is (nu,) or (N, nu); both default to
    zero / the model's origin and can be replaced with :meth:`set_reference` (MPC tracking).
    """

    def __init__(self, Q=None, R=None, QT=None, x_ref=None, u_ref=None):
        self._Q, self._R, self._QT = Q, R, QT
        self._x_ref_raw, self._u_ref_raw = x_ref, u_ref
        self.model = None

    def bind(self, model, N: int) -> None:
        self.model, self.N = model, N
        self.Q = _weight("Q", self._Q, model.ndx)
        self.R = _weight("R", self._R, model.nu)
        self.QT = _weight("QT", self._QT, model.ndx)
        self.euclidean = model.nx == model.ndx
        self.x_ref = np.tile(model.state.zero(), (N + 1, 1))
        self.u_ref = np.zeros((N, model.nu))
        self.set_reference(self._x_ref_raw, self._u_ref_raw)

    def set_reference(self, x_ref=None, u_ref=None) -> None:
        """Replace the references (None keeps the current one)."""
        m, N = self.model, self.N
        if x_ref is not None:
            x = np.asarray(x_ref, dtype=float)
            if x.shape == (m.nx,):
                x = np.tile(x, (N + 1, 1))
            if x.shape != (N + 1, m.nx) or not np.all(np.isfinite(x)):
                raise ShapeError("x_ref", f"shape ({m.nx},) or ({N + 1}, {m.nx}), finite",
                                 str(np.shape(x_ref)))
            self.x_ref[:] = x
        if u_ref is not None:
            u = np.asarray(u_ref, dtype=float)
            if u.shape == (m.nu,):
                u = np.tile(u, (N, 1))
            if u.shape != (N, m.nu) or not np.all(np.isfinite(u)):
                raise ShapeError("u_ref", f"shape ({m.nu},) or ({N}, {m.nu}), finite",
                                 str(np.shape(u_ref)))
            self.u_ref[:] = u

    def _residuals(self, xs):
        S = self.model.state
        if self.euclidean:
            return xs - self.x_ref, None
        return S.difference_batch(self.x_ref, xs), S.Jdifference_batch(self.x_ref, xs)[1]

    def value(self, xs, us) -> float:
        """The cost ``J`` of a trajectory (eq. 29)."""
        r = (xs - self.x_ref if self.euclidean
             else self.model.state.difference_batch(self.x_ref, xs))
        du = us - self.u_ref
        rs = r[:-1]
        return float(np.sum((rs @ self.Q) * rs) + np.sum((du @ self.R) * du)
                     + r[-1] @ self.QT @ r[-1])

    def quadratic(self, xs, us):
        """Gauss-Newton model: gradients ``gx`` (N+1, ndx), ``gu`` (N, nu) and Hessians
        ``Hxx`` (N+1, ndx, ndx), ``Huu`` (N, nu, nu) of J in the tangent space."""
        r, J = self._residuals(xs)
        W = np.concatenate([np.broadcast_to(self.Q, (self.N,) + self.Q.shape), self.QT[None]])
        if J is None:
            gx = 2.0 * np.einsum("kij,kj->ki", W, r)
            Hxx = 2.0 * W
        else:
            WJ = W @ J
            gx = 2.0 * np.einsum("kji,kj->ki", WJ, r)
            Hxx = 2.0 * np.swapaxes(J, 1, 2) @ WJ
        gu = 2.0 * (us - self.u_ref) @ self.R
        Huu = np.broadcast_to(2.0 * self.R, (self.N,) + self.R.shape)
        return gx, gu, Hxx, Huu
