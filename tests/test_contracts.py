"""The MPC step's and the solver's contracts (issue 11, items 1-3, 7 and 8).

Each test is one failure measured on 0.1; every one of them failed there.
"""

import numpy as np
import pytest

import superr
from superr.actions import LinearToyModel
from superr.constraints import HalfSpace, InputBounds
from superr.costs import QuadraticCost
from superr.uncertainty import (
    Contribution,
    Parameters,
    ProcessNoise,
    StateEstimate,
    UncertaintySource,
)
from superr.warnings import ConvergenceWarning


def toy_mpc(qp="piqp", sources=None):
    from superr.experiments import toy

    pb, _, src, x0 = toy.build(qp)
    return superr.MPC(pb, src if sources is None else sources, delta=0.1, qp=qp), x0


def quad_mpc():
    from superr.experiments import racetrack as rt
    from superr.experiments.closed_loop import P_NOMINAL, build_mpc, hover_state

    mpc = build_mpc("SuperR-MPC", rt.walls(), N=10, dt=0.025, control_dt=0.01, delta=0.02,
                    Sp=5e-4 * np.eye(4))
    mpc.problem.set_reference(x_ref=rt.make_reference(10, 0.025)(0.0))
    return mpc, hover_state([0.0, 0.0, 1.0]), P_NOMINAL


# -- 1. a bad estimate is rejected for its step only --------------------------------------------
def test_bad_covariance_is_rejected_for_one_step_only_toy():
    mpc, x0 = toy_mpc()
    good = mpc.step(superr.Estimate(x=x0), t=0.0)
    with pytest.raises(superr.ShapeError, match="estimate.Sx"):
        mpc.step(superr.Estimate(x=x0, Sx=np.eye(3)), t=0.01)
    with pytest.raises(superr.CovarianceError, match="estimate.Sp"):
        mpc.step(superr.Estimate(x=x0, Sp=-np.eye(2)), t=0.01)
    with pytest.raises(superr.InputError, match="estimate.x"):
        mpc.step(superr.Estimate(x=[np.nan, 0.1]), t=0.01)
    after = mpc.step(superr.Estimate(x=x0), t=0.01)        # Sx=None: the last good one
    assert after.status == good.status == "rti"
    twin, _ = toy_mpc()
    twin.step(superr.Estimate(x=x0), t=0.0)
    np.testing.assert_array_equal(twin.step(superr.Estimate(x=x0), t=0.01).u, after.u)


def test_bad_covariance_is_rejected_for_one_step_only_quadrotor():
    mpc, x, p = quad_mpc()
    mpc.reset(x, p)
    with pytest.raises(superr.ShapeError, match="estimate.Sx"):
        mpc.step(superr.Estimate(x=x, Sx=np.eye(13), p=p), t=0.0)
    r = mpc.step(superr.Estimate(x=x, p=p), t=0.0)
    assert not r.fallback and np.all(np.isfinite(r.u))


# -- 2. the command never leaves the hard input bounds ------------------------------------------
@pytest.mark.parametrize("qp", ["piqp", "osqp"])
def test_command_stays_within_hard_bounds_after_a_wild_estimate(qp):
    from superr.qp import available_backends

    if qp not in available_backends():
        pytest.skip(f"{qp} not installed")
    mpc, x0 = toy_mpc(qp)
    mpc.step(superr.Estimate(x=x0), t=0.0)
    with pytest.raises(superr.InputError, match="estimate.x: expected a plausible"):
        mpc.step(superr.Estimate(x=[1e12, 1e12]), t=0.01)  # beyond the gate: rejected
    wild = mpc.step(superr.Estimate(x=[1e5, 1e5]), t=0.01)  # within it: planned, bounded
    assert np.all(np.abs(wild.u) <= 6.0)
    if wild.status == "projected":
        assert wild.projected and wild.plan_status in ("rti", "soft", "soft_inputs", "shifted")
    x = np.array(x0)
    for i in range(2, 12):
        r = mpc.step(superr.Estimate(x=x), t=0.01 * i)
        assert np.all(np.abs(r.u) <= 6.0), (i, r.u, r.status)
        x = mpc.problem.model.step(x, r.u)


def test_quadrotor_command_within_rotor_limits():
    mpc, x, p = quad_mpc()
    lo, hi = mpc.u_lower, mpc.u_upper
    np.testing.assert_array_equal(lo, 960.0)
    np.testing.assert_array_equal(hi, 6000.0)
    mpc.reset(x, p)
    far = x.copy()
    far[:3] = [50.0, -40.0, 30.0]
    r = mpc.step(superr.Estimate(x=far, p=p), t=0.0)
    assert np.all(r.u >= lo) and np.all(r.u <= hi)


# -- 3. time is finite and non-decreasing --------------------------------------------------------
def test_time_must_be_finite_and_non_decreasing():
    mpc, x0 = toy_mpc()
    with pytest.raises(superr.InputError, match="^t:"):
        mpc.step(superr.Estimate(x=x0), t=float("nan"))
    mpc.step(superr.Estimate(x=x0), t=0.5)
    for bad in (float("inf"), 0.2, "soon"):
        with pytest.raises(superr.InputError, match="^t:"):
            mpc.step(superr.Estimate(x=x0), t=bad)
    assert mpc.t == 0.5
    r = mpc.step(superr.Estimate(x=x0))                    # no t: one control period later
    assert mpc.t == pytest.approx(0.51) and np.all(np.isfinite(r.backoffs[0]))


# -- 7. plans that are plans -----------------------------------------------------------------------
def toy_problem():
    return superr.ShootingProblem(LinearToyModel(), 20, QuadraticCost(R=5e-3, QT=500,
                                                                      x_ref=[1.0, 0.1]),
                                  [HalfSpace([[0, 1], [0, -1]], [0.2, 0.0]), InputBounds(-6, 6)])


@pytest.mark.parametrize("kw", [dict(max_iter=0), dict(max_iter=-3), dict(max_iter=2.5),
                                dict(tol=float("nan")), dict(tol=0.0), dict(tol="tight"),
                                dict(feasibility_tol=-1.0), dict(soft_penalty=float("inf"))])
def test_solver_settings_are_checked(kw):
    with pytest.raises(superr.InputError, match=next(iter(kw))):
        superr.Solver(toy_problem(), **kw)


class BadSource(UncertaintySource):
    name = "bad_source"

    def __init__(self, kind):
        self.kind = kind

    def contribute(self, ctx, data):
        n = ctx.problem.model.ndx
        S = np.tile(1e-4 * np.eye(n), (ctx.N + 1, 1, 1))
        if self.kind == "nan":
            S[3, 0, 0] = np.nan
        elif self.kind == "negative":
            S[5, 1, 1] = -1e-3
        elif self.kind == "shape":
            S = S[:, :1, :1]
        return Contribution(Sx=S)


@pytest.mark.parametrize("kind,err", [("nan", superr.CovarianceError),
                                      ("negative", superr.CovarianceError),
                                      ("shape", superr.ShapeError)])
def test_covariances_returned_by_a_source_are_checked(kind, err):
    s = superr.Solver(toy_problem())
    with pytest.raises(err, match="bad_source"):
        s.solve([0.0, 0.1], sources=[BadSource(kind)], delta=0.1)


def test_a_plan_is_feasible_only_if_the_constraints_hold():
    from superr.constraints import CylinderWall
    from superr.experiments import toy

    # keep inside a disc, target outside it: the linearised disc is a half-plane at the
    # start, so one SQP step runs past the disc
    disc = CylinderWall([0.3, 0.1], 0.35, side="inside")
    arena = superr.ShootingProblem(LinearToyModel(), 20, QuadraticCost(R=5e-3, QT=500,
                                                                       x_ref=[1.0, 0.1]),
                                   [disc, InputBounds(-6, 6)])
    with pytest.warns(ConvergenceWarning, match="cap of 1 iterations"):
        short = superr.Solver(arena, max_iter=1).solve([0.0, 0.1])
    assert short.status == "max_iter"
    assert short.violation > 1e-2 and not short.feasible
    # the SQP creeps along the disc's boundary: feasible, but not converged within 50 (warned)
    with pytest.warns(ConvergenceWarning, match="cap of 50 iterations"):
        assert superr.Solver(arena).solve([0.0, 0.1]).feasible
    pb, solver, src, x0 = toy.build("piqp")
    full = solver.solve(x0)
    assert full.feasible and full.violation <= 1e-6
    bad = solver.solve(x0, sources=src, delta=0.03, xs=full.xs, us=full.us)
    assert bad.status == "infeasible" and not bad.feasible and bad.reason


# -- 8. no raw exceptions at the boundary ----------------------------------------------------------
def test_boundary_errors_are_superr_errors():
    pb = toy_problem()
    s = superr.Solver(pb)
    with pytest.raises(superr.ShapeError, match="us"):
        s.solve([0.0, 0.1], us=np.zeros((3, 2)))
    with pytest.raises(superr.InputError, match="Sx0"):
        StateEstimate(None)
    with pytest.raises(superr.InputError, match="A"):
        superr.ShootingProblem(LinearToyModel(), 5, None, [HalfSpace([[1.0, 0.0, 2.0]], [1.0])])
    with pytest.raises(superr.InputError, match="sources"):
        s.solve([0.0, 0.1], sources=ProcessNoise(1e-6), delta=0.1)
    with pytest.raises(superr.InputError, match="dt"):
        LinearToyModel(dt="a")
    with pytest.raises(superr.InputError, match="constraints"):
        superr.ShootingProblem(LinearToyModel(), 5, None, InputBounds(-1, 1))


def test_scalar_estimate_covariance_means_s_times_identity():
    mpc, x0 = toy_mpc(sources=[StateEstimate(1e-4), Parameters(1e-3)])
    a = mpc.step(superr.Estimate(x=x0, Sx=2e-4), t=0.0)
    twin, _ = toy_mpc(sources=[StateEstimate(1e-4), Parameters(1e-3)])
    b = twin.step(superr.Estimate(x=x0, Sx=2e-4 * np.eye(2)), t=0.0)
    np.testing.assert_array_equal(a.u, b.u)
