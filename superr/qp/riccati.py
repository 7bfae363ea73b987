"""``riccati``: superr's own structured interior point (``auto``, the default backend, runs
it first: :mod:`superr.qp.auto`).

The multiple-shooting QP of :class:`~superr.qp.QPStructure` is banded by knot: knot ``k``
owns ``[δx_k, δu_k, its slacks]``, the dynamics rows couple knot ``k`` to ``k + 1`` only and
each inequality row lies in one knot. :class:`RiccatiBackend` reads the CSC matrices into
per-stage dense blocks (through index maps made once from their fixed patterns) and solves
with the Riccati-structured predictor-corrector of :mod:`superr.kernels.ipm` — the approach
of HPIPM, compiled with numba: linear in ``N``, no sparse factorisation, no allocation per
solve. Given the last answer as ``warm`` (the solver passes it from the second QP of a solve
and between MPC steps), it starts from its own last multipliers, centred.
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


def _plain(*arrays) -> bool:
    """Float64 vectors in C order (what the compiled scatter reads as it is)."""
    for a in arrays:
        if not (type(a) is np.ndarray and a.dtype == np.float64 and a.ndim == 1
                and a.flags.c_contiguous):
            return False
    return True


def _same(kept, now) -> bool:
    """The matrices and vectors of this solve are the objects checked before, and the
    matrices still hold the data and pattern arrays they held then."""
    P, A, G = now[0], now[1], now[2]
    return (kept[0] is P and kept[1] is A and kept[2] is G and kept[3] is now[3]
            and kept[4] is now[4] and kept[5] is now[5] and kept[6] is P.data
            and kept[7] is A.data and kept[8] is G.data and kept[9] is P.indptr
            and kept[10] is P.indices and kept[11] is A.indptr and kept[12] is A.indices
            and kept[13] is G.indptr and kept[14] is G.indices)


class _Result(QPResult):
    """A riccati answer: its words are written when first read (formatting them took
    longer than the rest of the answer), and :attr:`ok` scans ``x`` once (the solver, the
    gains and the MPC each ask)."""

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
        ok = self.__dict__.get("_ok")
        if ok is None:
            ok = self.__dict__["_ok"] = QPResult.ok.fget(self)
        return ok


class _Layout:
    """Stage blocks of one QP pattern: where each CSC entry goes, and the work arrays."""

    def __init__(self, st, P, A, G, eliminate=True):
        self._patterns = [(M.indptr, M.indices) for M in (P, A, G)]
        self.inputs = None  # the objects of the last checked solve (RiccatiBackend.solve)
        self.staged = None  # the StageQP the stage blocks hold, until it is solved
        N1, nx, nz = st.N + 1, st.ndx, st.nz
        starts = np.r_[st.ix, nz]
        stage = np.repeat(np.arange(N1), np.diff(starts))
        local = np.arange(nz) - starts[stage]
        self.nx, self.N1 = nx, N1
        self.nw = nw = nx + int(max(np.diff(starts).max() - nx, 0))
        self.fx = stage * nw + local  # flat (stage, local) of every QP column
        self._hessian(P, stage, local)
        self._dynamics(A, st, stage, local)
        self._rows(G, stage, local)
        self._eliminate(P, stage, local, eliminate)
        self._work()

    @classmethod
    def declared(cls, stages, eliminate=True):
        """The stage arrays of a :class:`~superr.qp.stagewise.StageLayout`, from what its
        structure declared (no pattern read): a :class:`~superr.qp.stagewise.StageQP` is
        copied in by :func:`superr.kernels.ipm.load_stages` / ``load_rows``; the CSC load's
        maps are empty (this layout solves stage-wise QPs only)."""
        self = cls.__new__(cls)
        self._patterns, self.inputs, self.staged = None, None, None
        N1, nx, nw, nab = stages.N1, stages.nx, stages.nw, stages.nab
        self.nx, self.N1, self.nw, self.nab, self.rmax = nx, N1, nw, nab, stages.rmax
        self.fx, self.d_dst = stages.col, stages.row
        self.H = np.zeros((N1, nw, nw))
        for s, size in enumerate(stages.width):  # padded variables: unit Hessian
            for j in range(int(size), nw):
                self.H[s, j, j] = 1.0
        self.g = np.zeros((N1, nw))
        self.AB = np.zeros((max(N1 - 1, 1), nx, nw))
        self.c = np.zeros((max(N1 - 1, 1), nx))
        self.nr, self.Dn, self.Dc = stages.nr, stages.Dn.copy(), stages.Dc.copy()
        self.Dv = np.zeros(self.Dc.shape)
        self.d = np.zeros((N1, stages.rmax))
        none = np.zeros(0, dtype=np.int64)
        self.h_ij = self.h_ji = self.a_dst = self.a_src = self.a_id = self.g_dst = none
        self._eliminate_by(stages.coupled, eliminate)
        self._work()
        return self

    def _hessian(self, P, stage, local):
        N1, nw = self.N1, self.nw
        cols = np.repeat(np.arange(P.shape[1]), np.diff(P.indptr))
        rows = P.indices
        if np.any(stage[rows] != stage[cols]):
            raise ValueError("the Hessian couples two knots")
        k = stage[cols]
        self.h_ij = (k * nw + local[rows]) * nw + local[cols]
        self.h_ji = (k * nw + local[cols]) * nw + local[rows]
        self.H = np.zeros((N1, nw, nw))
        size = np.bincount(stage, minlength=N1)
        for s in range(N1):  # padded variables: unit Hessian, nothing else
            for j in range(size[s], nw):
                self.H[s, j, j] = 1.0
        self.g = np.zeros((N1, nw))

    def _dynamics(self, A, st, stage, local):
        N1, nx, nw = self.N1, self.nx, self.nw
        if A.shape[0] != N1 * nx:
            raise ValueError("not one block of dynamics rows per knot")
        cols = np.repeat(np.arange(A.shape[1]), np.diff(A.indptr))
        rows = A.indices
        blk, ri = rows // nx, rows % nx
        ident = (stage[cols] == blk) & (local[cols] == ri)
        prev = stage[cols] == blk - 1
        if not np.all(ident | prev) or int(ident.sum()) != N1 * nx:
            raise ValueError("dynamics rows are not [I, -A, -B] by knot")
        self.a_id = np.flatnonzero(ident)
        self.a_src = np.flatnonzero(prev)
        k = blk[prev] - 1
        self.a_dst = (k * nx + ri[prev]) * nw + local[cols[prev]]
        # columns [A B] may fill: the inputs at least, more if the dynamics reach further
        used = int(local[cols[prev]].max()) + 1 if prev.any() else nx
        self.nab = max(used, min(nx + st.nu, nw))
        self.AB = np.zeros((max(N1 - 1, 1), nx, nw))
        self.c = np.zeros((max(N1 - 1, 1), nx))

    def _rows(self, G, stage, local):
        N1 = self.N1
        m = G.shape[0]
        cols = np.repeat(np.arange(G.shape[1]), np.diff(G.indptr))
        rows = G.indices
        rstage = np.zeros(m, dtype=np.int64)
        rstage[rows] = stage[cols]
        if np.any(rstage[rows] != stage[cols]):
            raise ValueError("an inequality row spans two knots")
        order = np.argsort(rstage, kind="stable")
        self.nr = np.bincount(rstage, minlength=N1).astype(np.int64)
        first = np.r_[0, np.cumsum(self.nr)[:-1]]
        lrow = np.empty(m, dtype=np.int64)
        lrow[order] = np.arange(m) - first[rstage[order]]
        rmax = max(int(self.nr.max()) if m else 0, 1)
        cnt = np.bincount(rows, minlength=m) if m else np.zeros(0, dtype=np.int64)
        cmax = max(int(cnt.max()) if m else 0, 1)
        # entries in CSC order: the a-th entry of each row (column order)
        by_row = np.lexsort((cols, rows))
        pos = np.empty(rows.size, dtype=np.int64)
        pos[by_row] = np.arange(rows.size) - np.r_[0, np.cumsum(cnt)[:-1]][rows[by_row]]
        self.Dn = np.zeros((N1, rmax), dtype=np.int64)
        self.Dn[rstage, lrow] = cnt
        self.Dc = np.zeros((N1, rmax, cmax), dtype=np.int64)
        self.d_dst = (rstage * rmax + lrow)
        self.g_dst = (rstage[rows] * rmax + lrow[rows]) * cmax + pos
        self.Dc.reshape(-1)[self.g_dst] = local[cols]
        self.Dv = np.zeros((N1, rmax, cmax))
        self.d = np.zeros((N1, rmax))
        self.rmax = rmax

    def _eliminable(self, j, P_off, in_rows) -> bool:
        """Column ``j`` (local, every stage) can be eliminated per row: no Hessian coupling,
        not in the dynamics, in at most one row with other entries, the rest bounds."""
        return j >= self.nab and not P_off[:, j].any() and in_rows[:, j].all()

    def _eliminate(self, P, stage, local, eliminate):
        """:meth:`_eliminate_by` on the Hessian's off-diagonal pattern."""
        cols = np.repeat(np.arange(P.shape[1]), np.diff(P.indptr))
        off = P.indices != cols
        P_off = np.zeros((self.N1, self.nw), dtype=bool)
        P_off[stage[cols[off]], local[cols[off]]] = True
        P_off[stage[cols[off]], local[P.indices[off]]] = True
        self._eliminate_by(P_off, eliminate)

    def _eliminate_by(self, P_off, eliminate):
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
        self.dims = (nx, self.nab, nwr)
        self.ny = N1 * nx  # equality multipliers
        self.warm = False
        shapes = {"x0": (nx,), "w": (N1, nw), "pi": (N1, nx), "lam": (N1, rmax),
                  "t": (N1, rmax), "Pm": (N1, nx, nx), "K": (N1, nv, nx), "L": (N1, nv, nv),
                  "Li": (N1, nv), "M": (nw, nw), "PAB": (nx, nw), "dl": (N1, ne),
                  "sige": (N1, rmax), "pv": (N1, nx), "kff": (N1, nv), "dw": (N1, nw),
                  "dpi": (N1, nx), "tmp": (nw,), "rw": (N1, nw), "rd": (N1, nx),
                  "ri": (N1, rmax), "rc": (N1, rmax), "sig": (N1, rmax), "g_hat": (N1, nw),
                  "dlam": (N1, rmax), "dt": (N1, rmax), "cs": (N1, nw), "rs": (N1, rmax),
                  "lam0": (N1, rmax)}
        self._pack({**{k: getattr(self, k) for k in ("H", "g", "AB", "c", "Dv", "d")},
                    **{k: np.zeros(sh) for k, sh in shapes.items()}})

    def _pack(self, floats):
        """Every array into two buffers (floats, integers) in the order of
        :data:`superr.kernels.ipm.FLOATS` / ``INTS``, the stage and map attributes re-pointed
        at views of them: a solve passes four arrays and two tables (``solve_packed``)
        instead of some sixty arrays, whose dispatch alone cost more than the QP's own
        scatter."""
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
            size += a.size
        buf = np.zeros(max(size, 1), dtype=dtype)
        views = {}
        for i, (k, _) in enumerate(order):
            a = np.asarray(arrays[k])
            v = buf[table[i, 0]:table[i, 0] + a.size].reshape(a.shape)
            v[...] = a
            views[k] = v
        return buf, table, views

    def same_pattern(self, P, A, G) -> bool:
        """The matrices have the patterns the maps were made from (the structure's own
        matrices are the same arrays every solve: an identity check; others are compared)."""
        for M, (ptr, ind) in zip((P, A, G), self._patterns, strict=True):
            if M.indptr is ptr and M.indices is ind:
                continue
            if not (np.array_equal(M.indptr, ptr) and np.array_equal(M.indices, ind)):
                return False
        return True


_DUMMY3 = np.zeros((0, 0, 0))
_DUMMY1 = np.zeros(0)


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
        self._layout = None  # the CSC matrices' stage arrays (read off their pattern)
        self._stages = None  # the stage-wise QP's (declared by the structure)

    def configure(self, structure):
        """Keep the structure (its stage layout is read at the first :meth:`stage`)."""
        self._structure = structure
        self._layout = self._stages = None

    def reset(self):
        """Forget the stage arrays (made again at the next solve)."""
        self._layout = self._stages = None

    def _layout_for(self, P, A, G):
        st = self._structure
        if st is None or P.shape[0] != st.nz:
            return None
        lay = self._layout
        if lay is None or not lay.same_pattern(P, A, G):
            try:
                lay = self._layout = _Layout(st, P, A, G, bool(self.options["eliminate"]))
            except ValueError:
                return None
        return lay

    def solve(self, P, q, A, b, G, h, warm=None) -> QPResult:
        """Solve the structure's QP; any other QP is answered ``failed`` (say why). Given a
        ``warm`` result (any: the multipliers are this backend's own, kept from its last
        solve), the interior point starts from them."""
        t0 = time.perf_counter()
        lay = self._layout
        if lay is None or lay.inputs is None or not _same(lay.inputs, (P, A, G, q, b, h)):
            lay = self._layout_for(P, A, G)
            if lay is None or not _plain(q, b, h, P.data, A.data, G.data):
                return self._not_structured(t0)
            # these objects are checked: the next solve that passes them again skips both
            # checks (an array's pattern arrays, dtype and order cannot change in place)
            lay.inputs = (P, A, G, q, b, h, P.data, A.data, G.data, P.indptr, P.indices,
                          A.indptr, A.indices, G.indptr, G.indices)
        lay.staged = None  # the load below overwrites the blocks
        o = self._opts
        # warm only when the caller passes the last solve's answer (the solver does from the
        # second QP of a solve and between MPC steps): a new solve starts cold, so it does not
        # depend on what this backend solved before
        theta = o[0] if lay.warm and warm is not None else 0.0
        x, y, z = np.empty(lay.fx.size), np.empty(lay.ny), np.empty(lay.d_dst.size)
        status, it, rp, rd, gap = self._ipm.solve_packed(
            lay.F, lay.fm, lay.Z, lay.im, lay.dims, P.data, q, A.data, b, G.data, h, theta,
            o[1], o[2], o[3], x, y, z)
        if status < 0:  # the dynamics' identity entries are not identities
            return self._not_structured(t0)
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

    def stage(self, structure, lin, dx0, backoffs):
        """The :class:`~superr.qp.stagewise.StageQP` of ``structure`` (the configured one)
        at ``lin``, copied straight into the interior point's stage blocks
        (:func:`superr.kernels.ipm.load_stages`, ``load_rows``: the values the CSC
        rendering would carry, unchanged), or None when its blocks are not plain float64
        arrays in C order of the layout's shapes (then the CSC path runs)."""
        if structure is not self._structure:
            return None
        qp = StageQP(structure, lin, dx0, backoffs, self)
        if not qp.plain():
            return None
        lay = self._stages
        if lay is None:
            lay = self._stages = _Layout.declared(structure.stages,
                                                  bool(self.options["eliminate"]))
        sl, ipm, F, fm = structure.stages, self._ipm, lay.F, lay.fm
        ipm.load_stages(F, fm, lin.Hxx, lin.Huu, lin.Fx, lin.Fu, lin.gx, lin.gu, dx0,
                        lin.gaps, sl.slack_at, sl.penalty, SLACK_HESSIAN)
        for c, cv, beta in zip(sl.cons, lin.cons, backoffs, strict=True):
            ipm.load_rows(F, fm, c.knots, c.rows, c.support,
                          cv.Gx if c.support.size else _DUMMY3,
                          cv.Gu if c.uses_input else _DUMMY3, cv.g, beta, c.floor, c.cap)
        lay.staged = qp  # what the stage blocks now hold
        return qp

    def solve_staged(self, staged, warm=None) -> QPResult:
        """Solve a QP :meth:`stage` wrote (another's: through its matrices)."""
        lay = self._stages
        if staged.backend is not self or lay is None or lay.staged is not staged:
            return self.solve(*staged.matrices(), warm=warm)
        t0 = time.perf_counter()
        lay.staged = None  # the solve scales the blocks in place: once only
        o = self._opts
        theta = o[0] if lay.warm and warm is not None else 0.0
        x, y, z = np.empty(lay.fx.size), np.empty(lay.ny), np.empty(lay.d_dst.size)
        e = _DUMMY1
        status, it, rp, rd, gap = self._ipm.solve_packed(
            lay.F, lay.fm, lay.Z, lay.im, lay.dims, e, e, e, e, e, e, theta, o[1], o[2], o[3],
            x, y, z, True)
        return self._answer(lay, status, it, rp, rd, gap, x, y, z, t0)

    @staticmethod
    def _not_structured(t0) -> QPResult:
        return QPResult("failed", solve_time=time.perf_counter() - t0,
                        info="riccati: the QP is not the knot-banded QP of a QPStructure")
