"""QP backend interface: a persistent object set up once per problem and updated per solve.

The solver hands every backend the stage-wise QP (:class:`~superr.qp.stagewise.StageQP`)
through :meth:`QPBackend.solve_staged`; its default solves the CSC rendering with
``solve(P, q, A, b, G, h, warm)`` (``P`` upper triangle, same pattern every call), the one
method a backend must write. Both return a :class:`QPResult`. A failed solve returns a result
whose ``status`` says why; the SQP decides what to do (an MPC never crashes on it).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np

_all = np.logical_and.reduce  # ndarray.all without its Python frame


@dataclass
class QPResult:
    """A backend's answer. ``x`` primal, ``y`` equality duals, ``z`` inequality duals (≥ 0).

    ``status`` comes from the solver's own verdict: "infeasible" only on its primal
    infeasibility certificate, "max_iter" when it stopped on an iteration or time limit,
    "failed" otherwise. ``info`` keeps the solver's own words (e.g. ``"osqp: primal
    infeasible after 50 iterations"``, ``"clarabel: PrimalInfeasible …"``), also as
    :attr:`reason`.
    """

    status: str                 # "solved", "infeasible", "max_iter", "failed"
    x: np.ndarray | None = None
    y: np.ndarray | None = None
    z: np.ndarray | None = None
    iterations: int = 0
    solve_time: float = 0.0
    info: str = ""

    @property
    def reason(self) -> str:
        """The backend's own words on this solve (same as ``info``)."""
        return self.info

    @property
    def ok(self) -> bool:
        """Solved, with a primal ``x`` that is all finite."""
        return (self.status == "solved" and self.x is not None
                and bool(_all(np.isfinite(self.x), axis=None)))


class QPBackend(ABC):
    """A QP solver kept between solves. ``options`` pass through to the solver unchanged."""

    name: str = ""
    persistent: bool = False

    def __init__(self, **options):
        self.options = dict(options)

    @abstractmethod
    def solve(self, P, q, A, b, G, h, warm=None) -> QPResult:
        """Solve; ``warm`` is an optional previous :class:`QPResult` for warm starting."""

    def configure(self, structure) -> None:  # noqa: B027 (optional hook, no-op)
        """Learn the QP's structure (a :class:`~superr.qp.QPStructure`) before the first
        solve; backends may pick solver settings from it. Default: nothing."""

    def reset(self) -> None:  # noqa: B027 (optional hook, no-op)
        """Forget the persistent set-up (the next solve sets up again)."""

    def stage(self, structure, lin, dx0, backoffs):
        """Optional: the :class:`~superr.qp.stagewise.StageQP` of ``structure`` at ``lin``,
        copied straight into this backend's own data, without the CSC rendering, for
        :meth:`solve_staged`; None (the default) when it cannot (then the matrices are
        rendered and :meth:`solve` runs)."""
        return None

    def solve_staged(self, staged, warm=None) -> QPResult:
        """Solve a :class:`~superr.qp.stagewise.StageQP` (default: its CSC rendering
        through :meth:`solve`)."""
        return self.solve(*staged.matrices(), warm=warm)

    def twin(self) -> QPBackend:
        """A new backend of this kind with the same options and configuration, sharing no
        state with this one: the solver gives it to the soft-constraint QPs it falls back
        on (a user's own backend, configured as given, works through every fallback).

        Default: ``type(self)(**self.options)``, the constructor of every superr backend; a
        backend whose constructor takes other arguments overrides this.
        """
        try:
            return type(self)(**self.options)
        except TypeError as exc:
            from ..exceptions import InputError

            raise InputError(f"qp ({type(self).__name__})", "a backend made as type(backend)("
                             "**backend.options), or one with its own twin()",
                             f"TypeError: {exc}") from None

    def __repr__(self):
        return f"{type(self).__name__}({self.name!r})"


def full_symmetric(P_upper):
    """The symmetric matrix whose upper triangle is stored in ``P_upper``."""
    import scipy.sparse as sp

    return (P_upper + sp.triu(P_upper, 1).T).tocsc()


class StackedPattern:
    """``[A; G]`` in CSC with a fixed pattern: built once, then refilled from ``A.data`` and
    ``G.data`` through a permutation (for solvers that take one constraint matrix)."""

    def __init__(self, A, G):
        import scipy.sparse as sp

        na, ng = A.nnz, G.nnz
        ids_a = sp.csc_matrix((np.arange(1, na + 1, dtype=float), A.indices, A.indptr), A.shape)
        ids_g = sp.csc_matrix((np.arange(na + 1, na + ng + 1, dtype=float), G.indices,
                               G.indptr), G.shape)
        C = sp.vstack([ids_a, ids_g], format="csc")
        C.sort_indices()
        if C.nnz != na + ng:  # explicit zeros must survive stacking
            raise RuntimeError("stacking lost entries of the constraint pattern")
        self.perm = C.data.astype(np.int64) - 1
        self._matrix = C
        self._shape = (A.indptr.copy(), A.indices.copy(), G.indptr.copy(), G.indices.copy())

    def values(self, A, G):
        """The stacked matrix's ``data`` for these values of ``A`` and ``G``."""
        return np.concatenate([A.data, G.data])[self.perm]

    def matrix(self, A, G):
        """A new stacked matrix with these values."""
        self._matrix.data = self.values(A, G)
        return self._matrix.copy()

    def matches(self, A, G) -> bool:
        """``A`` and ``G`` still have the pattern this was built from."""
        ap, ai, gp, gi = self._shape
        return (np.array_equal(A.indptr, ap) and np.array_equal(A.indices, ai)
                and np.array_equal(G.indptr, gp) and np.array_equal(G.indices, gi))


def column_scaling(structure, P, q) -> np.ndarray | None:
    """A diagonal variable scaling ``z = D z̃`` that first-order and active-set solvers need.

    Inputs get ``1/√(Huu)`` (clipped to [1, 1e4]): rotor speeds in rpm have ``Huu ≈ 2e-6``,
    so ``δu`` is in the thousands next to states of order one (ADMM then needs over 10000
    iterations). Slack columns (ℓ1 price ``q_s``, Hessian ≈ 0) get ``0.1 / q_s`` so their
    scaled price is 0.1. ``None`` without a structure (the problem's layout is unknown).
    """
    if structure is None or P.shape[0] != structure.nz:
        return None
    D = np.ones(P.shape[0])
    d = P.diagonal()
    iu = (structure.iu[:, None] + np.arange(structure.nu)[None]).ravel()
    huu = d[iu]
    if huu.size and np.all(huu > 0):
        D[iu] = np.clip(1.0 / np.sqrt(huu), 1.0, 1e4)
    sc = structure.slack_cols
    if sc.size:
        D[sc] = 0.1 / np.maximum(np.abs(q[sc]), 1e-12) if np.all(q[sc] > 0) else 1.0
    return D


def scaled_values(M, D_rows, D_cols):
    """Multipliers for ``M.data`` (CSC) of ``diag(D_rows) M diag(D_cols)``."""
    cols = np.repeat(np.arange(M.shape[1]), np.diff(M.indptr))
    r = 1.0 if D_rows is None else D_rows[M.indices]
    return r * D_cols[cols]


class SymmetricPattern:
    """The full symmetric CSC matrix of an upper triangle, with a fixed pattern.

    ``full_symmetric`` goes through sparse addition, which drops entries that happen to be
    zero: the pattern then changes between solves, and a solver updated in place with it
    (ProxQP's sparse ``update``) silently solves a different problem."""

    def __init__(self, P_upper):
        import scipy.sparse as sp

        n, nnz = P_upper.shape[0], P_upper.nnz
        cols = np.repeat(np.arange(n), np.diff(P_upper.indptr))
        rows = P_upper.indices
        off = rows != cols
        r = np.r_[rows, cols[off]]
        c = np.r_[cols, rows[off]]
        src = np.r_[np.arange(nnz), np.flatnonzero(off)]
        order = np.lexsort((r, c))
        self.perm = src[order]
        indptr = np.r_[0, np.cumsum(np.bincount(c, minlength=n))]
        self._matrix = sp.csc_matrix((np.zeros(r.size), r[order], indptr), shape=(n, n))
        self._pattern = (P_upper.indptr.copy(), P_upper.indices.copy())

    def values(self, P_upper, factor=None):
        """The full matrix's ``data`` (``factor`` multiplies ``P_upper.data`` first)."""
        d = P_upper.data if factor is None else P_upper.data * factor
        return d[self.perm]

    def matrix(self, P_upper, factor=None):
        """A new full symmetric matrix with these values."""
        M = self._matrix.copy()
        M.data = self.values(P_upper, factor)
        return M

    def matches(self, P_upper) -> bool:
        """``P_upper`` still has the pattern this was built from."""
        ip, ix = self._pattern
        return np.array_equal(P_upper.indptr, ip) and np.array_equal(P_upper.indices, ix)


def kkt_residuals(P_upper, q, A, b, G, h, x, y, z):
    """KKT residuals ``(primal, dual, complementarity)`` of a candidate ``(x, y, z)`` of
    ``min ½xᵀPx + qᵀx, Ax = b, Gx ≤ h`` (``z ≥ 0``): row by row relative to ``1 + |b_i|``,
    ``1 + |h_i|`` and ``1 + max|q|``. A solution's quality judged on the original problem,
    whatever the solver says."""
    Px = P_upper @ x + P_upper.T @ x - P_upper.diagonal() * x
    Gx = G @ x
    sh = 1.0 + np.abs(h)
    prim = max(_amax((A @ x - b) / (1.0 + np.abs(b))),
               float(np.max(np.maximum(Gx - h, 0.0) / sh, initial=0.0)))
    dual = _amax(Px + q + A.T @ y + G.T @ z) / (1.0 + _amax(q))
    return prim, dual, _amax(z * (Gx - h) / sh)


def _amax(v) -> float:
    return float(np.max(np.abs(v), initial=0.0))
