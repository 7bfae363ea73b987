"""The stage-wise QP (:mod:`superr.qp.stagewise`): the layout a structure declares is the one
its CSC rendering's pattern implies, and ``riccati`` reading the stage-wise QP straight into
its stage blocks answers as it does on the rendering, to the bit, and as PIQP does; DAQP's
condensed rendering of it is the one condensed from the CSC matrices, and DAQP on it finds
PIQP's optimum."""

import numpy as np
import pytest

from superr.experiments import racetrack as rt
from superr.experiments import toy
from superr.experiments.closed_loop import build_mpc
from superr.qp import QPStructure, available_backends, make_backend
from superr.qp.base import kkt_residuals
from superr.qp.condensed import CscCondensing, StageCondensing
from superr.qp.piqp import PiqpBackend
from superr.qp.stagewise import StageQP

SOFT = (False, "state", "all")


def _toy():
    return toy.build()[0]


def _racetrack():
    return build_mpc("SuperR-MPC", rt.walls(), N=6, dt=0.025, control_dt=0.01, delta=0.02,
                     Sp=5e-4 * np.eye(4), qp="piqp").solver.problem


def _linearisation(pb, seed):
    """The problem linearised at a perturbed straight-line trajectory, random back-offs."""
    rng = np.random.default_rng(seed)
    lin = pb.linearize(_trajectory(pb, rng), _inputs(pb, rng), pb.model.p_nominal)
    betas = [np.abs(0.02 * rng.standard_normal(cv.g.shape)) for cv in lin.cons]
    return lin, 0.01 * rng.standard_normal(pb.model.ndx), betas


def _trajectory(pb, rng):
    if pb.model.nx == 2:  # the toy
        return np.linspace([0.0, 0.1], [1.0, 0.12], pb.N + 1) + 0.01 * rng.standard_normal(
            (pb.N + 1, 2))
    from superr.experiments.closed_loop import hover_state

    return np.array([hover_state([0.1 * k, 0.05 * k, 1.0]) for k in range(pb.N + 1)])


def _inputs(pb, rng):
    if pb.model.nx == 2:
        return rng.uniform(-2, 2, (pb.N, pb.model.nu))
    return 4035.0 + rng.uniform(-200, 200, (pb.N, pb.model.nu))


def _stage_form(lay, stages, n_eq):
    """The dense ``(P, q, A, b, G, h)`` the stage blocks hold, in the QP vector's order."""
    N1, nx, nw, rmax = stages.N1, stages.nx, stages.nw, stages.rmax
    col = stages.col
    k_of, j_of = col // nw, col % nw
    nz, m = col.size, stages.row.size
    same = k_of[:, None] == k_of[None, :]
    P = np.where(same, lay.H[k_of[:, None], j_of[:, None], j_of[None, :]], 0.0)
    q = lay.g.reshape(-1)[col]
    A, b = np.zeros((n_eq, nz)), np.zeros(n_eq)
    first = np.r_[0, np.cumsum(stages.width)[:-1]]
    for k in range(N1):
        A[k * nx:(k + 1) * nx, first[k]:first[k] + nx] = np.eye(nx)
        if k:
            A[k * nx:(k + 1) * nx, first[k - 1]:first[k - 1] + stages.nab] = \
                -lay.AB[k - 1][:, :stages.nab]
            b[k * nx:(k + 1) * nx] = lay.c[k - 1]
    o = lay.fm[4, 0]
    b[:nx] = lay.F[o:o + nx]
    G, h = np.zeros((m, nz)), np.zeros(m)
    for i, f in enumerate(stages.row):
        k, r = divmod(int(f), rmax)
        n = lay.Dn[k, r]
        G[i, first[k] + lay.Dc[k, r, :n]] = lay.Dv[k, r, :n]
        h[i] = lay.d[k, r]
    return P, q, A, b, G, h


@pytest.mark.parametrize("soft", SOFT)
@pytest.mark.parametrize("make", [_toy, _racetrack], ids=["toy", "racetrack"])
def test_the_stage_blocks_hold_the_csc_rendering(make, soft):
    """What ``riccati`` copies into its stage blocks from a stage-wise QP, read back in the
    QP vector's order, is its CSC rendering entry by entry (to the bit): the declared
    layout puts every row, column and value where the rendering has it."""
    pb = make()
    st = QPStructure(pb, soft=soft)
    lin, dx0, betas = _linearisation(pb, 4)
    r = make_backend("riccati")
    r.configure(st)
    qp = r.stage(st, lin, dx0, betas)
    assert qp is not None
    mine = _stage_form(r._stages, st.stages, st.neq)
    P, q, A, b, G, h = (m.copy() for m in qp.matrices())
    P = P.toarray()
    want = (P + P.T - np.diag(P.diagonal()), q, A.toarray(), b, G.toarray(), h)
    for name, x, y in zip("PqAbGh", mine, want, strict=True):
        assert np.array_equal(x, y), name


def test_row_kinds_are_declared():
    """Hard rows without slacks; ``soft="state"`` slacks the state rows; ``soft="all"`` caps
    the input rows' slacks by their back-off."""
    pb = _toy()
    uses_input = [c.uses_input for c in pb.constraints]
    assert any(uses_input) and not all(uses_input)
    for soft, state, inputs in ((False, "hard", "hard"), ("state", "soft", "hard"),
                                ("all", "soft", "capped")):
        st = QPStructure(pb, soft=soft)
        for c, rows in zip(st.stages.cons, st.con_rows, strict=True):
            assert c.kind == (inputs if c.uses_input else state)
            assert c.rows.shape == rows.shape
            assert (c.floor.size > 0) == (c.kind != "hard") and (c.cap.size > 0) == (
                c.kind == "capped")


@pytest.mark.parametrize("soft", SOFT)
def test_toy_stage_qp_solves_as_piqp_on_its_rendering(soft):
    """The toy's QPs (partial state supports, rows at the last knot) at a perturbed
    trajectory: riccati on the stage-wise QP, PIQP on its rendering, the same verdict and
    optimum."""
    pb = _toy()
    lin, dx0, betas = _linearisation(pb, 3)
    st = QPStructure(pb, soft=soft)
    r, p = make_backend("riccati"), PiqpBackend()
    for be in (r, p):
        be.configure(st)
    qp = r.stage(st, lin, dx0, betas)
    assert qp is not None and qp.layout is st.stages
    ra = r.solve_staged(qp)
    P, q = qp.matrices()[:2]
    rp = p.solve(*qp.matrices())
    assert rp.status in ("solved", "infeasible")
    assert ra.status == rp.status, (ra.info, rp.info)
    if rp.ok:  # (an ℓ1 slack's optimum need not be unique: the objectives agree)
        fa, fp = _objective(P, q, ra.x), _objective(P, q, rp.x)
        assert abs(fa - fp) <= 1e-7 * (1.0 + abs(fp))


def _objective(P, q, x):
    return float(0.5 * x @ (P @ x + P.T @ x - P.diagonal() * x) + q @ x)


@pytest.mark.parametrize("soft", SOFT)
@pytest.mark.parametrize("make", [_toy, _racetrack], ids=["toy", "racetrack"])
def test_the_condensed_rendering_is_the_csc_condensing(make, soft):
    """DAQP's condensed QP rendered from the stage-wise QP (the dynamics recursion) is the
    one condensed from its CSC rendering (``A_x⁻¹ A_f``), to rounding, and both give back
    the same QP vector and dynamics multipliers from a condensed point."""
    pb = make()
    st = QPStructure(pb, soft=soft)
    lin, dx0, betas = _linearisation(pb, 4)
    qp = StageQP(st, lin, dx0, betas)
    mine, csc = StageCondensing.of(qp), CscCondensing(st, *qp.matrices())
    assert mine.C.shape == (st.nineq, st.nz - (pb.N + 1) * st.ndx)
    for name in "HfCh":
        a, b = getattr(mine, name), getattr(csc, name)
        assert np.abs(a - b).max() <= 1e-12 * (1.0 + np.abs(b).max()), name
    rng = np.random.default_rng(0)
    v, lam = rng.standard_normal(mine.free.size), np.abs(rng.standard_normal(st.nineq))
    for a, b in zip(mine.recover(v, lam), csc.recover(v, lam), strict=True):
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-12 * (1.0 + np.abs(b).max()))


@pytest.mark.skipif("daqp" not in available_backends(), reason="daqp is not installed")
@pytest.mark.parametrize("soft", SOFT)
@pytest.mark.parametrize("make", [_toy, _racetrack], ids=["toy", "racetrack"])
def test_daqp_on_the_stage_qp_solves_as_piqp(make, soft):
    """DAQP reading the stage-wise QP (condensed at the build, no CSC rendering made) finds
    PIQP's optimum on the rendering, with multipliers that make the full QP's KKT residuals
    small."""
    pb = make()
    st = QPStructure(pb, soft=soft)
    lin, dx0, betas = _linearisation(pb, 3)
    d, p = make_backend("daqp"), PiqpBackend()
    for be in (d, p):
        be.configure(st)
    qp = d.stage(st, lin, dx0, betas)
    assert qp is not None and st.rendered is None  # no CSC made for DAQP
    rd = d.solve_staged(qp)
    mats = qp.matrices()
    rp = p.solve(*mats)
    assert rd.status == rp.status, (rd.info, rp.info)
    if rp.ok:
        fd, fp = _objective(*mats[:2], rd.x), _objective(*mats[:2], rp.x)
        assert abs(fd - fp) <= 1e-7 * (1.0 + abs(fp)), (fd, fp)
        assert max(kkt_residuals(*mats, rd.x, rd.y, rd.z)) <= 1e-6, rd.info
