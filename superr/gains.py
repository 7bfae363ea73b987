"""COMPUTEGAINS: feedback gains ``K_k = ∂u_k/∂x_k`` from the LQ approximation at a solution.

A backward Riccati recursion on the QP's Hessian and the linearised dynamics:

.. math::
    Q_{xx} = H_{xx,k} + F_x^T V F_x,\\ Q_{uu} = H_{uu,k} + F_u^T V F_u,\\ Q_{ux} = F_u^T V F_x

``K_k = −Q_{uu}^{-1} Q_{ux}`` where no input-dependent constraint is active. Active rows
``C_x δx + C_u δu = 0`` of input constraints (bounds at their limit, detected from the QP's
multipliers) are kept active in the tail problem, so the gain is the sensitivity of the
constrained optimum (a saturated rotor does not respond):

.. math::
    \\begin{bmatrix} Q_{uu} & C_u^T \\\\ C_u & 0 \\end{bmatrix}
    \\begin{bmatrix} K \\\\ M \\end{bmatrix} = -\\begin{bmatrix} Q_{ux} \\\\ C_x \\end{bmatrix}

Active *state* constraints are not imposed on the tail problem (Gauss-Newton Hessian, no
constraint curvature): a documented approximation, exact for input-constrained LQ problems.

With the compiled kernels active (:mod:`superr.kernels`) the recursion is one numba call
(:func:`superr.kernels.gains.compute_gains`); the loop below is the reference.
"""

from __future__ import annotations

import functools

import numpy as np

from .kernels import as_c, fast, plain

_max = np.maximum.reduce


def _shape(a):
    """``np.shape(a)`` without its Python frames for an array (the hot path)."""
    return a.shape if type(a) is np.ndarray else np.shape(a)


class ActiveRows(list):
    """Per-knot active rows ``None`` or ``(Cx (a, ndx), Cu (a, nu))`` (a list, as
    :func:`compute_gains` takes it), also packed: rows ``ptr[k]:ptr[k+1]`` of ``Cx``, ``Cu``
    belong to knot ``k``."""

    ptr: np.ndarray
    Cx: np.ndarray
    Cu: np.ndarray


def _packed(active, N, ndx, nu):
    """``(ptr (N+1,), Cx (A, ndx), Cu (A, nu))`` of a per-knot list of active rows."""
    if isinstance(active, ActiveRows):
        return active.ptr, active.Cx, active.Cu
    ptr = np.zeros(N + 1, dtype=np.int64)
    cx, cu = [], []
    for k in range(N):
        act = None if active is None else active[k]
        a = 0 if act is None else len(act[1])
        if a:
            cx.append(np.asarray(act[0], float).reshape(a, ndx))
            cu.append(np.asarray(act[1], float).reshape(a, nu))
        ptr[k + 1] = ptr[k] + a
    if not cx:
        return ptr, np.zeros((0, ndx)), np.zeros((0, nu))
    return ptr, np.ascontiguousarray(np.vstack(cx)), np.ascontiguousarray(np.vstack(cu))


@functools.lru_cache(maxsize=64)
def _no_rows(ndx, nu):
    """``(Cx (0, ndx), Cu (0, nu))``, made once per size."""
    return np.zeros((0, ndx)), np.zeros((0, nu))


def compute_gains(Fx, Fu, Hxx, Huu, active=None, reg: float = 1e-9) -> np.ndarray:
    """Gains (N, nu, ndx). ``active[k]`` is ``None`` or ``(Cx (a, ndx), Cu (a, nu))``."""
    N, ndx, nu = Fu.shape
    nb = fast()
    if nb is not None and (_shape(Fx) == (N, ndx, ndx) and _shape(Hxx) == (N + 1, ndx, ndx)
                           and _shape(Huu) == (N, nu, nu)):  # else NumPy raises
        K = np.empty((N, nu, ndx))
        ptr, Cx, Cu = _packed(active, N, ndx, nu)
        nb.compute_gains(as_c(Fx), as_c(Fu), as_c(Hxx), as_c(Huu), float(reg), ptr, Cx, Cu, K)
        return K
    K = np.zeros((N, nu, ndx))
    V = Hxx[N].copy()
    eye = reg * np.eye(nu)
    for k in range(N - 1, -1, -1):
        A, B = Fx[k], Fu[k]
        VA, VB = V @ A, V @ B
        Qxx = Hxx[k] + A.T @ VA
        Quu = Huu[k] + B.T @ VB + eye
        Qux = B.T @ VA
        act = None if active is None else active[k]
        if act is None or len(act[1]) == 0:
            Kk = -np.linalg.solve(Quu, Qux)
            K[k] = Kk
            V = Qxx + Qux.T @ Kk  # Quu K + Qux = 0 at the unconstrained optimum
            V = 0.5 * (V + V.T)
            continue
        else:
            Cx, Cu = act
            a = Cu.shape[0]
            KKT = np.zeros((nu + a, nu + a))
            KKT[:nu, :nu] = Quu
            KKT[:nu, nu:] = Cu.T
            KKT[nu:, :nu] = Cu
            rhs = -np.vstack([Qux, Cx])
            sol = np.linalg.lstsq(KKT, rhs, rcond=None)[0]
            Kk = sol[:nu]
        K[k] = Kk
        V = Qxx + Qux.T @ Kk + Kk.T @ Qux + Kk.T @ Quu @ Kk
        V = 0.5 * (V + V.T)
    return K


def active_input_rows(problem, lin, duals, tol: float = 1e-6) -> ActiveRows:
    """Per-knot active rows ``(Cx, Cu)`` of input-dependent constraints from QP multipliers
    (a row is active where its multiplier exceeds ``tol`` times the constraint's largest).
    Within a knot, rows keep the order of the constraints, then of their rows."""
    N = problem.N
    kk, cxs, cus = [], [], []
    nb = fast()
    for c, ks, cv, z in zip(problem.constraints, problem.knots, lin.cons, duals, strict=False):
        if not c.uses_input or z is None:
            continue
        if type(z) is not np.ndarray:
            z = np.asarray(z)
        if z.size == 0:
            continue
        if nb is not None and plain(z):
            top_abs, top = nb.dual_peaks(z)  # the two reductions below in one pass
        else:
            top_abs, top = float(_max(np.abs(z), axis=None)), _max(z, axis=None)
        thr = tol * max(1.0, top_abs)
        if top <= thr:  # none above the threshold: no active row (NaN: look)
            continue
        jj, rr = (z > thr).nonzero()  # (the method: np.nonzero's frame costs as much)
        if jj.size:
            kk.append((ks if type(ks) is np.ndarray else np.asarray(ks))[jj])
            cxs.append(cv.Gx[jj, rr])
            cus.append(cv.Gu[jj, rr])
    out = ActiveRows([None] * N)
    out.ptr = np.zeros(N + 1, dtype=np.int64)
    if not kk:  # no active row (the empty blocks are shared: nothing in them can change)
        out.Cx, out.Cu = _no_rows(problem.model.ndx, problem.model.nu)
        return out
    if len(kk) == 1:  # one constraint's rows: in knot order already (its knots are sorted)
        kk, Cx, Cu = kk[0], cxs[0], cus[0]
        if not (kk[1:] >= kk[:-1]).all():  # a hand-made knot list out of order
            order = kk.argsort(kind="stable")
            kk, Cx, Cu = kk[order], Cx[order], Cu[order]
    else:
        kk, Cx, Cu = np.concatenate(kk), np.concatenate(cxs), np.concatenate(cus)
        order = kk.argsort(kind="stable")
        kk, Cx, Cu = kk[order], Cx[order], Cu[order]
    out.Cx = Cx = np.ascontiguousarray(Cx, dtype=float)
    out.Cu = Cu = np.ascontiguousarray(Cu, dtype=float)
    counts = np.bincount(kk, minlength=N)[:N]
    counts.cumsum(out=out.ptr[1:])
    ptr = out.ptr.tolist()  # Python ints: the per-knot views below index with them
    for k in counts.nonzero()[0].tolist():
        a, b = ptr[k], ptr[k + 1]
        out[k] = (Cx[a:b], Cu[a:b])
    return out
