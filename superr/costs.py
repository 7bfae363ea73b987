"""Quadratic tracking costs on the state manifold (eq. 29 and its tracking generalisation).

.. math::
    J = r_N^T Q_T r_N
        + \\sum_{k=0}^{N-1} \\big(r_k^T Q r_k + (u_k - u^{ref}_k)^T R (u_k - u^{ref}_k)\\big),
    \\qquad r_k = x_k \\ominus x^{ref}_k

(no factor ½, as in the paper). The SQP uses the Gauss-Newton Hessian ``2 Jᵀ Q J`` with
``J = ∂(x ⊖ x_ref)/∂x``.

A :class:`QuadraticCost` is a description (weights and default references as given); the
weights sized for one model, the references of one horizon and the stacked weight arrays
live in the :class:`CostData` that :meth:`QuadraticCost.create_data` makes for a problem.
"""

from __future__ import annotations

import numpy as np

from .exceptions import InputError, ShapeError
from .kernels import as_c, fast
from .validation import as_matrix


def _weight(name, W, n):
    if W is None:
        return np.zeros((n, n))
    try:
        W = np.asarray(W, dtype=float)
    except (TypeError, ValueError):
        raise InputError(name, "a weight matrix, diagonal or scalar", repr(W)) from None
    if W.ndim == 0:
        W = float(W) * np.eye(n)
    elif W.ndim == 1:
        W = np.diag(W) if W.size == n else W
    W = as_matrix(name, W, (n, n))
    if not np.allclose(W, W.T) or np.linalg.eigvalsh(W)[0] < -1e-12:
        raise InputError(name, "a symmetric positive semi-definite weight", "an indefinite one")
    return 0.5 * (W + W.T)


def _reference(name, value, rows, n):
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ShapeError(name, f"shape ({n},) or ({rows}, {n}), finite", repr(value)) from None
    if a.shape == (n,):
        a = np.tile(a, (rows, 1))
    if a.shape != (rows, n) or not np.all(np.isfinite(a)):
        raise ShapeError(name, f"shape ({n},) or ({rows}, {n}), finite", str(np.shape(value)))
    return a


class CostData:
    """One problem's cost: weights (ndx/nu-sized), references (N+1, nx) / (N, nu), stacked W."""

    def __init__(self, cost: QuadraticCost, model, N: int):
        self.cost, self.model, self.N = cost, model, N
        self.Q = _weight("Q", cost.Q, model.ndx)
        self.R = _weight("R", cost.R, model.nu)
        self.QT = _weight("QT", cost.QT, model.ndx)
        self.euclidean = model.nx == model.ndx
        #: the state's compiled Gauss-Newton model (StateQuadrotor.gauss_newton_batch) or None
        self.gauss_newton = (None if self.euclidean
                             else getattr(model.state, "gauss_newton_batch", None))
        self.x_ref = np.tile(model.state.zero(), (N + 1, 1))
        self.u_ref = np.zeros((N, model.nu))
        # C order: the compiled Gauss-Newton model reads it without a copy per evaluation
        self.W = np.ascontiguousarray(
            np.concatenate([np.broadcast_to(self.Q, (N,) + self.Q.shape), self.QT[None]]))
        # constant: one C-ordered read-only tile (the kernels read it without a copy)
        self.Huu = np.ascontiguousarray(np.broadcast_to(2.0 * self.R, (N,) + self.R.shape))
        self.Huu.flags.writeable = False
        self.set_reference(cost.x_ref, cost.u_ref)

    def set_reference(self, x_ref=None, u_ref=None) -> None:
        """Replace the references (None keeps the current one)."""
        m, N = self.model, self.N
        if x_ref is not None:
            self.x_ref[:] = _reference("x_ref", x_ref, N + 1, m.nx)
        if u_ref is not None:
            self.u_ref[:] = _reference("u_ref", u_ref, N, m.nu)


class QuadraticCost:
    """Stage weights ``Q`` (ndx) and ``R`` (nu), terminal ``QT`` (ndx); references by knot.

    Weights accept a matrix, a diagonal vector or a scalar. ``x_ref`` is (nx,) or (N+1, nx)
    (its last row is the terminal target), ``u_ref`` is (nu,) or (N, nu); both default to
    zero / the model's origin. A problem's references can be replaced with
    :meth:`superr.ShootingProblem.set_reference` (MPC tracking); the cost object is never
    changed, so one cost may serve problems of any ``N`` and model.
    """

    def __init__(self, Q=None, R=None, QT=None, x_ref=None, u_ref=None):
        self.Q, self.R, self.QT = Q, R, QT
        self.x_ref, self.u_ref = x_ref, u_ref

    def create_data(self, model, N: int) -> CostData:
        """Weights and references sized for ``model`` and a horizon ``N`` (checked here)."""
        return CostData(self, model, N)

    @staticmethod
    def _residuals(data, xs):
        if data.euclidean:
            return xs - data.x_ref, None
        S = data.model.state
        return S.difference_batch(data.x_ref, xs), S.Jdifference_batch(data.x_ref, xs)[1]

    @staticmethod
    def _input_gradient(data, us):
        """``gu = 2 (u − u_ref) R`` (N, nu): one compiled pass when the kernels are active."""
        nb = fast()
        if nb is not None and type(us) is np.ndarray and us.shape == data.u_ref.shape:
            gu = np.empty(us.shape)
            nb.input_gradient(as_c(us), data.u_ref, data.R, gu)
            return gu
        return 2.0 * (us - data.u_ref) @ data.R

    def value(self, data: CostData, xs, us) -> float:
        """The cost ``J`` of a trajectory (eq. 29)."""
        r = (xs - data.x_ref if data.euclidean
             else data.model.state.difference_batch(data.x_ref, xs))
        du = us - data.u_ref
        nb = fast()
        if nb is not None:
            return float(nb.cost_value(as_c(r), as_c(du), data.Q, data.R, data.QT))
        rs = r[:-1]
        return float(np.sum((rs @ data.Q) * rs) + np.sum((du @ data.R) * du)
                     + r[-1] @ data.QT @ r[-1])

    def quadratic(self, data: CostData, xs, us):
        """Gauss-Newton model: gradients ``gx`` (N+1, ndx), ``gu`` (N, nu) and Hessians
        ``Hxx`` (N+1, ndx, ndx), ``Huu`` (N, nu, nu) of J in the tangent space.

        A state manifold with a compiled ``gauss_newton_batch`` (the quadrotor's, when the
        kernels of :mod:`superr.kernels` are active) computes ``gx`` and ``Hxx`` in one call.
        """
        gn = data.gauss_newton
        if gn is not None:
            K, ndx = len(xs), data.model.ndx
            gx, Hxx = np.empty((K, ndx)), np.empty((K, ndx, ndx))
            if gn(data.x_ref, xs, data.W, gx, Hxx):
                return gx, self._input_gradient(data, us), Hxx, data.Huu
        r, J = self._residuals(data, xs)
        W = data.W
        nb = fast() if J is None else None
        if nb is not None:
            gx, Hxx = np.empty(r.shape), np.empty(W.shape)
            nb.euclid_quadratic(W, as_c(r), gx, Hxx)
            return gx, self._input_gradient(data, us), Hxx, data.Huu
        if J is None:
            gx = 2.0 * np.einsum("kij,kj->ki", W, r)
            Hxx = 2.0 * W
        else:
            WJ = W @ J
            gx = 2.0 * np.einsum("kji,kj->ki", WJ, r)
            Hxx = 2.0 * np.swapaxes(J, 1, 2) @ WJ
        gu = 2.0 * (us - data.u_ref) @ data.R
        return gx, gu, Hxx, data.Huu
