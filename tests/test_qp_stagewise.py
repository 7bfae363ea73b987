"""The stage-wise QP (:mod:`superr.qp.stagewise`): the layout a structure declares is the one
its CSC rendering's pattern implies, and ``riccati`` reading the stage-wise QP straight into
its stage blocks answers as it does on the rendering, to the bit, and as PIQP does."""

import numpy as np
import pytest

from superr.experiments import racetrack as rt
from superr.experiments import toy
from superr.experiments.closed_loop import build_mpc
from superr.qp import QPStructure, make_backend
from superr.qp.piqp import PiqpBackend
from superr.qp.riccati import _Layout

SOFT = (False, "state", "all")


def _toy():
    return toy.build()[0]


def _racetrack():
    return build_mpc("SuperR-MPC", rt.walls(), N=6, dt=0.025, control_dt=0.01, delta=0.02,
                     Sp=5e-4 * np.eye(4), qp="piqp").solver.problem


@pytest.mark.parametrize("soft", SOFT)
@pytest.mark.parametrize("make", [_toy, _racetrack], ids=["toy", "racetrack"])
def test_declared_layout_is_the_patterns(make, soft):
    """Every stage array the declaration gives (columns, rows, entries, the eliminated
    columns' rows) is the one read off the CSC matrices' pattern."""
    st = QPStructure(make(), soft=soft)
    read = _Layout(st, st.P.matrix, st.A.matrix, st.G.matrix)
    declared = _Layout.declared(st.stages)
    for key in ("fx", "d_dst", "nr", "Dn", "Dc", "rtype", "rel", "crow", "brow", "H", "dims",
                "nw", "rmax"):
        assert np.array_equal(getattr(read, key), getattr(declared, key)), key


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
def test_toy_stage_qp_solves_as_its_rendering(soft):
    """The toy's QPs (partial state supports, rows at the last knot) at a perturbed
    trajectory: the stage-wise load and the CSC load give the same answer to the bit, and
    PIQP's optimum."""
    pb = _toy()
    rng = np.random.default_rng(3)
    xs = np.linspace([0.0, 0.1], [1.0, 0.12], pb.N + 1) + 0.01 * rng.standard_normal(
        (pb.N + 1, 2))
    us = rng.uniform(-2, 2, (pb.N, pb.model.nu))
    lin = pb.linearize(xs, us, pb.model.p_nominal)
    betas = [np.abs(0.02 * rng.standard_normal(cv.g.shape)) for cv in lin.cons]
    dx0 = np.array([0.0, -0.01])
    st = QPStructure(pb, soft=soft)
    a, b, p = make_backend("riccati"), make_backend("riccati"), PiqpBackend()
    for be in (a, b, p):
        be.configure(st)
    qp = a.stage(st, lin, dx0, betas)
    assert qp is not None and qp.layout is st.stages
    ra, rb = a.solve_staged(qp), b.solve(*st.fill(lin, dx0, betas))
    assert ra.status == rb.status and ra.iterations == rb.iterations
    if ra.ok:
        assert np.array_equal(ra.x, rb.x) and np.array_equal(ra.z, rb.z)
    P, q = qp.matrices()[:2]
    rp = p.solve(*qp.matrices())
    assert ra.status == ("infeasible" if rp.status == "infeasible" else "solved")
    if rp.ok:  # (an ℓ1 slack's optimum need not be unique: the objectives agree)
        fa, fp = _objective(P, q, ra.x), _objective(P, q, rp.x)
        assert abs(fa - fp) <= 1e-7 * (1.0 + abs(fp))


def _objective(P, q, x):
    return float(0.5 * x @ (P @ x + P.T @ x - P.diagonal() * x) + q @ x)
