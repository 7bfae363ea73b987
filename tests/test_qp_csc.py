"""The CSC rendering (:mod:`superr.qp.csc`) of the stage-wise QP: entry by entry, and entry
for entry of its sparsity pattern, the QP written straight from the stage blocks on the rows
and columns the structure declared; built only when a backend asks for matrices."""

import numpy as np
import pytest
import scipy.sparse as sp

import superr
from superr import kernels
from superr.experiments import racetrack as rt
from superr.experiments import toy
from superr.experiments.closed_loop import build_mpc, hover_state
from superr.qp import QPStructure, make_backend
from superr.qp.hard import _problem, hard_qp
from superr.qp.stagewise import SLACK_HESSIAN, StageQP

KERNELS = ["numpy"] + (["numba"] if kernels.numba_available() else [])


def _toy_qp(soft, seed):
    pb = toy.build()[0]
    rng = np.random.default_rng(seed)
    xs = np.linspace([0.0, 0.1], [1.0, 0.12], pb.N + 1) + 0.01 * rng.standard_normal(
        (pb.N + 1, 2))
    return _qp(pb, soft, rng, xs, rng.uniform(-2, 2, (pb.N, pb.model.nu)))


def _racetrack_qp(soft, seed):
    pb = build_mpc("SuperR-MPC", rt.walls(), N=5, dt=0.025, control_dt=0.01, delta=0.02,
                   Sp=5e-4 * np.eye(4), qp="piqp").solver.problem
    rng = np.random.default_rng(seed)
    xs = np.array([hover_state([0.1 * k, 0.05 * k, 1.0]) for k in range(pb.N + 1)])
    return _qp(pb, soft, rng, xs, 4035.0 + rng.uniform(-200, 200, (pb.N, pb.model.nu)))


def _qp(pb, soft, rng, xs, us):
    lin = pb.linearize(xs, us, pb.model.p_nominal)
    betas = [np.abs(0.02 * rng.standard_normal(cv.g.shape)) for cv in lin.cons]
    st = QPStructure(pb, soft=soft, penalty=321.0)
    return StageQP(st, lin, 0.01 * rng.standard_normal(pb.model.ndx), betas)


def _boxed_qp(soft, seed):
    """A random QP of :mod:`superr.qp.hard` (input boxes on no state, state rows without
    inputs, ``Gu`` None) on a structure of its problem with ``soft``."""
    qp = hard_qp(np.random.default_rng(seed), "mixed")[1]
    old, mx = qp.structure, qp.lin.cons[1].g.shape[1]
    st = QPStructure(_problem(old.N, old.ndx, old.nu, mx), soft=soft, penalty=321.0)
    return StageQP(st, qp.lin, qp.dx0, [np.abs(b) + 0.01 for b in qp.backoffs])


CASES = [(_racetrack_qp, "all"), (_racetrack_qp, False), (_toy_qp, False), (_toy_qp, "state"),
         (_toy_qp, "all"), (_boxed_qp, "all"), (_boxed_qp, False)]


def _stage_rows(st):
    """The QP row of every (stage, stage row): the rendering's row numbering is the stages'."""
    lay = st.stages
    where = {int(f): i for i, f in enumerate(lay.row)}
    return lambda k, r: where[int(k) * lay.rmax + int(r)]


def _dense(qp, reg):
    """``(P, q, A, b, G, h)`` and the patterns of ``P`` (upper), ``A``, ``G``, dense, from the
    stage blocks and the declared rows (each row placed by its stage row)."""
    st, lay = qp.structure, qp.structure.stages
    (Hxx, Huu, Fx, Fu, gx, gu, dx0, gaps), cons = qp.blocks()
    N, nx, nu, nz = st.N, st.ndx, st.nu, st.nz
    X = [st.ix[k] + np.arange(nx) for k in range(N + 1)]
    U = [st.iu[k] + np.arange(nu) for k in range(N)]
    P, A, G = np.zeros((nz, nz)), np.zeros((st.neq, nz)), np.zeros((st.nineq, nz))
    mP, mA, mG = (np.zeros(M.shape, dtype=bool) for M in (P, A, G))
    q, h = np.zeros(nz), np.zeros(st.nineq)
    for k in range(N + 1):  # every entry of a block is in the pattern, zero or not
        P[np.ix_(X[k], X[k])], q[X[k]] = Hxx[k] + reg * np.eye(nx), gx[k]
        mP[np.ix_(X[k], X[k])] = True
        R = k * nx + np.arange(nx)
        A[R, X[k]] = mA[R, X[k]] = 1.0
        if k < N:
            P[np.ix_(U[k], U[k])], q[U[k]] = Huu[k], gu[k]
            mP[np.ix_(U[k], U[k])] = True
        if k:
            A[np.ix_(R, X[k - 1])], A[np.ix_(R, U[k - 1])] = -Fx[k - 1], -Fu[k - 1]
            mA[np.ix_(R, np.r_[X[k - 1], U[k - 1]])] = True
    sc = st.slack_cols
    P[sc, sc], mP[sc, sc], q[sc] = SLACK_HESSIAN, True, 321.0
    row_of = _stage_rows(st)
    for ci, (c, (Gx, Gu, g, beta)) in enumerate(zip(lay.cons, cons, strict=True)):
        slacks = st.con_slacks[ci]
        for a, k in enumerate(c.knots):
            for r in range(c.rows.shape[1]):
                i = row_of(k, c.rows[a, r])
                assert i == st.con_rows[ci][a, r]
                h[i] = -g[a, r] - beta[a, r]
                if c.support.size:
                    G[i, st.ix[k] + c.support] = Gx[a, r, c.support]
                    mG[i, st.ix[k] + c.support] = True
                if c.uses_input:
                    G[i, U[k]], mG[i, U[k]] = Gu[a, r], True
                if slacks is not None:
                    s = slacks[a, r]
                    G[i, s] = G[row_of(k, c.floor[a, r]), s] = -1.0
                    mG[i, s] = mG[row_of(k, c.floor[a, r]), s] = True
                if c.cap.size:
                    G[row_of(k, c.cap[a, r]), s], h[row_of(k, c.cap[a, r])] = 1.0, beta[a, r]
                    mG[row_of(k, c.cap[a, r]), s] = True
    return (np.triu(P), q, A, np.r_[dx0, gaps.ravel()], G, h), (np.triu(mP), mA, mG)


def _csc_as_dense(M):
    """``(values, pattern)`` of a CSC matrix, checked canonical (sorted, no duplicates) with
    32-bit indices: a pattern then fixes ``indices`` and ``indptr``."""
    assert M.format == "csc" and M.has_canonical_format
    assert M.indices.dtype == np.int32 and M.indptr.dtype == np.int32
    ones = sp.csc_matrix((np.ones(M.nnz), M.indices, M.indptr), shape=M.shape)
    return M.toarray(), ones.toarray() == 1.0


@pytest.mark.parametrize("kern", KERNELS)
@pytest.mark.parametrize(("make", "soft"), CASES,
                         ids=[f"{m.__name__[1:-3]}-{s}" for m, s in CASES])
def test_the_rendering_is_the_stage_qp(make, soft, kern):
    """What a CSC backend receives, values and pattern, is the QP written from the stage
    blocks on the declared rows, to the bit, on the NumPy path and the compiled one (with and
    without the Hessian's regularisation), and again at a second fill."""
    for seed, reg in ((1, 0.0), (2, 1e-6)):
        qp = make(soft, seed)
        if seed == 1:
            assert qp.structure._csc is None  # (declared, nothing rendered yet)
        want, pattern = _dense(qp, reg)
        with kernels.use_kernels(kern):
            got = qp.structure.fill(qp.lin, qp.dx0, qp.backoffs, reg=reg)
            got = qp.structure.fill(qp.lin, qp.dx0, qp.backoffs, reg=reg)
        mats = iter(pattern)
        for name, x, y in zip("PqAbGh", got, want, strict=True):
            if name in "PAG":
                x, mask = _csc_as_dense(x)
                assert np.array_equal(mask, next(mats)), f"pattern of {name}"
            assert x.shape == y.shape and np.array_equal(x, y), name


def test_the_rendering_is_made_on_first_use_only():
    """A structure whose QPs go stage-wise (``riccati``) never builds CSC matrices; the first
    ``StageQP.matrices()`` builds the rendering once, and a later QP reuses it."""
    pb = toy.build()[0]
    solver = superr.Solver(pb, qp="riccati")
    plan = solver.solve(np.array([0.0, 0.1]))
    assert plan.qp.status == "solved"
    assert solver.structure._csc is None and solver.structure.rendered is None
    qp = _toy_qp("all", 3)
    st = qp.structure
    r = make_backend("riccati")
    r.configure(st)
    r.solve_staged(qp)
    assert st._csc is None
    mats = qp.matrices()
    csc = st.csc
    assert csc is not None and st.rendered is qp and qp.matrices() is mats
    again = StageQP(st, qp.lin, qp.dx0, [b * 2 for b in qp.backoffs])
    assert again.matrices()[0] is mats[0] and st.csc is csc and st.rendered is again
