"""Every installed QP backend: same D-TO optimum, same lowest feasible δ on the toy,
infeasibility certified in the backend's own words, an MPC loop without fallbacks, and a
name list that only offers names ``make_backend`` accepts."""

import numpy as np
import pytest
import scipy.sparse as sp

import superr
from superr.exceptions import UnknownNameError
from superr.experiments import toy
from superr.qp import available_backends, make_backend
from superr.qp.base import SymmetricPattern, full_symmetric

BACKENDS = available_backends()

#: backends that cannot certify infeasibility, and why (they must still not say "solved")
CANNOT_CERTIFY = {
    "qpsolvers:daqp": "qpsolvers' DAQP interface drops DAQP's exit flag (Solution.extras is "
                      "empty), so an infeasible QP is only 'not found'; `daqp` (our own "
                      "path) keeps the flag",
}
#: backends that solve only a structure's stage-wise QP (CSC matrices, hand-made or not: "failed")
NEEDS_STRUCTURE = {"riccati": "a Riccati recursion needs stages; `auto` hands such QPs to PIQP"}
GENERIC = [f"qpsolvers:{n}" for n in ("piqp", "clarabel", "proxqp", "daqp")
           if n in superr.qp.qpsolvers_names()]

#: the solver's own word for "primal infeasible", as each backend reports it in ``info``
INFEASIBLE_WORDS = ("infeasible", "EXIT_INFEASIBLE")


@pytest.fixture(scope="module")
def reference():
    problem, solver, sources, x0 = toy.build("piqp")
    det = solver.solve(x0)
    return det, x0, toy.lowest_feasible_delta(solver, x0, sources, det)


def test_available_backends_are_all_accepted():
    for name in BACKENDS + GENERIC:
        assert make_backend(name).solve is not None, name
    with pytest.raises(UnknownNameError) as err:
        make_backend("no-such-solver")
    offered = str(err.value).split("expected one of ")[1].split(", got")[0].split(", ")
    assert set(offered) >= set(BACKENDS)
    for name in offered:  # every name the error message offers is accepted
        make_backend(name)


def test_symmetric_pattern_keeps_explicit_zeros():
    """Sparse addition drops entries that are zero now; an in-place update needs them."""
    M = sp.random(12, 12, density=0.4, random_state=0)
    M = sp.triu(M + M.T + sp.eye(12)).tocsc()
    M.data[::2] = 0.0
    S = SymmetricPattern(M)
    F = S.matrix(M)
    assert abs(F - full_symmetric(M)).max() == 0.0
    assert F.nnz == 2 * M.nnz - 12 and full_symmetric(M).nnz < F.nnz


@pytest.mark.parametrize("qp", BACKENDS + GENERIC)
def test_same_d_to_optimum(qp, reference):
    det, x0, _ = reference
    plan = toy.build(qp)[1].solve(x0)
    assert plan.status == "solved", (qp, plan.qp.info if plan.qp else None)
    assert plan.cost == pytest.approx(det.cost, rel=1e-6)
    np.testing.assert_allclose(plan.us, det.us, atol=2e-4)
    np.testing.assert_allclose(plan.xs, det.xs, atol=1e-6)


def _infeasible_qp():
    """min ½|z|² s.t. z0 + z1 = 0, z0 ≥ 1, z0 ≤ 0 (rows 0 and 1 contradict)."""
    P = sp.csc_matrix(np.eye(2))
    A = sp.csc_matrix([[1.0, 1.0]])
    G = sp.csc_matrix([[-1.0, 0.0], [1.0, 0.0]])
    return P, np.zeros(2), A, np.zeros(1), G, np.array([-1.0, 0.0])


def _says_infeasible(info: str) -> bool:
    return any(w.lower() in info.lower() for w in INFEASIBLE_WORDS)


@pytest.mark.parametrize("qp", BACKENDS + GENERIC)
def test_small_infeasible_qp_is_certified(qp):
    res = make_backend(qp).solve(*_infeasible_qp())
    assert res.info, qp  # the backend's own words are kept
    if qp in NEEDS_STRUCTURE:
        assert res.status == "failed" and "stage-wise QP" in res.reason, NEEDS_STRUCTURE[qp]
        return
    if qp in CANNOT_CERTIFY:
        assert res.status == "failed" and "no status" in res.reason, CANNOT_CERTIFY[qp]
        return
    assert res.status == "infeasible", (qp, res.status, res.info)
    assert _says_infeasible(res.reason), res.reason


@pytest.mark.parametrize("qp", BACKENDS + GENERIC)
def test_toy_at_delta_003_is_infeasible_and_the_boundary_agrees(qp, reference):
    """The toy's lowest feasible δ (0.049) within 0.001 of piqp's, and δ 0.03 certified."""
    det, x0, lowest = reference
    _, solver, sources, _ = toy.build(qp)
    plan = solver.solve(x0, sources=sources, delta=0.03, xs=det.xs, us=det.us)
    if qp in CANNOT_CERTIFY:  # the QP only says "failed"; the plan may still tell (solver)
        assert plan.qp.status == "failed" and not plan.feasible, CANNOT_CERTIFY[qp]
    else:
        assert plan.status == "infeasible" and plan.qp.status == "infeasible", (
            qp, plan.status, plan.qp.info if plan.qp else None)
        assert _says_infeasible(plan.qp.reason), plan.qp.reason
    above = solver.solve(x0, sources=sources, delta=lowest + 1e-3, xs=det.xs, us=det.us)
    below = solver.solve(x0, sources=sources, delta=lowest - 1e-3, xs=det.xs, us=det.us)
    assert above.feasible, (qp, above.status, above.qp.info)
    # just below the boundary a first-order method may run out of iterations before its
    # certificate (osqp): not feasible is what the bisection needs
    assert not below.feasible, (qp, below.status, below.qp.info)


@pytest.mark.parametrize("qp", BACKENDS)
def test_toy_mpc_runs_without_fallback(qp):
    problem, _, sources, x0 = toy.build()
    mpc = superr.MPC(problem, sources, delta=0.1, qp=qp)
    ref = superr.MPC(toy.build()[0], sources, delta=0.1, qp="piqp")
    m = problem.model
    x = np.array(x0, dtype=float)
    for i in range(30):
        est = superr.Estimate(x=x)
        r, r_ref = mpc.step(est, t=i * m.dt), ref.step(est, t=i * m.dt)
        assert r.status != "shifted" and not r.fallback, (qp, i, r.status, r.qp_status)
        assert np.all(np.abs(r.u) <= toy.SETTINGS["u_max"] + 1e-9)
        np.testing.assert_allclose(r.u, r_ref.u, atol=5e-3, err_msg=f"{qp} step {i}")
        x = m.step(x, r.u)


def test_survey_says_why_a_backend_is_unsuitable(reference):
    """`superr backends` reports an unsuitable backend with its reason instead of hiding it."""
    from superr.bench import survey

    det, _, _ = reference
    ok = survey.survey("piqp", det.cost, repeats=1, steps=0)
    assert ok.suitable and ok.certifies and ok.toy_status == "solved", ok.reasons
    assert "yes" in survey.format_row(ok)
    if "osqp" in BACKENDS:
        bad = survey.survey("osqp", det.cost, repeats=1, steps=0)
        assert not bad.suitable
        assert "unsuitable for MPC: " in survey.format_row(bad)
        assert "shifted plan" in survey.format_row(bad)
