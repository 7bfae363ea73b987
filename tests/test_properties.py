"""Property-based tests of the public boundary (Hypothesis).

Whatever shapes, dtypes and values a user passes for ``x0``, ``p0``, ``us``, covariances, δ,
``N``, ``dt`` and MPC estimates, superr either answers or raises a
:class:`superr.SuperrError` subclass, never another exception type; and every MPC command
lies within the hard input bounds. Derandomised (same examples every run), small budgets.
"""

import warnings

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

import superr
from superr.actions import LinearToyModel
from superr.constraints import InputBounds, SphereObstacle
from superr.costs import QuadraticCost
from superr.uncertainty import Parameters, ProcessNoise, StateEstimate

SETTINGS = settings(max_examples=150, deadline=None, derandomize=True, database=None,
                    suppress_health_check=[HealthCheck.too_slow])

floats = st.floats(allow_nan=True, allow_infinity=True, width=64)
reasonable = st.floats(-2.0, 2.0, allow_nan=False)
dtypes = st.sampled_from([np.float64, np.float32, np.int64, np.bool_, np.complex128])


@st.composite
def arrays(draw, shapes=None):
    """Arrays of any small shape and dtype, with any values (NaN, inf, huge included)."""
    shape = draw(shapes if shapes is not None else hnp.array_shapes(min_dims=0, max_dims=3,
                                                                    min_side=0, max_side=4))
    dtype = draw(dtypes)
    if dtype is np.bool_:
        elems = st.booleans()
    elif dtype is np.int64:
        elems = st.integers(-10**6, 10**6)
    elif dtype is np.complex128:
        elems = st.complex_numbers(max_magnitude=1e3, allow_nan=False)
    elif dtype is np.float32:  # values float32 holds exactly (Hypothesis refuses others)
        elems = (st.floats(allow_nan=True, allow_infinity=True, width=32) if draw(st.booleans())
                 else st.floats(-2.0, 2.0, allow_nan=False, width=32))
    else:
        elems = floats if draw(st.booleans()) else reasonable
    return draw(hnp.arrays(dtype, shape, elements=elems))


def anything(shapes=None):
    """An array as above, or a value that is not an array at all."""
    return st.one_of(arrays(shapes), st.none(), st.text(max_size=3), floats,
                     st.lists(floats, max_size=3), st.integers(-5, 5))


near = hnp.array_shapes(min_dims=1, max_dims=2, min_side=1, max_side=3)   # near-right shapes


def toy(N=10):
    return superr.ShootingProblem(
        LinearToyModel(), N, QuadraticCost(R=5e-3, QT=500, x_ref=[1.0, 0.1]),
        [SphereObstacle([0.5, 0.2], 0.175), InputBounds(-6.0, 6.0)])


def answers_or_superr_error(fn, *args, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            return fn(*args, **kw)
        except superr.SuperrError:
            return None


SOLVER = superr.Solver(toy(), max_iter=5)


@SETTINGS
@given(x0=anything(near), p0=anything(near), us=anything(), delta=st.one_of(floats, st.text(
    max_size=2), st.none()))
def test_solve_answers_or_raises_a_superr_error(x0, p0, us, delta):
    answers_or_superr_error(SOLVER.solve, x0, p0, us=us, delta=0.5 if delta is None else delta)


@SETTINGS
@given(Sx=anything(near), Sp=anything(near), SQ=anything(near),
       delta=st.floats(1e-4, 0.5))
def test_covariances_answer_or_raise_a_superr_error(Sx, Sp, SQ, delta):
    def run():
        srcs = [StateEstimate(Sx), Parameters(Sp), ProcessNoise(SQ)]
        return SOLVER.solve([0.0, 0.1], sources=srcs, delta=delta)

    plan = answers_or_superr_error(run)
    if plan is not None and plan.Sx is not None:
        assert np.all(np.isfinite(plan.Sx))


@SETTINGS
@given(N=st.one_of(st.integers(-3, 30), floats, st.booleans(), st.text(max_size=2)),
       dt=st.one_of(floats, st.integers(-2, 2), st.text(max_size=2), st.none()))
def test_horizon_and_time_step_answer_or_raise(N, dt):
    def run():
        pb = superr.ShootingProblem(LinearToyModel(dt), N, QuadraticCost(R=1.0, QT=10.0),
                                    [InputBounds(-6.0, 6.0)])
        return superr.Solver(pb, max_iter=3).solve([0.0, 0.1])

    answers_or_superr_error(run)


@pytest.fixture(scope="module")
def mpc():
    return superr.MPC(toy(), [StateEstimate(1e-4), Parameters(1e-3)], delta=0.1)


@SETTINGS
@given(x=st.one_of(anything(near), hnp.arrays(np.float64, 2, elements=st.floats(-1e13, 1e13))),
       Sx=anything(near), p=anything(near), Sp=anything(near),
       dt=st.one_of(st.floats(0.0, 0.05), floats))
def test_mpc_step_commands_stay_in_bounds(mpc, x, Sx, p, Sp, dt):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            r = mpc.step(superr.Estimate(x=x, Sx=Sx, p=p, Sp=Sp), t=mpc.t + dt)
        except superr.SuperrError:
            r = None
    if r is not None:
        assert r.u.shape == (2,) and np.all(np.isfinite(r.u))
        assert np.all(np.abs(r.u) <= 6.0), (r.u, r.status)
    good = mpc.step(superr.Estimate(x=[0.0, 0.1]))  # a bad estimate never sticks
    assert np.all(np.abs(good.u) <= 6.0)


@given(u=hnp.arrays(np.float64, 4, elements=st.one_of(
    st.floats(allow_nan=True, allow_infinity=True), st.sampled_from([960.0, 6000.0, -0.0]))),
    one_sided=st.booleans())
@settings(max_examples=200, deadline=None, derandomize=True, database=None)
def test_command_projection_compiled_equals_numpy(u, one_sided):
    """The MPC's command (SENDCOMMAND): the compiled projection gives the NumPy reference's
    command and verdict on any vector, NaN and ±inf included, with two- or one-sided bounds,
    and the command is finite and within the bounds."""
    from superr import kernels
    from superr.experiments.closed_loop import build_mpc

    mpc = _COMMAND_MPC.get(one_sided)
    if mpc is None:
        mpc = _COMMAND_MPC[one_sided] = build_mpc("D-MPC", [], N=4, dt=0.025, control_dt=0.025,
                                                  delta=0.5, Sp=5e-4 * np.eye(4))
        if one_sided:
            mpc.u_upper = np.full(4, np.inf)
            mpc._u_safe = np.clip(np.zeros(4), mpc.u_lower, mpc.u_upper)
    with kernels.use_kernels("numpy"):
        ref, ref_changed = mpc._command(u)
    with kernels.use_kernels("numba"):
        got, changed = mpc._command(u)
    assert np.array_equal(got, ref) and changed == ref_changed
    assert np.all(np.isfinite(got)) and np.all(got >= mpc.u_lower) and np.all(got <= mpc.u_upper)


_COMMAND_MPC: dict = {}
