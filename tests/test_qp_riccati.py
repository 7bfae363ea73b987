"""The Riccati interior point (``riccati``) and the default ``auto`` backend against PIQP on
the QPs an MPC really solves: same optimum, multipliers that satisfy the QP's KKT conditions
in PIQP's sign convention, the same verdicts, and PIQP's answer whenever it gives up."""

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as hs

import superr
from superr.exceptions import InputError
from superr.experiments import racetrack as rt
from superr.experiments import toy
from superr.experiments.closed_loop import build_mpc, hover_state
from superr.qp import DEFAULT_QP, StageQP, make_backend
from superr.qp.base import kkt_residuals
from superr.qp.piqp import PiqpBackend


def _objective(P, q, x):
    return float(0.5 * x @ (P @ x + P.T @ x - P.diagonal() * x) + q @ x)


@pytest.fixture(scope="module")
def racetrack_qps():
    """The stage-wise QPs of 25 racetrack MPC steps at N 20 (hard), then of the slack twins
    at the last plan (slack on states, slack on everything): ``(structure, StageQP)``."""
    from superr.bench.quadrotor import nominal_loop as _nominal_loop
    from superr.solver import Solver

    mpc = build_mpc("SuperR-MPC", rt.walls(), N=20, dt=0.025, control_dt=0.01, delta=0.02,
                    Sp=5e-4 * np.eye(4), qp="piqp")
    loop = _nominal_loop(mpc, hover_state([0, 0, 1]), rt.make_reference(20, 0.025), 0.01)
    rec, build, twins = [], Solver.build_qp, []

    def spy(self, structure, lin, x0, backoffs, backend=None):
        qp = build(self, structure, lin, x0, backoffs, backend)
        if structure is self.structure or twins:  # (the loop's own fallbacks left out)
            rec.append((structure, StageQP(structure, lin, qp.dx0.copy(),
                                           [b.copy() for b in backoffs])))
        return qp

    solver = mpc.solver
    solver.build_qp = spy.__get__(solver)
    loop.run(25)
    twins.append(True)
    for kind in ("state", "all"):
        solver.iterate(mpc.xs[0], mpc.p, mpc.bound, mpc.delta, mpc.xs, mpc.us, max_iter=2,
                       soft=kind)
    return rec


def _mats(qp):
    """A copy of ``qp``'s CSC rendering (the structure's arrays are rewritten by the next)."""
    return [m.copy() for m in qp.matrices()]


def test_matches_piqp_on_mpc_qps(racetrack_qps):
    worst_x = worst_obj = 0.0
    kinds = set()
    for st, qp in racetrack_qps:
        r, p = make_backend("riccati"), PiqpBackend()
        r.configure(st)
        p.configure(st)
        mats = _mats(qp)
        a, b = r.solve_staged(qp), p.solve(*mats)
        assert a.status == b.status, (a.info, b.info)
        if not b.ok:
            continue
        kinds.add(st.soft)
        scale = max(1.0, float(np.max(np.abs(b.x))))
        worst_x = max(worst_x, float(np.max(np.abs(a.x - b.x))) / scale)
        fa, fb = _objective(mats[0], mats[1], a.x), _objective(mats[0], mats[1], b.x)
        worst_obj = max(worst_obj, abs(fa - fb) / max(1.0, abs(fb)))
        # stationarity, equalities, inequalities, complementarity in PIQP's convention
        stat, prim_eq, comp = kkt_residuals(*mats, a.x, a.y, a.z)
        assert stat < 1e-6 and prim_eq < 1e-9 and comp < 1e-6, (stat, prim_eq, comp)
        assert np.all(a.z >= 0.0)
        assert np.max(mats[4] @ a.x - mats[5]) < 1e-7
    assert kinds == {None, "state", "all"}
    assert worst_x < 1e-4 and worst_obj < 1e-7, (worst_x, worst_obj)


def test_eliminating_slacks_changes_nothing_but_the_work(racetrack_qps):
    """Slack columns eliminated row by row (the default) or kept in the recursion."""
    for st, qp in racetrack_qps[-2:]:
        a, b = make_backend("riccati"), make_backend("riccati", eliminate=False)
        a.configure(st)
        b.configure(st)
        ra, rb = a.solve_staged(qp), b.solve_staged(qp)
        assert ra.ok and rb.ok, (ra.info, rb.info)
        assert a._stages.nwr < b._stages.nwr  # something was eliminated
        np.testing.assert_allclose(ra.x, rb.x, atol=1e-6 * max(1.0, np.max(np.abs(rb.x))))


def test_cold_solves_repeat_exactly_and_warm_ones_to_tolerance(racetrack_qps):
    st, qp = racetrack_qps[5]
    other_qp = racetrack_qps[6][1]
    cold = make_backend("riccati", warm_start=0.0)
    cold.configure(st)
    first = cold.solve_staged(qp).x.copy()
    cold.solve_staged(other_qp)
    np.testing.assert_array_equal(cold.solve_staged(qp).x, first)
    warm = make_backend("riccati")
    warm.configure(st)
    other = warm.solve_staged(other_qp)
    np.testing.assert_array_equal(warm.solve_staged(qp).x, first)  # no warm result: cold
    again = warm.solve_staged(qp, warm=other)
    assert again.iterations != cold.solve_staged(qp).iterations or not np.array_equal(
        again.x, first)
    np.testing.assert_allclose(again.x, first, atol=1e-6 * np.max(np.abs(first)))


def test_warm_start_saves_iterations_on_consecutive_mpc_qps(racetrack_qps):
    """The previous QP's multipliers (kept off the boundary, centred) start the next one."""
    from superr.qp.riccati import DEFAULTS

    counts = {}
    theta_default = DEFAULTS["warm_start"]
    for theta in (0.0, theta_default):
        be, its, res = {}, [], None
        for st, qp in racetrack_qps:
            if st.soft is not None:
                continue
            if st.nz not in be:
                be[st.nz] = make_backend("riccati", warm_start=theta)
                be[st.nz].configure(st)
            res = be[st.nz].solve_staged(qp, warm=res)
            assert res.ok, res.info
            its.append(res.iterations)
        counts[theta] = np.mean(its[1:])
    assert counts[theta_default] < 0.9 * counts[0.0], counts


def test_auto_is_the_default_and_falls_back_to_piqp(racetrack_qps):
    assert DEFAULT_QP == "auto"
    assert superr.Solver(toy.build()[0]).backend.name == "auto"
    st, qp = racetrack_qps[3]
    auto = make_backend("auto", max_iter=1)  # riccati cannot finish: PIQP answers
    auto.configure(st)
    res = auto.solve_staged(qp)
    ref = PiqpBackend()
    ref.configure(st)
    assert res.ok and auto.fallbacks == 1 and "after riccati: max_iter" in res.info
    np.testing.assert_allclose(res.x, ref.solve(*_mats(qp)).x, atol=1e-8)
    quick = make_backend("auto")
    quick.configure(st)
    assert quick.solve_staged(qp).ok and quick.fallbacks == 0


@pytest.mark.parametrize("qp", ["riccati", "auto"])
def test_toy_infeasible_at_small_delta(qp):
    """The structured infeasible QP gets riccati's own certificate (Farkas test), which
    ``auto`` keeps (no PIQP solve)."""
    problem, solver, sources, x0 = toy.build(qp)
    det = solver.solve(x0)
    plan = solver.solve(x0, sources=sources, delta=0.03, xs=det.xs, us=det.us)
    assert plan.status == "infeasible" and "riccati: primal infeasible" in plan.qp.reason
    if qp == "auto":
        assert solver.backend.fallbacks == 0


def test_infeasibility_verdicts_agree_with_piqp(racetrack_qps):
    """Hard racetrack QPs tightened until infeasible: both say so; relaxed: both solve."""
    st, qp = racetrack_qps[10]
    assert st.soft is None
    for shift, want in ((0.0, "solved"), (1e4, "infeasible")):
        # every row tightened by 1e4 (rotor rows contradict)
        tight = StageQP(st, qp.lin, qp.dx0, [b + shift for b in qp.backoffs])
        r, p = make_backend("riccati"), PiqpBackend()
        r.configure(st)
        p.configure(st)
        a, c = r.solve_staged(tight), p.solve_staged(tight)
        assert (a.status, c.status) == (want, want), (a.info, c.info)


def test_bad_options_name_the_option():
    with pytest.raises(InputError, match="tolerance"):
        make_backend("riccati", tolerance=1e-3)


def test_without_numba_auto_is_piqp_alone(monkeypatch, racetrack_qps):
    import superr.kernels

    monkeypatch.setattr(superr.kernels, "numba_available", lambda: False)
    from superr.qp import available_backends

    assert "riccati" not in available_backends() and "auto" in available_backends()
    with pytest.raises(superr.UnknownNameError):
        make_backend("riccati")
    st, qp = racetrack_qps[2]
    auto = make_backend("auto")
    auto.configure(st)
    assert auto.fast is None and auto.stage(st, qp.lin, qp.dx0, qp.backoffs) is None
    assert auto.solve_staged(qp).ok


@settings(max_examples=40, deadline=None, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.too_slow])
@given(x0=hs.tuples(hs.floats(-0.5, 0.9), hs.floats(-0.15, 0.35)),
       delta=hs.floats(0.02, 0.5), N=hs.integers(3, 25), cap=hs.floats(0.5, 8.0))
def test_random_toy_problems_match_piqp(x0, delta, N, cap):
    """Any start, risk, horizon and input limit of the toy, D-TO then SuperR-TO: riccati is
    never wrong — what it solves PIQP solves at the same cost, what it calls infeasible PIQP
    does too; where it gives up (a QP without interior, e.g. the start on a constraint's
    boundary) ``auto``'s PIQP answers, so ``auto`` and PIQP agree on every verdict."""
    settings_ = {"N": N, "u_max": cap, "x0": x0}
    plans = {}
    for qp in ("riccati", "auto", "piqp"):
        _, solver, sources, x = toy.build(qp, settings_)
        det = solver.solve(x, max_iter=15)
        plans[qp] = (det, solver.solve(x, sources=sources, delta=delta, xs=det.xs, us=det.us,
                                       max_iter=15))
    for r, a, b in zip(plans["riccati"], plans["auto"], plans["piqp"], strict=True):
        assert (a.qp.status == "infeasible") == (b.qp.status == "infeasible"), (
            a.qp.info, b.qp.info)
        if r.qp.status == "infeasible":
            assert b.qp.status == "infeasible", (r.qp.info, b.qp.info)
        for mine in (r, a):
            if mine.status == b.status == "solved":
                # the cost is what both pin down; the plans agree to the solvers' accuracy in
                # the weakly penalised input directions (R = 5e-3: PIQP was 1.3e-4 from
                # DAQP's exact active-set answer where riccati was 5e-6, same cost to 1e-10)
                assert mine.cost == pytest.approx(b.cost, rel=1e-7, abs=1e-9)
                scale = max(1.0, float(np.max(np.abs(b.us))))
                np.testing.assert_allclose(mine.us, b.us, atol=2e-3 * scale)


def test_bench_qp_compares_backends_on_the_same_qps(capsys):
    from superr import cli

    assert cli.main(["bench", "qp", "--repeats", "3", "--qp", "riccati,piqp"]) == 0
    out = capsys.readouterr().out
    rows = [ln for ln in out.splitlines() if ln.startswith(("riccati ", "piqp "))]
    assert len(rows) == 8  # two backends at N 8, 20, 40, 80
    assert all("0 verdicts differ" in ln for ln in rows), rows
    assert cli.main(["bench", "qp", "--qp", "riccati,nonsense"]) == 2
    assert "nonsense" in capsys.readouterr().err


def test_csc_matrices_are_refused_and_auto_hands_them_to_piqp(racetrack_qps):
    """riccati reads the stage-wise QP only: CSC matrices get "failed" saying so, and
    ``auto`` hands them to PIQP (no fallback counted: riccati was not asked)."""
    st, qp = racetrack_qps[4]
    mats = _mats(qp)
    r = make_backend("riccati")
    r.configure(st)
    res = r.solve(*mats)
    assert res.status == "failed" and "CSC" in res.info
    auto, ref = make_backend("auto"), PiqpBackend()
    auto.configure(st)
    ref.configure(st)
    out = auto.solve(*mats)
    assert out.ok and auto.fallbacks == 0
    np.testing.assert_array_equal(out.x, ref.solve(*mats).x)
    other = make_backend("riccati")
    other.configure(racetrack_qps[-1][0])  # another structure's QP: refused too
    assert other.solve_staged(qp).status == "failed"


def test_a_stage_qp_solves_again_from_its_blocks(racetrack_qps):
    """The solve scales the stage blocks in place: a second solve of the same QP copies it
    in again, to the same answer; a CSC backend solves its rendering."""
    st, qp = racetrack_qps[-1]
    r, p = make_backend("riccati"), PiqpBackend()
    r.configure(st)
    p.configure(st)
    staged = r.stage(st, qp.lin, qp.dx0, qp.backoffs)
    first, second = r.solve_staged(staged), r.solve_staged(staged)
    assert first.ok and np.array_equal(first.x, second.x) and np.array_equal(first.z, second.z)
    ref = PiqpBackend()
    ref.configure(st)
    assert np.array_equal(p.solve_staged(staged).x, ref.solve(*_mats(staged)).x)


def test_auto_falls_back_on_a_stage_qp_with_its_rendering(racetrack_qps):
    """auto on a QP riccati stops on (an iteration cap of 1): PIQP's answer on the CSC
    rendering, made then; blocks that are not C arrays are read as C copies."""
    st, qp = racetrack_qps[0]
    lin, dx0, betas = qp.lin, qp.dx0, qp.backoffs
    auto = make_backend("auto", max_iter=1)
    auto.configure(st)
    staged = auto.stage(st, lin, dx0, betas)
    assert staged is not None
    res = auto.solve_staged(staged)
    assert auto.fallbacks == 1 and res.ok and "piqp" in res.info and "riccati" in res.info
    ref = PiqpBackend()
    ref.configure(st)
    assert np.array_equal(res.x, ref.solve(*st.fill(lin, dx0, betas)).x)
    from dataclasses import replace

    fortran = replace(lin, Hxx=np.asfortranarray(lin.Hxx), Fu=np.asfortranarray(lin.Fu))
    a, b = make_backend("riccati"), make_backend("riccati")
    a.configure(st)
    b.configure(st)
    ra, rb = a.solve_staged(StageQP(st, fortran, dx0, betas)), b.solve_staged(qp)
    assert ra.ok and np.array_equal(ra.x, rb.x)


def _spy_iterations(monkeypatch) -> list:
    """The interior point's iterations of every riccati solve from now on (appended)."""
    from superr.qp import riccati

    its = []
    answer = riccati.RiccatiBackend._answer

    def spy(lay, status, it, *rest):
        its.append(it)
        return answer(lay, status, it, *rest)

    monkeypatch.setattr(riccati.RiccatiBackend, "_answer", staticmethod(spy))
    return its


def test_long_horizons_take_no_more_interior_point_iterations(monkeypatch):
    """The complementarity is measured per inequality row, so the stopping point does not
    tighten with the horizon: the racetrack's MPC QPs at N 80 (four times the rows) take the
    interior point's iterations of N 20 (median over 150 of the loop's QPs,
    hard and slack; it was 7 against 6)."""
    from superr.bench.quadrotor import nominal_loop as _nominal_loop
    its = _spy_iterations(monkeypatch)
    med = {}
    for N in (20, 80):
        mpc = build_mpc("SuperR-MPC", rt.walls(), N=N, dt=0.025, control_dt=0.01, delta=0.02,
                        Sp=5e-4 * np.eye(4), qp="riccati")
        loop = _nominal_loop(mpc, hover_state([0, 0, 1]), rt.make_reference(N, 0.025), 0.01)
        its.clear()
        loop.run(170)
        assert len(its) >= 170
        med[N] = float(np.median(its[20:170]))  # after the take-off
    assert med[80] <= med[20], med


def test_bench_rows_report_the_interior_point_iterations_per_step(monkeypatch):
    """``superr bench`` rows carry ``qp_iterations``: the median over the timed steps of the
    interior point's iterations in each step (one QP per real-time step here)."""
    from superr.bench.quadrotor import bench_quadrotor
    its = _spy_iterations(monkeypatch)
    out = bench_quadrotor(repeats=9, Ns=(8,), methods=("D-MPC",), warmup=3)
    (row,) = out["rows"]
    assert len(its) >= 13  # the first step's warm start, then one QP per step
    assert row["qp_iterations"] == float(np.median(its[-9:]))


@pytest.mark.parametrize("width", [8, 12, 14, 16, 24, 32])
def test_the_row_products_are_numpys(width):
    """``add_rows`` / ``add_rows_t`` add ``A B`` / ``Aᵀ B`` to the first ``W`` columns of
    each row, exactly where a coefficient is zero (skipped), whatever the coefficient
    array's layout, and leave the other columns alone."""
    from superr.kernels._rows import add_rows, add_rows_t

    rng = np.random.default_rng(width)
    rows, n, extra = 5, 7, 3
    A = rng.standard_normal((rows, n))
    A[A < -0.5] = 0.0  # zeros skipped
    B = rng.standard_normal((n, width + extra))
    for coef, kernel, prod in ((A, add_rows, A), (np.ascontiguousarray(A.T), add_rows_t, A),
                               (np.asfortranarray(A), add_rows, A)):
        out = rng.standard_normal((rows, width + extra))
        want = out.copy()
        want[:, :width] += prod @ B[:, :width]
        kernel(out, out, coef, B, n, width, rows)
        np.testing.assert_allclose(out, want, rtol=1e-13, atol=1e-13)
        assert np.array_equal(out[:, width:], want[:, width:])
        C, fresh = rng.standard_normal((rows, width)), out.copy()  # from rows of their own
        kernel(fresh, C, coef, B, n, width, rows)
        np.testing.assert_allclose(fresh[:, :width], C + prod @ B[:, :width], rtol=1e-13,
                                   atol=1e-13)
        assert np.array_equal(fresh[:, width:], out[:, width:])


@pytest.mark.parametrize("width", [8, 12, 14, 16, 24, 32])
def test_the_triangular_row_solves_are_numpys(width):
    """``sub_rows`` / ``sub_rows_t`` solve ``L X = B`` / ``Lᵀ X = B`` in place on the first
    ``W`` columns (``Li``: the reciprocals of ``L``'s diagonal), the others left alone."""
    from superr.kernels._rows import sub_rows, sub_rows_t

    rng = np.random.default_rng(width)
    n, extra = 5, 3
    L = np.tril(rng.standard_normal((n, n))) + 3.0 * np.eye(n)
    Li = 1.0 / np.diag(L)
    for kernel, lhs in ((sub_rows, L), (sub_rows_t, L.T)):
        B = rng.standard_normal((n, width + extra))
        X = B.copy()
        kernel(X, L, Li, n, width)
        np.testing.assert_allclose(lhs @ X[:, :width], B[:, :width], rtol=1e-12, atol=1e-12)
        assert np.array_equal(X[:, width:], B[:, width:])


def test_ok_without_the_scan_is_the_scans_verdict(racetrack_qps):
    """A riccati answer's ``ok`` reads no ``x`` (the kernel checks it finite before it says
    solved): on the recorded QPs, solved and stopped at an iteration cap, it is what the
    scan of ``QPResult.ok`` says."""
    from superr.qp import QPResult

    seen = set()
    for st, qp in racetrack_qps[::4]:
        for cap in (60, 2):
            r = make_backend("riccati", max_iter=cap)
            r.configure(st)
            res = r.solve_staged(qp)
            seen.add(res.status)
            assert res.ok == QPResult.ok.fget(res)
    assert seen == {"solved", "max_iter"}


@pytest.mark.parametrize("field, width", [("rw", 16), ("xw", 12)])
def test_plain_loops_give_the_row_products_answer(racetrack_qps, field, width):
    """A stage wider than the row products' widths (``Dims.rw`` 0) runs the plain loops of
    ``_products_wide``, and a state that is no row width (``Dims.xw`` 0) the gains' plain
    loops: on the recorded QPs they give the row products' answer."""
    for st, qp in racetrack_qps[::6]:
        answers = []
        for plain in (False, True):
            r = make_backend("riccati")
            r.configure(st)
            assert r._load(qp)
            lay = r._stages
            assert getattr(lay.dims, field) == width
            if plain:
                lay.dims = lay.dims._replace(**{field: 0})
            answers.append(r.solve_staged(qp))
        a, b = answers
        assert a.status == b.status == "solved", (a.info, b.info)
        assert a.iterations == b.iterations
        np.testing.assert_allclose(a.x, b.x, rtol=1e-9, atol=1e-9 * max(1, np.abs(b.x).max()))


def test_the_plain_products_handle_rows_off_the_blocks_of_four(monkeypatch):
    """The toy's stages (2 states, 3 columns of ``[A B]``: every row a remainder of the blocks
    of four) planned with the plain products of ``_products_wide`` (no row width) give the
    row products' plans, D-TO and SuperR-TO."""
    from superr.kernels import ipm

    plans = []
    for wide in (False, True):
        if wide:
            monkeypatch.setattr(ipm, "row_width", lambda nab: 0)
        _, solver, sources, x = toy.build("riccati")
        det = solver.solve(x, max_iter=15)
        rob = solver.solve(x, sources=sources, delta=0.1, xs=det.xs, us=det.us, max_iter=15)
        assert solver.backend._stages.dims.rw == (0 if wide else 8)
        plans.append((det, rob))
    for a, b in zip(*plans, strict=True):
        assert a.status == b.status == "solved"
        np.testing.assert_allclose(a.us, b.us, rtol=1e-9, atol=1e-9)


def test_the_stage_arrays_start_on_cache_lines(racetrack_qps):
    """Every packed array starts on a 64-byte line and the Hessian's rows on 32 bytes (the row
    kernels' vector loads then never straddle a line); ``[A B]`` is no wider than the
    products' rows, and the padding is never read: the answer is the unpadded layout's."""
    from superr.kernels.ipm import FLOATS, INTS

    st, qp = racetrack_qps[-1]
    r = make_backend("riccati")
    r.configure(st)
    staged = r.stage(st, qp.lin, qp.dx0, qp.backoffs)
    lay = r._stages
    for buf, table, order in ((lay.F, lay.fm, FLOATS), (lay.Z, lay.im, INTS)):
        starts = buf.ctypes.data + table[:, 0] * buf.itemsize
        off = [k for (k, _), s in zip(order, starts, strict=True) if s % 64]
        assert not off, off
    H = lay.H
    assert H.shape[1] == lay.nw and H.strides[1] % 32 == 0
    assert lay.AB.shape[2] == max(lay.nab, lay.rw)
    assert r.solve_staged(staged).ok
    H[:, :, lay.nw:] = np.nan  # the rows' padding, and the columns past [A B]'s, never read
    again = make_backend("riccati")
    again.configure(st)
    ref = again.solve_staged(again.stage(st, qp.lin, qp.dx0, qp.backoffs))
    mine = r.solve_staged(r.stage(st, qp.lin, qp.dx0, qp.backoffs))
    assert mine.ok and np.array_equal(mine.x, ref.x) and np.array_equal(mine.z, ref.z)
