"""A controller that cannot be bricked (issue 24, items 1, 2 and 5), through the public API.

One absurd estimate costs one step on the quadrotor and the toy, with PIQP and with the
NumPy kernels; an exception from the maths is a :class:`superr.SuperrError` naming its
cause; a raising backend is a failed QP; a user's own backend works through every fallback;
bad arguments are errors naming them.
"""

import os
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import superr
from superr.actions import LinearToyModel, QuadrotorModel
from superr.constraints import HalfSpace, InputBounds
from superr.costs import QuadraticCost
from superr.experiments.closed_loop import hover_state, table1_weights
from superr.qp import QPBackend, QPResult, make_backend
from superr.uncertainty import Contribution, Parameters, ProcessNoise, StateEstimate
from superr.uncertainty.base import UncertaintySource

SX_Q = 1e-4 * np.eye(12)


def quad_mpc(qp="auto", sources=True, **kw):
    m = QuadrotorModel(0.05)
    W = table1_weights()
    cost = QuadraticCost(Q=W, QT=W, R=1e-6, u_ref=m.hover_input(),
                         x_ref=hover_state([0.0, 0.0, 1.0]))
    pb = superr.ShootingProblem(m, 8, cost, [InputBounds(m.u_min, m.u_max)])
    src = [StateEstimate(SX_Q), Parameters(5e-4 * np.eye(4)), ProcessNoise(1e-6)] if sources \
        else []
    return superr.MPC(pb, src, delta=0.02, qp=qp, **kw)


def toy_mpc(qp="piqp", sources=(), delta=0.1, **kw):
    m = LinearToyModel(0.01)
    cons = [HalfSpace([[0, 1], [0, -1]], [0.2, 0.0]), InputBounds(-6, 6)]
    pb = superr.ShootingProblem(m, 20, QuadraticCost(Q=1.0, R=5e-3, QT=500, x_ref=[1, 0.1]), cons)
    return superr.MPC(pb, sources, delta=delta, qp=qp, **kw)


def quad_estimate(mpc, x):
    return superr.Estimate(x=x, Sx=SX_Q, p=mpc.problem.model.p_nominal)


def both(a, b, x, t):
    """One step of each of two quadrotor MPCs from the same state."""
    return a.step(quad_estimate(a, x), t=t), b.step(quad_estimate(b, x), t=t)


def inside(mpc, u):
    return bool(np.all(u >= mpc.u_lower - 1e-9) and np.all(u <= mpc.u_upper + 1e-9))


# -- item 1: one absurd estimate costs one step ----------------------------------------------------
CONFIGS = [("auto", "auto"), ("piqp", "auto"), ("auto", "numpy")]


@pytest.mark.parametrize("qp,kernels", CONFIGS)
def test_quadrotor_rejected_estimate_is_as_if_it_never_came(qp, kernels):
    """An angular rate of 1e12 rad/s is rejected naming it; nothing is kept: the next steps
    give the commands of a twin MPC that never saw it, to the bit."""
    with superr.kernels.use_kernels(kernels):
        a, b = quad_mpc(qp), quad_mpc(qp)
        x = hover_state([0.1, -0.05, 0.9])
        bad = x.copy()
        bad[10] = 1e12  # ω_x [rad/s]
        for k in range(3):
            both(a, b, x, 0.05 * k)
        with pytest.raises(superr.InputError, match="estimate.x.*1e\\+12 at entry 10"):
            a.step(quad_estimate(a, bad), t=0.15)
        for k in range(3, 7):
            ua, ub = both(a, b, x, 0.05 * k)
            np.testing.assert_array_equal(ua.u, ub.u)
            assert ua.status == ub.status != "shifted"


@pytest.mark.parametrize("qp,kernels", CONFIGS)
@pytest.mark.parametrize("rate", [1e3, 1e5, 1.5e6])
def test_quadrotor_absurd_estimate_below_the_gate_costs_one_step(qp, kernels, rate):
    """An absurd rate the gate lets through is planned (a bounded command) and its plan is
    not kept as the warm start: the next good step plans afresh, as the twin does."""
    with superr.kernels.use_kernels(kernels):
        a, b = quad_mpc(qp), quad_mpc(qp)
        x = hover_state([0.1, -0.05, 0.9])
        bad = x.copy()
        bad[11] = rate
        for k in range(3):
            both(a, b, x, 0.05 * k)
        r = a.step(quad_estimate(a, bad), t=0.15)
        assert inside(a, r.u)
        b.step(quad_estimate(b, x), t=0.15)
        for k in range(4, 8):
            ra, rb = both(a, b, x, 0.05 * k)
            assert ra.plan_status in ("rti", "converged") and inside(a, ra.u)
            np.testing.assert_allclose(ra.u, rb.u, rtol=2e-3)


@pytest.mark.parametrize("qp,kernels", CONFIGS)
def test_quadrotor_absurd_parameters_covariance_and_time_are_rejected(qp, kernels):
    with superr.kernels.use_kernels(kernels):
        mpc = quad_mpc(qp)
        x = hover_state([0.0, 0.0, 1.0])
        mpc.step(quad_estimate(mpc, x), t=0.0)
        p = mpc.problem.model.p_nominal.copy()
        with pytest.raises(superr.InputError, match="estimate.p"):
            mpc.step(superr.Estimate(x=x, Sx=SX_Q, p=p * [1e9, 1, 1, 1]), t=0.05)
        with pytest.raises(superr.InputError, match="estimate.Sx"):
            mpc.step(superr.Estimate(x=x, Sx=1e20 * np.eye(12), p=p), t=0.05)
        with pytest.raises(superr.InputError, match="t: .*horizons"):
            mpc.step(quad_estimate(mpc, x), t=1e15)
        for k in (1, 2):
            r = mpc.step(quad_estimate(mpc, x), t=0.05 * k)
            assert r.status in ("rti", "converged") and inside(mpc, r.u)


@pytest.mark.filterwarnings("ignore::RuntimeWarning")  # NumPy's overflow on absurd states
@pytest.mark.parametrize("qp,kernels", CONFIGS)
def test_quadrotor_absurd_first_estimate_names_the_estimate(qp, kernels):
    """Before any plan there is no gate: the fresh solve from 1e12 rad/s fails in its maths,
    and the error names the estimate and the real cause (not "parameters: Sx"), chained;
    the next good estimate is planned."""
    with superr.kernels.use_kernels(kernels):
        mpc = quad_mpc(qp)
        bad = hover_state([0.0, 0.0, 1.0])
        bad[10] = 1e12
        with pytest.raises(superr.InputError, match="estimate.x: .*fresh plan's") as e:
            mpc.step(quad_estimate(mpc, bad), t=0.0)
        assert e.value.__cause__ is not None
        r = mpc.step(quad_estimate(mpc, hover_state([0.0, 0.0, 1.0])), t=0.0)
        assert r.plan_status in ("rti", "converged") and inside(mpc, r.u)


@pytest.mark.parametrize("kernels", ["auto", "numpy"])
def test_toy_absurd_estimates_cost_one_step(kernels):
    with superr.kernels.use_kernels(kernels):
        a, b = toy_mpc(sources=[StateEstimate(1e-5), Parameters(1e-3)]), toy_mpc(
            sources=[StateEstimate(1e-5), Parameters(1e-3)])
        x = np.array([0.0, 0.1])
        for k in range(3):
            a.step(superr.Estimate(x=x), t=0.01 * k), b.step(superr.Estimate(x=x), t=0.01 * k)
        with pytest.raises(superr.InputError, match="estimate.x"):
            a.step(superr.Estimate(x=[1e12, 0.1]), t=0.03)
        r = a.step(superr.Estimate(x=[0.0, 1e4]), t=0.03)  # absorbed: planned, not kept
        assert np.all(np.abs(r.u) <= 6 + 1e-9)
        b.step(superr.Estimate(x=x), t=0.03)
        for k in range(4, 8):
            ra, rb = a.step(superr.Estimate(x=x), t=0.01 * k), b.step(superr.Estimate(x=x),
                                                                      t=0.01 * k)
            assert ra.status != "shifted"
            np.testing.assert_allclose(ra.u, rb.u, rtol=1e-3, atol=1e-3)


class Flaky(UncertaintySource):
    """A user's source whose maths raise on the calls listed in ``fail``."""

    name = "flaky"

    def __init__(self, fail):
        self.fail, self.calls = set(fail), 0

    def contribute(self, ctx, data):
        self.calls += 1
        if self.calls in self.fail:
            return 1 / 0
        return Contribution()


def test_an_exception_from_the_maths_is_retried_afresh_then_named():
    x = np.array([0.0, 0.1])
    src = Flaky(fail={3})  # at the warm start of step 3: retried from a fresh solve
    mpc = toy_mpc(sources=[src, StateEstimate(1e-5)])
    for k in range(5):
        r = mpc.step(superr.Estimate(x=x), t=0.01 * k)
        assert r.status == "rti"
    src = Flaky(fail={3, 4})  # the retry fails too: an InputError naming the cause
    mpc = toy_mpc(sources=[src, StateEstimate(1e-5)])
    mpc.step(superr.Estimate(x=x), t=0.0), mpc.step(superr.Estimate(x=x), t=0.01)
    with pytest.raises(superr.InputError, match="ZeroDivisionError in .*contribute") as e:
        mpc.step(superr.Estimate(x=x), t=0.02)
    assert isinstance(e.value.__cause__, ZeroDivisionError)
    r = mpc.step(superr.Estimate(x=x), t=0.02)  # nothing kept: the same time is fine
    assert r.status in ("rti", "converged")


# -- item 2: the QP path contained -----------------------------------------------------------------
class Raising(QPBackend):
    name = "raising"

    def solve(self, P, q, A, b, G, h, warm=None):
        raise RuntimeError("backend crashed")


@pytest.mark.parametrize("model", ["toy", "quadrotor"])
def test_a_backend_that_raises_is_a_failed_qp(model):
    mpc = toy_mpc(qp=Raising()) if model == "toy" else quad_mpc(Raising())
    x = np.array([0.0, 0.1]) if model == "toy" else hover_state([0.0, 0.0, 1.0])
    for k in range(3):
        r = mpc.step(superr.Estimate(x=x), t=0.01 * k)
        assert r.fallback and r.qp_status == "failed"
        assert "RuntimeError: backend crashed" in r.qp_reason
        assert inside(mpc, r.u)
    plan = superr.Solver(mpc.problem, qp=Raising()).solve(x)
    assert plan.status == "failed" and not plan.feasible and "backend crashed" in plan.reason


class UserPiqp(QPBackend):
    """A user's backend: PIQP through qpsolvers, with the user's own options."""

    name = "user-piqp"
    made = []

    def __init__(self, **options):
        super().__init__(**options)
        self.inner = make_backend("qpsolvers:piqp", **options)
        UserPiqp.made.append(self)

    def configure(self, structure):
        self.inner.configure(structure)

    def solve(self, P, q, A, b, G, h, warm=None):
        return self.inner.solve(P, q, A, b, G, h, warm)


class UserTagged(UserPiqp):
    """A constructor that is not ``type(self)(**options)`` and no twin of its own."""

    def __init__(self, tag, **options):
        super().__init__(**options)
        self.tag = tag


class Counting(QPBackend):
    """Answers "failed" for the hard QP, so the fallbacks (its twins) must do the work."""

    name = "counting"

    def __init__(self, hard=True, **options):
        super().__init__(**options)
        self.hard, self.inner = hard, make_backend("piqp", **options)

    def twin(self):
        return Counting(hard=False, **self.options)

    def configure(self, structure):
        self.inner.configure(structure)

    def solve(self, P, q, A, b, G, h, warm=None):
        if self.hard:
            return QPResult("failed", info="counting: hard QPs refused")
        return self.inner.solve(P, q, A, b, G, h, warm)


def test_a_user_backend_works_through_the_soft_fallbacks():
    UserPiqp.made.clear()
    user = UserPiqp(eps_abs=1e-9)
    mpc = toy_mpc(qp=user, sources=[StateEstimate(1e-2)], delta=0.01, soft=False)
    ref = toy_mpc(qp="piqp", sources=[StateEstimate(1e-2)], delta=0.01, soft=False)
    x = np.array([0.0, 0.1])
    for k in range(10):  # the hard QP is infeasible: the soft twins answer
        r, rr = mpc.step(superr.Estimate(x=x), t=0.01 * k), ref.step(superr.Estimate(x=x),
                                                                      t=0.01 * k)
        assert r.status == rr.status == "soft"
        np.testing.assert_allclose(r.u, rr.u, rtol=1e-3, atol=5e-3)  # (solver tolerances)
        x = mpc.problem.model.step(x, r.u)
    twins = [b for b in UserPiqp.made if b is not user]
    assert len(twins) == 2 and all(type(b) is UserPiqp for b in twins)
    assert all(b.options == {"eps_abs": 1e-9} for b in twins)  # a configured instance keeps them


def test_a_users_own_twin_is_used_by_the_fallbacks():
    mpc = toy_mpc(qp=Counting())
    x = np.array([0.0, 0.1])
    r = mpc.step(superr.Estimate(x=x), t=0.0)  # the warm start's hard QPs fail: a rollout
    for k in range(1, 4):
        r = mpc.step(superr.Estimate(x=x), t=0.01 * k)
        assert r.status == "rti" and np.all(np.abs(r.u) <= 6)


def test_options_beside_a_backend_instance_are_an_error():
    with pytest.raises(superr.InputError, match="qp_options: expected none with a QPBackend"):
        toy_mpc(qp=UserPiqp(), qp_options={"eps_abs": 1e-9})


def test_a_backend_that_cannot_twin_says_so_when_the_mpc_is_made():
    with pytest.raises(superr.InputError, match="UserTagged.*twin"):
        toy_mpc(qp=UserTagged("mine"))


def test_twin_keeps_every_superr_backends_options():
    for name, opts in (("piqp", {"eps_abs": 1e-7}), ("qpsolvers:piqp", {"eps_abs": 1e-7}),
                       ("auto", {"max_iter": 30}), ("riccati", {"warm_start": 0.2})):
        be = make_backend(name, **opts)
        tw = be.twin()
        assert type(tw) is type(be) and tw is not be and tw.options == be.options


# -- the fuzz: valid, absurd and malformed estimates and times ------------------------------------
KINDS = ["good", "good", "good", "absurd_x", "absurd_x", "nan_x", "shape", "bad_cov",
         "absurd_cov", "absurd_p", "nan_t", "back_t", "huge_t", "text_t", "jump_t"]


def fuzz_estimate(mpc, kind, mag, i, x):
    p, Sx = mpc.problem.model.p_nominal.copy(), SX_Q.copy()
    x = x.copy()
    if kind == "absurd_x":
        x[i % 13] = mag
    elif kind == "nan_x":
        x[i % 13] = np.nan
    elif kind == "shape":
        x = x[:12]
    elif kind == "bad_cov":
        Sx[0, 0] = -1.0
    elif kind == "absurd_cov":
        Sx *= mag
    elif kind == "absurd_p":
        p[i % 4] = mag
    return superr.Estimate(x=x, Sx=Sx, p=p)


def fuzz_time(kind, mag, last):
    return {"nan_t": np.nan, "back_t": last - 1.0, "huge_t": mag * 1e6, "text_t": "soon",
            "jump_t": last + 1.0 + mag % 10}.get(kind, last + 0.05)


@pytest.mark.filterwarnings("ignore::RuntimeWarning")  # NumPy's overflow on absurd states
@pytest.mark.parametrize("kernels", ["auto", "numpy"])
@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(steps=st.lists(st.tuples(st.sampled_from(KINDS),
                                st.floats(1e2, 1e14) | st.floats(-1e14, -1e2),
                                st.integers(0, 12), st.floats(-0.2, 0.2)),
                      min_size=1, max_size=6))
def test_fuzz_quadrotor_step(kernels, steps):
    """Never anything but a SuperrError for the bad step itself, never a command outside the
    rotor bounds, and planning again (not "shifted") within a few good steps."""
    with superr.kernels.use_kernels(kernels):
        mpc = quad_mpc("auto")
        last = -0.05
        for kind, mag, i, off in steps:
            x = hover_state([off, -off, 1.0 + off])
            t = fuzz_time(kind, mag, last)
            try:
                r = mpc.step(fuzz_estimate(mpc, kind, mag, i, x), t=t)
            except superr.SuperrError:
                assert kind != "good"  # a good step never raises, whatever came before
                continue
            assert inside(mpc, r.u) and np.all(np.isfinite(r.u))
            last = t
        statuses = []
        for _ in range(4):
            last += 0.05
            r = mpc.step(quad_estimate(mpc, hover_state([0.0, 0.0, 1.0])), t=last)
            assert inside(mpc, r.u)
            statuses.append(r.plan_status)
        assert "shifted" not in statuses[1:], statuses


# -- item 5: arguments ---------------------------------------------------------------------------
@pytest.mark.parametrize("n", [-1, 0, 1.5, True, "3"])
def test_solve_max_iter_is_a_positive_integer(n):
    mpc = toy_mpc()
    with pytest.raises(superr.InputError, match=f"max_iter: expected a positive integer, got "
                                                f"{n!r}"):
        mpc.solver.solve([0.0, 0.1], max_iter=n)


@pytest.mark.parametrize("n", [0, -2, 1.5])
def test_mpc_warm_iter_is_a_positive_integer(n):
    with pytest.raises(superr.InputError, match="warm_iter: expected a positive integer"):
        toy_mpc(warm_iter=n)


@pytest.mark.parametrize("qp", ["riccati", "auto"])
@pytest.mark.parametrize("opts,name", [({"eps_abs": float("nan")}, "eps_abs"),
                                       ({"eps_abs": 0.0}, "eps_abs"),
                                       ({"eps_rel": float("inf")}, "eps_rel"),
                                       ({"warm_start": -1}, "warm_start"),
                                       ({"max_iter": 0}, "max_iter"),
                                       ({"max_iter": 2.5}, "max_iter")])
def test_riccati_options_are_checked(qp, opts, name):
    with pytest.raises(superr.InputError, match=f"qp option '{name}'"):
        toy_mpc(qp=qp, qp_options=opts)


def test_a_typo_in_superr_kernels_warns_naming_it():
    code = ("import warnings, superr.kernels as k\n"
            "with warnings.catch_warnings(record=True) as w:\n"
            "    warnings.simplefilter('always')\n"
            "    print(k.get_kernels(), k.get_kernels())\n"
            "print(len(w), w[0].category.__name__, w[0].message)\n")
    env = {**os.environ, "SUPERR_KERNELS": "nmupy"}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         check=True).stdout.splitlines()
    assert out[0].split()[0] == out[0].split()[1] in ("numba", "numpy")  # 'auto', once
    assert out[1].startswith("1 SuperrWarning SUPERR_KERNELS='nmupy' is not one of")


@pytest.mark.parametrize("speed", ["inf", "nan", "0", "-2"])
def test_viz_speed_is_a_finite_positive_factor(speed, capsys, tmp_path):
    from superr import cli

    try:
        code = cli.main(["viz", str(tmp_path), "--trial", "0", "--speed", speed])
    except SystemExit as exc:
        code = exc.code
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert code == 2 and len(err) == 1 and err[0].startswith("superr: error: --speed"), err
