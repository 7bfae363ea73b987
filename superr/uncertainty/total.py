"""The sum of the bound sources' contributions, its checks and its result (eq. 21, 22).

Sources are independent, so their contributions add: :func:`total` asks every source bound
to the problem (a :class:`BoundSource`) for its :class:`~superr.uncertainty.Contribution`,
checks each (shapes, finite values, non-negative diagonals; an error names the source) and
sums them into an :class:`Uncertainty`. A source may offer a batched kernel
(:meth:`~superr.uncertainty.UncertaintySource.batch_kernel`): the sources that share one
are computed in one call, which gives what their own ``contribute`` would (the paper's
three sources do; a plugin source can offer its own). The solver only calls :func:`total`
and adds the back-offs; it never names a source.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..exceptions import CovarianceError, InputError, ShapeError
from ..kernels import fast, plain
from .base import Contribution, PropagationContext, SourceData, UncertaintySource

_sum, _min, _max = np.add.reduce, np.minimum.reduce, np.maximum.reduce
_F8 = np.dtype(np.float64)


@dataclass
class BoundSource:
    """A source bound to one problem: the description, the data this binding owns, and the
    batched kernel the source offered when it was bound (None: its own ``contribute``)."""

    source: UncertaintySource
    data: SourceData
    kernel: object = field(init=False)

    def __post_init__(self):
        self.kernel = self.source.batch_kernel()  # (the description is fixed once bound)

    @property
    def name(self) -> str:
        """The source's label in reports."""
        return self.source.name or type(self.source).__name__


@dataclass
class Uncertainty:
    """The summed covariances along a plan and the back-offs they give (eq. 21, 22, 25, 27).

    Attributes
    ----------
    Sx : (N+1, ndx, ndx) state covariance, or None without state contributions.
    Su : (N, nu, nu) input covariance, or None.
    Se : constraint -> (N+1, ne, ne) exogenous (obstacle-centre) covariance.
    contributions : source label -> its :class:`~superr.uncertainty.Contribution`.
    backoffs : one (K_c, m_c) array per constraint [constraint units] (the solver's).
    """

    Sx: np.ndarray | None = None
    Su: np.ndarray | None = None
    Se: dict = field(default_factory=dict)
    contributions: dict = field(default_factory=dict)
    backoffs: list = field(default_factory=list)


def check_shapes(name: str, c, problem) -> None:
    """A contribution's type and shapes (its values: :func:`check_values`)."""
    if not isinstance(c, Contribution):
        raise InputError(f"{name}.contribute", "a Contribution", type(c).__name__)
    m, N = problem.model, problem.N
    for part, S, shape in (("Sx", c.Sx, (N + 1, m.ndx, m.ndx)), ("Su", c.Su, (N, m.nu, m.nu))):
        if S is not None and (not isinstance(S, np.ndarray) or S.shape != shape):
            raise ShapeError(f"{name}: {part}", f"shape {shape}",
                             str(getattr(S, "shape", type(S).__name__)))
    for con, S in c.Se.items():
        ne = int(getattr(con, "ne", 0))
        if ne < 1 or not any(con is k for k in problem.constraints):
            raise InputError(f"{name}: Se", "keys that are the problem's uncertain-centre "
                             "constraints", getattr(con, "name", repr(con)))
        shape = (N + 1, ne, ne)
        if np.shape(S) != shape:
            raise ShapeError(f"{name}: Se[{con.name}]", f"shape {shape}", str(np.shape(S)))


def _nonnegative_diagonal(name: str, part, S) -> None:
    d = S.diagonal(0, 1, 2)
    lo = _min(d, axis=None, initial=0.0)
    if lo < 0.0:  # lo == 0 passes whatever the largest entry is
        hi = _max(d, axis=None, initial=0.0)
        if lo < -1e-12 * max(1.0, hi, -lo):
            k = int(np.argmin(np.min(d, axis=1)))
            raise CovarianceError(_where(name, part), "a non-negative diagonal",
                                  f"{float(d.min()):.3g} at knot {k}")


def _where(name: str, part) -> str:
    """``"source: Sx"``, ``"source: Su"`` or ``"source: Se[constraint]"`` (made when raising)."""
    return f"{name}: {part}" if isinstance(part, str) else f"{name}: Se[{part.name}]"


def diagonal_range(S: np.ndarray) -> tuple[float, float, bool]:
    """``(min(0, min diagonal), max(0, max diagonal), all entries finite)`` of a stack
    (K, n, n): one compiled pass when the kernels are active (float64, C order), else the
    NumPy reductions (the reference)."""
    nb = fast()
    if nb is not None and plain(S):
        return nb.diagonal_range(S)
    d = S.diagonal(0, 1, 2)
    return (float(_min(d, axis=None, initial=0.0)), float(_max(d, axis=None, initial=0.0)),
            bool(np.isfinite(S).all()))


def _stacks(contributions: dict):
    """``(name, part, stack)`` of every contribution's stacks, in order."""
    for name, c in contributions.items():
        for part, S in (("Sx", c.Sx), ("Su", c.Su), *(c.Se.items() if c.Se else ())):
            if S is not None:  # part: "Sx", "Su" or a constraint (named only when raising)
                yield name, part, (S if type(S) is np.ndarray else np.asarray(S))


def check_values(contributions: dict, u: Uncertainty, arrays: tuple | None = None) -> None:
    """Finite covariances with non-negative diagonals, or an error naming the source.

    Compiled kernels: every contribution stack in one call (``first_failing``; stacks that
    are not float64 in C order take the reference). ``arrays`` are those stacks when the
    caller gathered them already (in :func:`_stacks` order). The reference reads
    finiteness off the sums (a NaN or inf in any contribution makes its sum non-finite): one
    reduction per summed stack. Only when a check fails are the contributions checked one
    by one, in order, for the error to name the first failing source."""
    nb = fast()
    if arrays is None:
        arrays = tuple(S for _, _, S in _stacks(contributions))
    if nb is not None and len(arrays) > 0 and plain(*arrays):
        if nb.first_failing(arrays) < 0:
            return
        finite = False
    else:
        finite = all(S is None or np.isfinite(_sum(S, axis=None))
                     for S in (u.Sx, u.Su, *u.Se.values()))
    for name, part, S in _stacks(contributions):
        if not finite and not np.isfinite(_sum(S, axis=None)):
            raise CovarianceError(_where(name, part), "finite covariances", "NaN or inf")
        _nonnegative_diagonal(name, part, S)


def _label(cs: dict, name: str) -> str:
    """A source's key in the contributions ``cs``: its name, or ``name#2``, ``name#3`` ...
    for a second, third source of that name (every source is kept)."""
    return name if name not in cs else f"{name}#{sum(k.split('#')[0] == name for k in cs) + 1}"


def _fits(S, shape) -> bool:
    """``S`` is None or an array of ``shape`` (what the sum takes without further checks)."""
    return S is None or (type(S) is np.ndarray and S.shape == shape)


def _batched(ctx: PropagationContext, bound: list[BoundSource]):
    """What the sources' batched kernels give: ``(contributions, totals)``, the
    contributions one per bound source (None where its own ``contribute`` runs), the totals
    ``(Σ^x, Σ^u, ok)`` when one kernel computed every source, else None."""
    one = bound[0].kernel
    if one is not None and all(b.kernel is one for b in bound):  # one kernel for all
        out = one.contribute_batch(ctx, bound, True)
        return (out[0], out[1]) if out is not None else ([None] * len(bound), None)
    groups: dict = {}  # kernel -> the indices of its sources (a kernel hashes by identity)
    for i, b in enumerate(bound):
        if b.kernel is not None:
            groups.setdefault(b.kernel, []).append(i)
    cs, totals = [None] * len(bound), None
    for kernel, idx in groups.items():
        out = kernel.contribute_batch(ctx, [bound[i] for i in idx], len(idx) == len(bound))
        if out is not None:
            for i, c in zip(idx, out[0], strict=True):
                cs[i] = c
            totals = out[1]
    return cs, totals


def total(problem, lin, bound: list[BoundSource], K=None) -> Uncertainty:
    """Every bound source's contribution at the linearisation ``lin`` (with gains ``K``, or
    None for the open loop), checked and summed (no back-offs: the solver adds them).

    Sources sharing a batched kernel are computed in one call; when one kernel computed
    every source and summed and checked them (the same bits as the loop below), its totals
    are taken as they are. A failing check raises the error of the first failing source."""
    shapes = ((problem.N + 1, problem.model.ndx, problem.model.ndx),
              (problem.N, problem.model.nu, problem.model.nu))
    ctx = PropagationContext(problem, lin.xs, lin.us, lin.p, lin.Fx, lin.Fu, lin.Fp, K,
                             t0=problem.t0)
    given, totals = _batched(ctx, bound) if bound else ([], None)
    if totals is not None and _fits(totals[0], shapes[0]) and _fits(totals[1], shapes[1]):
        u = Uncertainty(totals[0], totals[1])
        cs = u.contributions
        for b, c in zip(bound, given, strict=True):
            cs[_label(cs, b.name)] = c
        if not totals[2]:
            check_values(cs, u)  # raises, naming the first failing source
        return u
    return _summed(ctx, bound, given, shapes)


def _summed(ctx, bound, given, shapes) -> Uncertainty:
    """:func:`total`'s loop: the contributions ``given`` (one per source, None where its own
    ``contribute`` runs), their shapes checked, summed in bound order, values checked."""
    u = Uncertainty()
    cs = u.contributions
    arrays = []  # every stack, in _stacks order, for one value check
    Sx = Su = None
    own_x = False  # Sx is a sum made here (not a source's array): add on in place
    for b, c in zip(bound, given, strict=True):
        if c is None:
            c = b.source.contribute(ctx, b.data)
        cx, cu = (c.Sx, c.Su) if type(c) is Contribution else (None, None)
        if (cx is None and cu is None) or c.Se or not (_fits(cx, shapes[0])
                                                         and _fits(cu, shapes[1])):
            check_shapes(b.name, c, ctx.problem)  # the general case (and the errors)
            cx, cu = c.Sx, c.Su
        cs[_label(cs, b.name)] = c
        if cx is not None:
            if Sx is None:
                Sx = cx
            elif own_x and cx.dtype is _F8:
                Sx += cx
            else:
                Sx = Sx + cx
                own_x = Sx.dtype is _F8
            arrays.append(cx)
        if cu is not None:
            Su = cu if Su is None else Su + cu
            arrays.append(cu)
        for con, S in c.Se.items():
            u.Se[con] = S if con not in u.Se else u.Se[con] + S
            arrays.append(S if type(S) is np.ndarray else np.asarray(S))
    u.Sx, u.Su = Sx, Su
    check_values(cs, u, tuple(arrays))
    return u
