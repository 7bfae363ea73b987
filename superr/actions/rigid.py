"""The rigid-body state manifold R³ × R³ × SO(3) × R³ and vectorised SO(3) helpers.

Quaternions are ordered ``(w, x, y, z)``; rotation perturbations are in the body frame
(``R ⊕ δθ = R exp(δθ)``), as in Pinocchio. Every helper takes leading batch axes.

:class:`StateQuadrotor`'s batch methods run compiled kernels
(:mod:`superr.kernels.rigid`) when they are active and the arguments are plain stacks
(one or two dimensions, same number of rows); the NumPy code here is the reference.
"""

from __future__ import annotations

import numpy as np

from ..kernels import as_c, fast, plain
from .state import StateAbstract

__all__ = ["StateQuadrotor", "quat_exp", "quat_log", "quat_mul", "quat_to_rot", "skew"]

_I3 = np.eye(3)
_ROT = slice(6, 9)  # rows/cols of δθ in the tangent

# -- small vectorised SO(3) / quaternion helpers (leading axes are batch axes) ------------------
_SKEW = np.cross(_I3[:, None], _I3[None, :]).transpose(0, 2, 1).reshape(3, 9)  # skew(e_k)


def skew(a):
    """``skew(a) @ b == cross(a, b)`` for ``a`` of shape (..., 3)."""
    a = np.asarray(a, float)
    return (a @ _SKEW).reshape(a.shape + (3,))


def _qmat(q, right=False):
    """4×4 matrix of ``q ⊗ ·`` (or of ``· ⊗ q`` if ``right``), quaternions (w, x, y, z)."""
    w, x, y, z = q
    s = -1.0 if right else 1.0
    return np.array([[w, -x, -y, -z], [x, w, -s * z, s * y],
                     [y, s * z, w, -s * x], [z, -s * y, s * x, w]])


_QL = np.stack([_qmat(e) for e in np.eye(4)]).reshape(4, 16)  # q @ _QL = L(q), flattened
_QR3 = np.stack([_qmat(e, True)[1:] for e in np.eye(4)]).reshape(4, 12)  # rows 1: of R(q)


def _quat_mul(a, b):
    return ((a @ _QL).reshape(a.shape[:-1] + (4, 4)) @ b[..., None])[..., 0]


def quat_to_rot(q):
    """Rotation matrices (..., 3, 3) of unit quaternions (..., 4) ordered (w, x, y, z)."""
    q = np.asarray(q, float)
    L = (q @ _QL[:, 4:]).reshape(q.shape[:-1] + (3, 4))  # rows 1: of L(q)
    Rr = (q @ _QR3).reshape(q.shape[:-1] + (3, 4))
    return L @ np.swapaxes(Rr, -1, -2)  # (L(q) R(q)ᵀ)[1:, 1:]


def _half_angle(phi):
    """``θ²``, ``cos(θ/2)`` and ``sin(θ/2)/(θ/2)`` of rotation vectors (..., 3), no cancellation."""
    t2 = np.sum(phi * phi, -1)
    h = 0.5 * np.maximum(np.sqrt(t2), 1e-12)
    return t2, np.cos(h), np.sin(h) / h


def _quat_exp(phi):
    t2, ch, ah = _half_angle(phi)
    return np.concatenate([ch[..., None], (0.5 * ah)[..., None] * phi], -1)


def _quat_log(q):
    q = np.where(q[..., :1] < 0, -q, q)  # shortest rotation
    n = np.maximum(np.linalg.norm(q[..., 1:], axis=-1, keepdims=True), 1e-300)
    return (2.0 * np.arctan2(n, q[..., :1]) / n) * q[..., 1:]


def _rodrigues(phi, jac=True):
    """``exp(φ)`` and (if ``jac``) the right Jacobian ``Jr(φ)`` (= ``pin.Jexp3``), (n, 3, 3).

    ``A = sin θ/θ``, ``B = (1 − cos θ)/θ²`` from half angles; ``C = (1 − A)/θ²`` loses digits
    for small θ but only multiplies ``K² = O(θ²)``, so ``Jr`` stays accurate to ~1e-16.
    """
    t2, ch, ah = _half_angle(phi)
    A, B = (ah * ch)[:, None, None], (0.5 * ah * ah)[:, None, None]
    K = skew(phi)
    K2 = phi[:, :, None] * phi[:, None, :] - t2[:, None, None] * _I3
    E = _I3 + A * K + B * K2
    if not jac:
        return E, None
    return E, _I3 - B * K + (1.0 - A) / np.maximum(t2, 1e-300)[:, None, None] * K2


def _stacks(a, b, na, nb_) -> bool:
    """Both one row or both the same stack of rows, of widths ``na`` and ``nb_``."""
    return (a.ndim == b.ndim and a.ndim in (1, 2) and a.shape[:-1] == b.shape[:-1]
            and a.shape[-1] == na and b.shape[-1] == nb_)


def _rows(a):
    """``a`` as C-ordered float64 rows (a 2-D C array is passed as it is)."""
    a = as_c(a)
    return a if a.ndim == 2 else a.reshape(-1, a.shape[-1])


def _row_kernel(kernel, a, b, na, nb_, nout):
    """``kernel(a, b, out)`` of a row-wise state kernel for a plain stack (no conversion), one
    state (a one-row view) or any stack of rows (converted); None when the shapes are not
    the kernel's (then the NumPy composition runs, and raises)."""
    fits = plain(a, b)
    if fits and a.ndim == 2 and a.shape[1] == na and b.shape == (len(a), nb_):
        out = np.empty((a.shape[0], nout))  # the hot path: no conversion, no reshape
        kernel(a, b, out)
        return out
    if fits and a.shape == (na,) and b.shape == (nb_,):
        out = np.empty((1, nout))
        kernel(a[None], b[None], out)
        return out[0]
    a, b = np.asarray(a, float), np.asarray(b, float)
    if _stacks(a, b, na, nb_):
        out = np.empty(a.shape[:-1] + (nout,))
        kernel(_rows(a), _rows(b), out.reshape(-1, nout))
        return out
    return None


class StateQuadrotor(StateAbstract):
    """R³ × R³ × SO(3) × R³: ``nx = 13`` (unit quaternion), ``ndx = 12`` (δθ in the body frame)."""

    def __init__(self):
        super().__init__(13, 12)

    def zero(self):
        """The origin (13,): zero position, velocities and ω, identity quaternion."""
        return np.r_[np.zeros(6), 1.0, np.zeros(6)]  # identity quaternion

    def integrate_batch(self, xs, dxs):
        """``x ⊕ dx`` row-wise (also works on single vectors); quaternions are renormalised."""
        nb = fast()
        if nb is not None:
            out = _row_kernel(nb.so3_integrate, xs, dxs, 13, 12, 13)
            if out is not None:
                return out
        xs, dxs = np.asarray(xs, float), np.asarray(dxs, float)
        out = np.empty(np.broadcast_shapes(xs.shape[:-1], dxs.shape[:-1]) + (13,))
        out[..., :6] = xs[..., :6] + dxs[..., :6]
        q = _quat_mul(xs[..., 6:10], _quat_exp(dxs[..., 6:9]))
        out[..., 6:10] = q / np.linalg.norm(q, axis=-1, keepdims=True)
        out[..., 10:] = xs[..., 10:] + dxs[..., 9:]
        return out

    def difference_batch(self, x0s, x1s):
        """``x1 ⊖ x0`` row-wise; ``δθ = log(R0ᵀ R1)``."""
        nb = fast()
        if nb is not None:
            d = _row_kernel(nb.so3_difference, x0s, x1s, 13, 13, 12)
            if d is not None:
                return d
        x0s, x1s = np.asarray(x0s, float), np.asarray(x1s, float)
        q0 = x0s[..., 6:10] * np.array([1.0, -1.0, -1.0, -1.0])
        d = np.empty(np.broadcast_shapes(x0s.shape[:-1], x1s.shape[:-1]) + (12,))
        d[..., :6] = x1s[..., :6] - x0s[..., :6]
        d[..., 6:9] = _quat_log(_quat_mul(q0, x1s[..., 6:10]))
        d[..., 9:] = x1s[..., 10:] - x0s[..., 10:]
        return d

    integrate = integrate_batch
    difference = difference_batch

    def interpolate_batch(self, xs, j, j1, a):
        """``x_j ⊕ a (x_{j1} ⊖ x_j)`` row-wise (:meth:`StateAbstract.interpolate_batch`),
        one compiled call for a plain (n, 13) stack when the kernels are active."""
        nb = fast()
        if (nb is not None and plain(xs) and xs.ndim == 2 and xs.shape[1] == 13
                and type(a) is np.ndarray and a.shape == (len(j), 1) and len(j1) == len(j)):
            out = np.empty((len(j), 13))
            nb.so3_interpolate(xs, np.asarray(j, dtype=np.int64), np.asarray(j1, dtype=np.int64),
                               as_c(a).reshape(-1), out)
            return out
        return super().interpolate_batch(xs, j, j1, a)

    def shift_batch(self, xs, tail, x_lin, du, j, j1, a):
        """The MPC's shift (:meth:`superr.ShootingProblem.shift` with a linearisation) in
        one compiled call: ``[xs; f ⊕ (F_x (x_N ⊖ x_lin) + F_u du)]`` interpolated at
        ``j``, ``j1``, ``a``; None when the kernels are off or the arrays do not fit (the
        caller then composes :meth:`difference_batch`, :meth:`integrate_batch` and
        :meth:`interpolate_batch`, the reference)."""
        nb = fast()
        f, Fx, Fu = tail
        if not (nb is not None and plain(xs) and xs.ndim == 2 and xs.shape[1] == 13
                and f.shape == (13,)
                and Fx.shape == (12, 12) and Fu.shape == (12, du.shape[0])
                and x_lin.shape == (13,) and a.shape == (len(j), 1) and len(j1) == len(j)):
            return None
        out = np.empty((len(j), 13))
        nb.so3_shift(xs, as_c(f), as_c(Fx), as_c(Fu), as_c(x_lin), as_c(du),
                     np.asarray(j, dtype=np.int64), np.asarray(j1, dtype=np.int64),
                     as_c(a).reshape(-1), out)
        return out

    def gauss_newton_batch(self, x_refs, xs, W, gx, Hxx) -> bool:
        """Compiled Gauss-Newton model of ``Σ r_kᵀ W_k r_k``, ``r_k = x_k ⊖ x_ref,k``, into
        ``gx`` (K, 12) and ``Hxx`` (K, 12, 12); returns False (nothing written) when the
        compiled kernels are not active (:meth:`superr.costs.QuadraticCost.quadratic`)."""
        nb = fast()
        if nb is None:
            return False
        nb.so3_gauss_newton(_rows(x_refs), _rows(xs), as_c(W), gx, Hxx)
        return True

    def Jintegrate(self, x, dx):
        """Jacobians ``(∂(x⊕dx)/∂x, ∂(x⊕dx)/∂dx)`` (12, 12): ``exp(δθ)ᵀ`` and ``Jr(δθ)`` blocks."""
        E, Jr = _rodrigues(np.asarray(dx[6:9], float)[None])
        Jx, Jd = np.eye(12), np.eye(12)
        Jx[_ROT, _ROT] = E[0].T
        Jd[_ROT, _ROT] = Jr[0]  # = pin.Jexp3
        return Jx, Jd

    def Jdifference_batch(self, x0s, x1s):
        """Stacked ``(∂/∂x0, ∂/∂x1)`` of ``x1 ⊖ x0``: ``Jlog(R0ᵀR1)`` in closed form (n, 12, 12)."""
        nb = fast()
        if nb is not None:
            x0s, x1s = np.asarray(x0s, float), np.asarray(x1s, float)
            if x0s.ndim == 2 and _stacks(x0s, x1s, 13, 13):
                J0, J1 = np.empty((len(x0s), 12, 12)), np.empty((len(x0s), 12, 12))
                nb.so3_jdifference(_rows(x0s), _rows(x1s), J0, J1)
                return J0, J1
        phi = self.difference_batch(x0s, x1s)[:, 6:9]
        n = len(phi)
        t2 = np.sum(phi * phi, -1)
        t = np.sqrt(t2)
        small = t < 1e-4
        ts = np.where(small, 1.0, t)
        # Jr⁻¹(φ) = I + K/2 + (1/θ² − (1 + cos θ)/(2 θ sin θ)) K²
        c = np.where(small, 1.0 / 12.0 + t2 / 720.0,
                     1.0 / ts**2 - (1.0 + np.cos(ts)) / (2.0 * ts * np.sin(ts)))
        K = skew(phi)
        Jl = _I3 + 0.5 * K + c[:, None, None] * (K @ K)
        E = _rodrigues(phi, jac=False)[0]
        J1 = np.tile(np.eye(12), (n, 1, 1))
        J0 = -J1.copy()
        J1[:, _ROT, _ROT] = Jl
        J0[:, _ROT, _ROT] = -Jl @ np.swapaxes(E, 1, 2)
        return J0, J1

    def Jdifference(self, x0, x1):
        """Jacobians ``(∂(x1⊖x0)/∂x0, ∂(x1⊖x0)/∂x1)`` (12, 12) of single states (13,)."""
        J0, J1 = self.Jdifference_batch(np.asarray(x0)[None], np.asarray(x1)[None])
        return J0[0], J1[0]


quat_mul = _quat_mul
quat_exp = _quat_exp
quat_log = _quat_log
