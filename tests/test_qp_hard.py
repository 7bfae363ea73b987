"""``riccati`` and ``auto`` on synthetic hard QPs (:mod:`superr.qp.hard`): ill-conditioned,
badly scaled, pinned inputs (``lb = ub``), unstable dynamics. Fixed seeds; the counts are
judged against PIQP and Clarabel on the same QPs (not timed)."""

import numpy as np
import pytest

from superr.qp import available_backends, hard, make_backend

needs_clarabel = pytest.mark.skipif("clarabel" not in available_backends(),
                                    reason="clarabel (the solvers extra) is not installed")


@pytest.fixture(scope="module")
def unstable():
    """156 QPs with unstable dynamics (seed 1, as ``python -m superr.qp.hard`` draws)."""
    return hard.sample(1, 156, unstable=True)


@pytest.fixture(scope="module")
def mixed():
    """The 39 ``"mixed"`` QPs (all four hardnesses at once) of the stable sample (seed 0)."""
    return hard.sample(0, 156, unstable=False)[3::4]


def test_the_generator_repeats_and_keeps_the_stage_structure():
    (st, a), (_, b) = hard.hard_qp(np.random.default_rng(7)), hard.hard_qp(
        np.random.default_rng(7))
    for m, n in zip(a.matrices(), b.matrices(), strict=True):
        m, n = (m.toarray(), n.toarray()) if hasattr(m, "toarray") else (m, n)
        np.testing.assert_array_equal(m, n)
    be = make_backend("riccati")
    be.configure(st)
    res = be.solve_staged(a)
    assert "not given" not in res.info and be._stages is not None  # read stage-wise


def test_riccati_loses_fewer_factorisations_on_unstable_dynamics(unstable):
    """Before the lift of the barrier products (superr.kernels.ipm._lift) 20 of these 156
    QPs ended unsolved, 15 of them as "factorisation failed"; now 17, 9."""
    res = []
    for st, qp in unstable:
        be = make_backend("riccati")
        be.configure(st)
        res.append(be.solve_staged(qp))
    unsolved = [r for r in res if not r.ok]
    lost = [r for r in unsolved if "factorisation failed" in r.info]
    assert len(unsolved) <= 17 and len(lost) <= 9, [r.info for r in unsolved]


@needs_clarabel
def test_auto_solves_what_clarabel_solves_and_no_answer_is_wrong(mixed):
    counts, rows = hard.survey(mixed)
    for v, res in rows:
        if v["clarabel"] == "solved":
            assert v["auto"] == "solved", res["auto"].info
        if v["riccati"] == "solved" and v["piqp"] == "solved":  # both within 1e-5
            assert v["auto"] == "solved"
    assert counts["riccati"]["wrong"] == counts["auto"]["wrong"] == 0, counts
    assert counts["piqp"]["wrong"] == 0, counts
    # measured: riccati 34 solved, PIQP 37, Clarabel 37 (and 1 wrong), auto 38
    assert counts["auto"]["solved"] >= max(counts["piqp"]["solved"],
                                           counts["clarabel"]["solved"]) + 1, counts


def _agree(mats, a, b):
    P, q = mats[0], mats[1]
    fa, fb = hard.objective(P, q, a.x), hard.objective(P, q, b.x)
    return abs(fa - fb) <= 1e-6 * (1.0 + abs(fb))


def test_riccati_answers_agree_with_piqp_where_both_solve(mixed):
    both = 0
    for st, qp in mixed:
        r, p = make_backend("riccati"), make_backend("piqp")
        r.configure(st)
        p.configure(st)
        a, b = r.solve_staged(qp), p.solve_staged(qp)
        mats = qp.matrices()
        if a.ok and b.ok:
            both += 1
            assert _agree(mats, a, b), (a.info, hard.objective(mats[0], mats[1], a.x),
                                        hard.objective(mats[0], mats[1], b.x))
    assert both >= 30


@needs_clarabel
def test_auto_asks_clarabel_when_piqp_gives_up(mixed):
    """QP 107 of the stable sample: riccati loses its factorisation, PIQP calls the (feasible
    by construction) QP infeasible, Clarabel solves it; auto returns Clarabel's answer with
    every verdict in its words."""
    st, qp = mixed[107 // 4]
    auto, ref = make_backend("auto"), make_backend("clarabel")
    auto.configure(st)
    ref.configure(st)
    res, want = auto.solve_staged(qp), ref.solve_staged(qp)
    mats = qp.matrices()
    assert res.ok and want.ok and auto.fallbacks == auto.last_resorts == 1
    assert res.info.startswith("clarabel: ") and "piqp" in res.info and "riccati" in res.info
    assert _agree(mats, res, want)
    # without Clarabel, PIQP's verdict stands
    auto._has_last = False
    assert auto.solve_staged(qp).status == "infeasible"
