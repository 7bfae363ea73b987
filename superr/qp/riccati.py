"""``riccati``: superr's own structured interior point (``auto``, the default backend, runs
it first: :mod:`superr.qp.auto`).

It reads the stage-wise QP (:class:`~superr.qp.stagewise.StageQP`: knot ``k`` owns
``[δx_k, δu_k, its slacks]``, the dynamics couple knot ``k`` to ``k + 1`` only and each
inequality row lies in one knot, as its structure declared): :class:`RiccatiBackend` copies
the blocks straight into per-stage dense arrays and solves with the Riccati-structured
predictor-corrector of :mod:`superr.kernels.ipm` — the approach of HPIPM, compiled with
numba: linear in ``N``, no sparse factorisation, no allocation per solve. CSC matrices are
not read (``auto`` hands them to PIQP). Given the last answer as ``warm`` (the solver passes
it from the second QP of a solve and between MPC steps), it starts from its own last
multipliers, centred.
"""

from __future__ import annotations

import time

import numpy as np

from ..exceptions import InputError
from .base import QPBackend, QPResult
from .stagewise import SLACK_HESSIAN, StageQP

#: tolerances as PIQP's defaults (absolute 1e-8, relative 1e-9; the complementarity Σ λ t
#: within 1e-2 of the dual tolerance, or 1e-4 of it per inequality row where looser: the
#: stop does not tighten with the horizon), at most 60 iterations, slacks
#: eliminated, warm starts kept 0.1 from the boundary (measured over recorded racetrack
#: N 20/80 and 10-obstacle sequences: 0.1-0.3 alike, 1 worse)
DEFAULTS = {"eps_abs": 1e-8, "eps_rel": 1e-9, "max_iter": 60, "eliminate": True,
            "warm_start": 0.1}

#: the kernel's status codes (superr.kernels.ipm) in words, and as QPResult statuses
_WORDS = {0: "solved", 1: "max_iter", 2: "factorisation failed", 3: "primal infeasible",
          4: "non-finite iterate"}
_STATUS = {0: "solved", 1: "max_iter", 3: "infeasible"}  # the rest: "failed"


class _Result(QPResult):
    """A riccati answer: its words are written when first read (formatting them took
    longer than the rest of the answer), and :attr:`ok` does not scan ``x``: the kernel
    reports "solved" only with every entry finite (the solver, the gains and the MPC each
    ask)."""

    @property
    def info(self) -> str:
        words = self.__dict__["_info"]
        if type(words) is tuple:
            status, it, rp, rd, gap = words
            words = self.__dict__["_info"] = (
                f"riccati: {_WORDS.get(status, 'failed')} after {it} iterations "
                f"(primal {rp:.1e}, dual {rd:.1e}, gap {gap:.1e})")
        return words

    @info.setter
    def info(self, words) -> None:
        self.__dict__["_info"] = words

    @property
    def ok(self) -> bool:
        """Solved, with a primal ``x`` (all finite: :func:`superr.kernels.ipm.solve_packed`
        checked it)."""
        return self.status == "solved" and self.x is not None


class _Layout:
    """The interior point's stage arrays for one :class:`~superr.qp.stagewise.StageLayout`
    (made from what its structure declared: no pattern is read), packed into two buffers:
    a :class:`~superr.qp.stagewise.StageQP` is copied in by
    :func:`superr.kernels.ipm.load_stages` and ``load_rows``."""

    def __init__(self, stages, eliminate=True):
        self.staged = None  # the StageQP the stage blocks hold, until it is solved
        N1, nx, nw = stages.N1, stages.nx, stages.nw
        self.nx, self.N1, self.nw, self.nab, self.rmax = nx, N1, nw, stages.nab, stages.rmax
        self.fx, self.d_dst = stages.col, stages.row  # each QP column's and row's place
        # (rows padded to a multiple of 4 elements: every row of H starts on 32 bytes; the
        # kernels read its first nw columns, H.shape[1])
        self.H = np.zeros((N1, nw, nw + (-nw) % 4))
        for s, size in enumerate(stages.width):  # padded variables: unit Hessian
            for j in range(int(size), nw):
                self.H[s, j, j] = 1.0
        self.g = np.zeros((N1, nw))
        from ..kernels.ipm import row_width

        # the products' rows are rw wide (superr.kernels._rows): [A B]'s rows padded to it
        # (no wider: the slacks have no column in the dynamics)
        self.rw = row_width(self.nab)
        self.AB = np.zeros((max(N1 - 1, 1), nx, max(self.nab, self.rw)))
        self.c = np.zeros((max(N1 - 1, 1), nx))
        self.nr, self.Dn, self.Dc = stages.nr, stages.Dn.copy(), stages.Dc.copy()
        self.Dv = np.zeros(self.Dc.shape)
        self.d = np.zeros((N1, stages.rmax))
        self._eliminate(stages.coupled, eliminate)
        self._work()
        # each constraint's knots, stage rows, support, floor and cap rows, packed (load_rows)
        cons = [a for c in stages.cons for a in (c.knots, c.rows, c.support, c.floor, c.cap)]
        self.R, self.rm = self._buffer([(i, a.ndim) for i, a in enumerate(cons)],
                                       dict(enumerate(cons)), np.int64)[:2]

    def _eliminable(self, j, P_off, in_rows) -> bool:
        """Column ``j`` (local, every stage) can be eliminated per row: no Hessian coupling,
        not in the dynamics, in at most one row with other entries, the rest bounds."""
        return j >= self.nab and not P_off[:, j].any() and in_rows[:, j].all()

    def _eliminate(self, P_off, eliminate):
        """Columns from ``nwr`` on (slacks, padding) leave the Riccati recursion: each is
        eliminated exactly through its rows (see :func:`superr.kernels.ipm._weights`);
        ``P_off`` (stage, local column): the column has off-diagonal Hessian entries."""
        N1, nw, rmax = self.N1, self.nw, self.rmax
        Dc, Dn = self.Dc, self.Dn
        nwr = self.nab if eliminate else nw
        while True:
            ok = np.ones((N1, nw), dtype=bool)  # per (stage, column): elimination possible
            kind = np.zeros((N1, rmax), dtype=np.int64)
            rel = np.zeros((N1, rmax), dtype=np.int64)
            crow = -np.ones((N1, max(nw - nwr, 1)), dtype=np.int64)
            brow = -np.ones((N1, max(nw - nwr, 1), 2), dtype=np.int64)
            for k in range(N1):
                for r in range(int(self.nr[k])):
                    ent = Dc[k, r, : Dn[k, r]]
                    el = np.flatnonzero(ent >= nwr)
                    if el.size == 0:
                        continue
                    if Dn[k, r] == 1:
                        kind[k, r] = 2
                        e = ent[0] - nwr
                        slot = np.flatnonzero(brow[k, e] < 0)
                        if slot.size:
                            brow[k, e, slot[0]] = r
                        else:  # a third bound on one column
                            ok[k, ent[0]] = False
                    elif el.size == 1 and crow[k, ent[el[0]] - nwr] < 0:
                        kind[k, r], rel[k, r] = 1, el[0]
                        crow[k, ent[el[0]] - nwr] = r
                    else:  # two eliminated columns in one row, or a column in two rows
                        ok[k, ent[el]] = False
            bad = [j for j in range(nwr, nw) if not self._eliminable(j, P_off, ok)]
            if not bad:
                break
            nwr = max(bad) + 1
        self.nwr, self.rtype, self.rel, self.crow, self.brow = nwr, kind, rel, crow, brow

    def _work(self):
        """The work arrays, then every array packed (:meth:`_pack`)."""
        N1, nx, nw, rmax, nwr = self.N1, self.nx, self.nw, self.rmax, self.nwr
        nv, ne = nwr - nx, max(nw - nwr, 1)
        ncol = max(nwr, self.rw)  # M: the kept columns, its rows as wide as the products'

        from ..kernels.ipm import Dims, state_width

        self.dims = Dims(nx, self.nab, nwr, self.rw, state_width(nx))
        self.ny = N1 * nx  # equality multipliers
        self.warm = False
        shapes = {"x0": (nx,), "w": (N1, nw), "pi": (N1, nx), "lam": (N1, rmax),
                  "t": (N1, rmax), "Pm": (N1, nx, nx), "K": (N1, nv, nx), "L": (N1, nv, nv),
                  "Li": (N1, nv), "M": (ncol, ncol), "PAB": (nx, self.AB.shape[2]),
                  "dl": (N1, ne),
                  "sige": (N1, rmax), "pv": (N1, nx), "kff": (N1, nv), "dw": (N1, nw),
                  "dpi": (N1, nx), "tmp": (nw,), "rw": (N1, nw), "rd": (N1, nx),
                  "ri": (N1, rmax), "rc": (N1, rmax), "sig": (N1, rmax), "g_hat": (N1, nw),
                  "dlam": (N1, rmax), "dt": (N1, rmax), "cs": (N1, nw), "rs": (N1, rmax),
                  "lam0": (N1, rmax)}
        # the rows' non-zeros, compacted from Dc, Dv, Dn, rel at each solve (ipm._compact)
        self.Dcc, self.Dnc, self.relc = self.Dc.copy(), self.Dn.copy(), self.rel.copy()
        shapes["Dvc"] = self.Dv.shape
        self._pack({**{k: getattr(self, k) for k in ("H", "g", "AB", "c", "Dv", "d")},
                    **{k: np.zeros(sh) for k, sh in shapes.items()}})

    def _pack(self, floats):
        """Every array into two buffers (floats, integers) in the order of
        :data:`superr.kernels.ipm.FLOATS` / ``INTS``, the stage and map attributes re-pointed
        at views of them: a solve passes four arrays and two tables (``solve_packed``)
        instead of some sixty arrays, whose dispatch alone cost more than the QP's own
        scatter.

        Each array starts on a 64-byte line, ``H``'s rows on 32 bytes (padded to a multiple of
        4 columns) and ``[A B]`` is as wide as the products' rows, not the stage (the slacks
        have no column in the dynamics). NumPy puts a buffer of this size 16 bytes past a
        page, and the row kernels' 32-byte loads then straddled cache lines: on the
        racetrack's recorded QPs, the two layouts timed interleaved in one process, this one
        saves 5-7 % of a solve at N 80 and 5 % at N 20, the answers to the bit."""
        from ..kernels.ipm import FLOATS, INTS

        self.F, self.fm, floats = self._buffer(FLOATS, floats, np.float64)
        self.Z, self.im, ints = self._buffer(INTS, {k: getattr(self, k) for k, _ in INTS},
                                             np.int64)
        for k in ("H", "g", "AB", "c", "Dv", "d"):
            setattr(self, k, floats[k])
        for k, _ in INTS:
            setattr(self, k, ints[k])

    @staticmethod
    def _buffer(order, arrays, dtype):
        """``(buffer, table, views)``: the arrays copied into one buffer; row ``i`` of the
        table is ``[offset, shape...]`` of ``order[i]``."""
        table = np.zeros((len(order), 4), dtype=np.int64)
        size = 0
        for i, (k, nd) in enumerate(order):
            a = np.asarray(arrays[k])
            if a.ndim != nd:
                raise ValueError(f"packed array {k} has {a.ndim} dimensions, not {nd}")
            table[i, 0] = size
            table[i, 1:1 + nd] = a.shape
            size += -(-a.size // _LINE) * _LINE  # each array on a cache line of its own
        raw = np.zeros(max(size, 1) + _LINE, dtype=dtype)
        skip = (-raw.ctypes.data % 64) // raw.itemsize
        buf = raw[skip:skip + max(size, 1)]
        views = {}
        for i, (k, _) in enumerate(order):
            a = np.asarray(arrays[k])
            v = buf[table[i, 0]:table[i, 0] + a.size].reshape(a.shape)
            v[...] = a
            views[k] = v
        return buf, table, views


#: the packed arrays' alignment, in elements (64 bytes of 8-byte elements)
_LINE = 8


def _check_options(o: dict) -> None:
    """Each riccati option a value the kernel can use, or an error naming it."""
    for key, lo, strict in (("eps_abs", 0.0, True), ("eps_rel", 0.0, False),
                            ("warm_start", 0.0, False)):
        v = o[key]
        ok = isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool)
        if not (ok and np.isfinite(v) and (v > lo if strict else v >= lo)):
            raise InputError(f"qp option {key!r}", f"a finite number {'>' if strict else '>='} "
                             f"{lo:g} for the riccati backend", repr(v))
    n = o["max_iter"]
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise InputError("qp option 'max_iter'", "a positive integer for the riccati backend",
                         repr(n))


class RiccatiBackend(QPBackend):
    """The Riccati-structured interior point of :mod:`superr.kernels.ipm` (see the module
    docstring). Options (:data:`DEFAULTS`): ``eps_abs``, ``eps_rel`` (PIQP's meaning),
    ``max_iter``, ``eliminate`` (slack columns out of the recursion) and ``warm_start`` (the
    warm start's distance from the boundary; 0: always cold)."""

    name = "riccati"
    persistent = True

    def __init__(self, **options):
        unknown = set(options) - set(DEFAULTS)
        if unknown:
            raise InputError(f"qp option {sorted(unknown)[0]!r}",
                             f"one of {sorted(DEFAULTS)} for the riccati backend",
                             "an unknown name")
        super().__init__(**{**DEFAULTS, **options})
        o = self.options
        _check_options(o)
        # (warm start, eps_abs, eps_rel, max_iter) as the kernel takes them, converted once
        self._opts = (float(o["warm_start"]), float(o["eps_abs"]), float(o["eps_rel"]),
                      int(o["max_iter"]))
        from ..kernels import ipm

        self._ipm = ipm
        self._structure = None
        self._stages = None  # the stage arrays (_Layout), made at the first load

    def configure(self, structure):
        """Keep the structure (its stage layout is read at the first load)."""
        self._structure = structure
        self._stages = None

    def reset(self):
        """Forget the stage arrays (made again at the next solve)."""
        self._stages = None

    def solve(self, P, q, A, b, G, h, warm=None) -> QPResult:
        """CSC matrices are not what this backend reads: answered ``failed`` (``auto`` hands
        them to PIQP). The solver hands it stage-wise QPs (:meth:`solve_staged`)."""
        return _refused(time.perf_counter(), "CSC matrices (it reads a StageQP: stage, "
                                             "solve_staged)")

    def stage(self, structure, lin, dx0, backoffs):
        """The :class:`~superr.qp.stagewise.StageQP` of ``structure`` (the configured one)
        at ``lin``, copied straight into the interior point's stage blocks now (the
        solver's QP build), or None when its blocks do not have the layout's shapes."""
        if structure is not self._structure:
            return None
        qp = StageQP(structure, lin, dx0, backoffs)
        return qp if self._load(qp) else None

    def _load(self, qp) -> bool:
        """Copy ``qp`` into the stage blocks (:func:`superr.kernels.ipm.load_stages`,
        ``load_rows``: the values its CSC rendering carries, unchanged); False when it is
        not the configured structure's or a block has another shape."""
        blocks = qp.blocks() if qp.structure is self._structure else None
        if blocks is None:
            return False
        lay = self._stages
        if lay is None:
            lay = self._stages = _Layout(qp.layout, bool(self.options["eliminate"]))
        (Hxx, Huu, Fx, Fu, gx, gu, dx0, gaps), cons = blocks
        sl, ipm, F, fm, R, rm = qp.layout, self._ipm, lay.F, lay.fm, lay.R, lay.rm
        ipm.load_stages(F, fm, Hxx, Huu, Fx, Fu, gx, gu, dx0, gaps, sl.slack_at, sl.penalty,
                        SLACK_HESSIAN)
        for ci, (Gx, Gu, g, beta) in enumerate(cons):
            ipm.load_rows(F, fm, R, rm, ci, Gx, Gu, g, beta)
        lay.staged = qp  # what the stage blocks now hold
        return True

    def solve_staged(self, staged, warm=None) -> QPResult:
        """Solve a :class:`~superr.qp.stagewise.StageQP` (copied into the stage blocks
        first unless :meth:`stage` just did). Given a ``warm`` result (any: the multipliers
        are this backend's own, kept from its last solve), the interior point starts from
        them."""
        t0 = time.perf_counter()
        lay = self._stages
        if lay is None or lay.staged is not staged:
            if not self._load(staged):
                return _refused(t0, "a QP of another structure or shape")
            lay = self._stages
        lay.staged = None  # the solve scales the blocks in place: load again to solve again
        o = self._opts
        # warm only when the caller passes the last solve's answer (the solver does from the
        # second QP of a solve and between MPC steps): a new solve starts cold, so it does not
        # depend on what this backend solved before
        theta = o[0] if lay.warm and warm is not None else 0.0
        x, y, z = np.empty(lay.fx.size), np.empty(lay.ny), np.empty(lay.d_dst.size)
        status, it, rp, rd, gap = self._ipm.solve_packed(
            lay.F, lay.fm, lay.Z, lay.im, lay.dims, theta, o[1], o[2], o[3], x, y, z)
        return self._answer(lay, status, it, rp, rd, gap, x, y, z, t0)

    @staticmethod
    def _answer(lay, status, it, rp, rd, gap, x, y, z, t0) -> QPResult:
        word = _STATUS.get(status, "failed")
        lay.warm = word == "solved"
        if not lay.warm:
            return _Result(word, iterations=it, solve_time=time.perf_counter() - t0,
                           info=(status, it, rp, rd, gap))
        return _Result("solved", x=x, y=y, z=z, iterations=it,
                       solve_time=time.perf_counter() - t0, info=(status, it, rp, rd, gap))


def _refused(t0, what) -> QPResult:
    return QPResult("failed", solve_time=time.perf_counter() - t0,
                    info=f"riccati: not given the configured structure's stage-wise QP: {what}")
