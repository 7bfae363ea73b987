"""The compiled kernels (numba) against the NumPy reference path, to 1e-9.

Every model (toy, quadrotor, the example diff drive), every source (StateEstimate,
Parameters, ProcessNoise, ObstacleEstimate, the superr-wind plugin's WindGust if
installed), every constraint (HalfSpace, InputBounds, SphereObstacle, CylinderWall), the
QP fill of hard and soft structures, a full SQP solve and 20 MPC steps: each is evaluated
once with ``kernels="numpy"`` and once with ``kernels="numba"`` and compared.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

import superr
from superr import kernels
from superr.actions import LinearToyModel, QuadrotorModel
from superr.constraints import CylinderWall, HalfSpace, InputBounds, SphereObstacle
from superr.costs import QuadraticCost
from superr.gains import active_input_rows, compute_gains
from superr.qp import QPStructure
from superr.sensitivity import (
    compute_pi_theta,
    compute_psi,
    pi_theta_covariance,
    propagate,
    propagate_covariance,
    propagate_noise,
    sandwich,
)
from superr.uncertainty import ObstacleEstimate, Parameters, ProcessNoise, StateEstimate

pytestmark = pytest.mark.skipif(not kernels.numba_available(), reason="numba not installed")

TOL = 1e-9
EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def _close(a, b, tol=TOL):
    """Equal to ``tol`` relative to the array's scale (absolute below 1)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    assert a.shape == b.shape
    scale = max(1.0, float(np.max(np.abs(a), initial=0.0)))
    err = float(np.max(np.abs(a - b), initial=0.0))
    assert err <= tol * scale, f"max difference {err:.3g} (scale {scale:.3g})"


def both(fn):
    """``(fn() under numpy, fn() under numba)``."""
    with kernels.use_kernels("numpy"):
        ref = fn()
    with kernels.use_kernels("numba"):
        fast = fn()
    return ref, fast


def _diff_drive():
    spec = importlib.util.spec_from_file_location("superr_example_diff_drive_k",
                                                  EXAMPLES / "diff_drive.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _quad_states(model, rng, n):
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    xs = np.hstack([rng.normal(size=(n, 3)), 0.5 * rng.normal(size=(n, 3)), q,
                    0.8 * rng.normal(size=(n, 3))])
    us = model.differential.hover_input(1.1) + 150.0 * rng.normal(size=(n, 4))
    return xs, us


# -- the switch ---------------------------------------------------------------------------------
def test_switch_names_and_restores():
    before = kernels.get_kernels()
    with kernels.use_kernels("numpy"):
        assert kernels.get_kernels() == "numpy" and kernels.fast() is None
        with kernels.use_kernels("numba"):
            assert kernels.fast() is not None
        assert kernels.get_kernels() == "numpy"
    assert kernels.get_kernels() == before
    with pytest.raises(superr.InputError, match="kernels"):
        kernels.set_kernels("fortran")


# -- models and the state manifold ----------------------------------------------------------------
def test_quadrotor_rk4_batch():
    rng = np.random.default_rng(0)
    m = QuadrotorModel(0.025)
    xs, us = _quad_states(m, rng, 9)
    p = np.array([1.1, 0.01, -0.02, 0.015])

    def run():
        b = m.create_batch_data(9)
        m.calc_diff_batch(b, xs, us, p)
        c = m.create_batch_data(9)
        m.calc_batch(c, xs, us, p)
        return b.xnext.copy(), b.Fx.copy(), b.Fu.copy(), b.Fp.copy(), c.xnext.copy()

    for a, b in zip(*both(run), strict=False):
        _close(a, b)


def test_quadrotor_state_helpers():
    """Integrate, difference, their Jacobians, the shift's interpolation and the cost model."""
    rng = np.random.default_rng(1)
    m = QuadrotorModel(0.025)
    S = m.state
    x0, _ = _quad_states(m, rng, 7)
    x1, _ = _quad_states(m, rng, 7)
    dx = 0.3 * rng.normal(size=(7, 12))
    W = np.broadcast_to(np.diag(rng.uniform(0.1, 2.0, 12)), (7, 12, 12)).copy()
    cost_data = QuadraticCost(Q=np.diag(W[0]), QT=np.diag(W[0])).create_data(m, 6)
    cost_data.set_reference(x_ref=x0)
    j = np.array([0, 1, 1, 2, 4, 5, 6])  # a shift's gather: repeated knots, the last one held
    j1, a = np.minimum(j + 1, 6), rng.uniform(0.0, 1.0, (7, 1))

    def run():
        out = [S.integrate_batch(x0, dx), S.difference_batch(x0, x1), *S.Jdifference_batch(x0, x1),
               S.integrate(x0[0], dx[0]), S.difference(x0[0], x1[0]),
               S.interpolate_batch(x0, j, j1, a)]
        gx, gu, Hxx, _ = QuadraticCost().quadratic(cost_data, x1, np.zeros((6, 4)))
        return out + [gx, Hxx, cost_data.cost.value(cost_data, x1, np.zeros((6, 4)))]

    for a, b in zip(*both(run), strict=False):
        _close(a, b)


@pytest.mark.parametrize("name", ["toy", "quadrotor", "diff_drive"])
def test_every_model_through_the_pipeline(name):
    """Linearise, gains, Ψ/Π/Θ, noise and sandwiches of one random plan of each model."""
    rng = np.random.default_rng(2)
    N = 6
    if name == "toy":
        m = LinearToyModel(0.01)
        xs, us = rng.normal(size=(N + 1, 2)), 3.0 * rng.normal(size=(N, 2))
    elif name == "quadrotor":
        m = QuadrotorModel(0.025)
        xs, us = _quad_states(m, rng, N + 1)
        us = us[:N]
    else:
        m = _diff_drive().make_model()
        xs = rng.normal(size=(N + 1, m.nx))
        us = 5.0 * rng.normal(size=(N, m.nu))
    p = m.p_nominal * (1.0 + 0.05 * rng.normal(size=m.npar))
    pb = superr.ShootingProblem(m, N, QuadraticCost(Q=1.0, R=0.1, QT=10.0))

    def run():
        lin = pb.linearize(xs, us, p)
        K = compute_gains(lin.Fx, lin.Fu, lin.Hxx, lin.Huu)
        psi = compute_psi(lin.Fx)
        Pi, Th = compute_pi_theta(lin.Fx, lin.Fu, lin.Fp, K)
        Pi0, Th0 = compute_pi_theta(lin.Fx, lin.Fu, lin.Fp)
        S = np.diag(rng.uniform(0.5, 1.5, m.ndx))
        Sp = np.diag(rng.uniform(0.5, 1.5, m.npar))
        return [lin.Fx, lin.Fu, lin.Fp, lin.gaps, lin.gx, lin.Hxx, K, psi, Pi, Th, Pi0, Th0,
                propagate_noise(lin.Fx, S), sandwich(psi, S), sandwich(Th, np.eye(m.npar)),
                propagate_covariance(lin.Fx, S), propagate_covariance(lin.Fx, S, 0.1 * S),
                *pi_theta_covariance(lin.Fx, lin.Fu, lin.Fp, K, Sp),
                *pi_theta_covariance(lin.Fx, lin.Fu, lin.Fp, None, Sp)]

    rng_state = rng.bit_generator.state
    with kernels.use_kernels("numpy"):  # the reference (the default would be numba twice)
        ref = run()
    rng.bit_generator.state = rng_state
    with kernels.use_kernels("numba"):
        fast = run()
    for a, b in zip(ref, fast, strict=False):
        _close(a, b)


# -- gains with active rows, the public recursion ------------------------------------------------
def test_gains_with_active_rows():
    rng = np.random.default_rng(3)
    N, n, nu = 8, 5, 3
    Fx = np.eye(n) + 0.1 * rng.normal(size=(N, n, n))
    Fu = rng.normal(size=(N, n, nu))
    Hxx = np.broadcast_to(np.eye(n), (N + 1, n, n)).copy()
    Huu = np.broadcast_to(0.1 * np.eye(nu), (N, nu, nu))  # a read-only view, as costs give
    active = [None] * N
    active[2] = (np.zeros((1, n)), np.eye(nu)[:1])
    active[5] = (rng.normal(size=(2, n)), np.eye(nu)[[0, 2]])
    a, b = both(lambda: compute_gains(Fx, Fu, Hxx, Huu, active))
    _close(a, b)
    # a rank-deficient active set (one row twice): the least-squares answer, as the reference
    row = (rng.normal(size=(1, n)), np.eye(nu)[1:2])
    active[3] = (np.vstack([row[0]] * 2), np.vstack([row[1]] * 2))
    a, b = both(lambda: compute_gains(Fx, Fu, Hxx, Huu, active))
    assert np.isfinite(b).all()
    _close(a, b)


@pytest.mark.parametrize("case", ["open", "closed", "held", "initial"])
def test_propagate(case):
    rng = np.random.default_rng(4)
    N, n, nu, m = 7, 6, 2, 3
    Fx = np.eye(n) + 0.1 * rng.normal(size=(N, n, n))
    Fu, K = rng.normal(size=(N, n, nu)), rng.normal(size=(N, nu, n))
    B = rng.normal(size=(N, n, m))
    kw = {"open": dict(forcing=B), "closed": dict(forcing=B, Fu=Fu, K=K),
          "held": dict(forcing=B[0], Fu=Fu, K=K),
          "initial": dict(initial=rng.normal(size=(n, m)), Fu=Fu, K=K)}[case]
    (G, Gu), (G2, Gu2) = both(lambda: propagate(Fx, **kw))
    _close(G, G2)
    if Gu is not None:
        _close(Gu, Gu2)


# -- every source and constraint: contributions, back-offs, the QP ------------------------------
def _quad_problem(N=8):
    m = QuadrotorModel(0.025)
    walls = [CylinderWall([1.0, 1.0], 0.55, side="outside", name="inner"),
             CylinderWall([1.0, 1.0], 1.65, side="inside", name="outer")]
    sphere = SphereObstacle([0.6, 0.3, 1.0], 0.3, robot_radius=0.2, name="ball")
    cons = [*walls, sphere, HalfSpace([0, 0, 1], 2.0, indices=[0, 1, 2], name="ceiling"),
            InputBounds(m.u_min, m.u_max, name="rotors")]
    W = np.diag([10.0] * 3 + [0.6] * 3 + [0.01, 0.01, 0.5] + [0.01] * 3)
    x_ref = np.zeros(13)
    x_ref[:3], x_ref[6] = (0.0, 0.0, 1.0), 1.0
    cost = QuadraticCost(Q=W, R=1e-6, QT=W, x_ref=x_ref, u_ref=m.hover_input())
    pb = superr.ShootingProblem(m, N, cost, cons)
    return pb, sphere, walls


def _sources(pb, sphere, walls):
    out = [StateEstimate(1e-4), Parameters(5e-4 * np.eye(4)), ProcessNoise(1e-6),
           ProcessNoise(1e-6, propagate=False),
           ObstacleEstimate(sphere, covs=4e-3), ObstacleEstimate(walls[0], covs=1e-3)]
    try:
        from superr_wind import WindGust
    except ImportError:
        pass
    else:
        out.append(WindGust(0.3))
    return out


def _quad_plan(pb, rng):
    m, N = pb.model, pb.N
    x0 = np.zeros(13)
    x0[:3], x0[6] = (0.05, -0.02, 1.0), 1.0
    us = m.hover_input() + 100.0 * rng.normal(size=(N, 4))
    us[3, 1] = m.u_max[1] + 50.0  # one rotor past its bound: an active row
    return x0, pb.rollout(x0, us), us


def test_every_source_and_constraint():
    rng = np.random.default_rng(5)
    pb, sphere, walls = _quad_problem()
    solver = superr.Solver(pb, feedback=True)
    bound = solver.bind(_sources(pb, sphere, walls))
    solver.prepare(bound)
    x0, xs, us = _quad_plan(pb, rng)
    p = pb.model.p_nominal.copy()
    st = solver.structure
    soft_all = solver.soft("all")[0]

    def run():
        lin = solver.linearize(xs, us, p)
        duals = [np.abs(rng_fixed.normal(size=cv.g.shape)) for cv in lin.cons]
        act = active_input_rows(pb, lin, duals, tol=0.5)
        assert int(act.ptr[-1]) > 0  # some input rows active
        K = compute_gains(lin.Fx, lin.Fu, lin.Hxx, lin.Huu, act)
        unc = solver.uncertainty(lin, bound, 0.05, K)
        out = [K, unc.Sx, unc.Su, *unc.backoffs,
               *[v for c in unc.contributions.values() for v in (c.Sx, c.Su, *c.Se.values())
                 if v is not None]]
        for s in (st, soft_all):
            P, q, A, b, G, h = solver.build_qp(s, lin, x0, unc.backoffs).matrices()
            out += [P.toarray(), q.copy(), A.toarray(), b.copy(), G.toarray(), h.copy()]
        return out

    rng_fixed = np.random.default_rng(6)
    with kernels.use_kernels("numpy"):  # the reference (the default would be numba twice)
        ref = run()
    rng_fixed = np.random.default_rng(6)
    with kernels.use_kernels("numba"):
        fast = run()
    assert len(ref) == len(fast)
    for a, b in zip(ref, fast, strict=False):
        _close(a, b)


def test_fill_matrices_identical_after_switching():
    """The compiled fill writes the same CSC data as the reference, in any order of use."""
    rng = np.random.default_rng(7)
    pb, sphere, walls = _quad_problem(5)
    st = QPStructure(pb, soft="all")
    x0, xs, us = _quad_plan(pb, rng)
    lin = pb.linearize(xs, us, pb.model.p_nominal)
    betas = [np.abs(rng.normal(size=cv.g.shape)) for cv in lin.cons]
    with kernels.use_kernels("numba"):
        fast = [m.copy() for m in st.fill(lin, np.zeros(12), betas, reg=1e-6)]
    with kernels.use_kernels("numpy"):
        ref = [m.copy() for m in st.fill(lin, np.zeros(12), betas, reg=1e-6)]
    for a, b in zip(ref, fast, strict=False):
        a, b = (a.toarray(), b.toarray()) if hasattr(a, "toarray") else (a, b)
        np.testing.assert_array_equal(a, b)


# -- whole solves --------------------------------------------------------------------------------
def test_toy_sqp_solve_same_plan():
    from superr.experiments import toy

    def run():
        problem, solver, sources, x0 = toy.build()
        det = solver.solve(x0)
        rob = solver.solve(x0, sources=sources, delta=0.1, xs=det.xs, us=det.us)
        return [det.xs, det.us, rob.xs, rob.us, rob.Sx, *rob.backoffs], rob.iterations

    (ref, it_ref), (fast, it_fast) = both(run)
    assert it_ref == it_fast
    for a, b in zip(ref, fast, strict=False):
        _close(a, b)


def test_diff_drive_sqp_solve_same_plan():
    dd = _diff_drive()

    def run():
        problem, solver, sources = dd.build()
        plan = solver.solve(dd.X0, sources=sources, delta=0.05, max_iter=15)
        return [plan.xs, plan.us, *plan.backoffs]

    for a, b in zip(*both(run), strict=False):
        _close(a, b)


def test_twenty_mpc_steps_same_plans():
    from superr.experiments import racetrack as rt
    from superr.experiments.closed_loop import build_mpc, hover_state
    from superr.sim import ClosedLoop, PerfectEstimator, Plant

    def run():
        mpc = build_mpc("SuperR-MPC", rt.walls(), N=10, dt=0.025, control_dt=0.01,
                        delta=0.02, Sp=5e-4 * np.eye(4))
        plant = Plant(QuadrotorModel(0.01), hover_state([0, 0, 1]), np.array([1.1, 0.0, 0.01,
                                                                                0.0]))
        est = PerfectEstimator(plant, Sx=1e-4 * np.eye(12), p=mpc.problem.model.p_nominal)
        loop = ClosedLoop(plant, est, mpc, reference=rt.make_reference(10, 0.025))
        plans = []
        loop.hooks = (_Collect(plans),)
        loop.run(20)
        return plans

    ref, fast = both(run)
    assert len(ref) == len(fast) == 20
    for a, b in zip(ref, fast, strict=False):
        assert a[0] == b[0]  # same status
        for x, y in zip(a[1:], b[1:], strict=False):
            _close(x, y)


class _Collect:
    def __init__(self, out):
        self.out = out

    def step(self, loop, info):
        r = info.result
        self.out.append((r.status, r.u, r.xs, r.us, *r.backoffs))


def test_bench_rows_have_first_call_ms():
    """``superr bench`` rows: the same keys as before plus ``first_call_ms`` (no timing
    assertion), phases with an explicit ``other``."""
    from superr import bench

    for r in (bench.bench_toy(repeats=2), bench.bench_quadrotor(repeats=2, Ns=(8,)),
              bench.bench_obstacle(repeats=2, counts=(1,))):
        assert r["kernels"] in ("numpy", "numba")
        for row in r["rows"]:
            assert {"method", "median_ms", "p90_ms", "phases_ms", "first_call_ms"} <= set(row)
            assert row["first_call_ms"] > 0 and "other" in row["phases_ms"]
        assert "first" in bench.format_rows(r)
    # one SQP iteration of each single solve: the iterate loop's share, per iteration (no
    # timing assertion: only that it is part of the solve and printed)
    toy_rows = bench.bench_toy(repeats=2)["rows"]
    for row in toy_rows[:2]:
        assert 0 < row["sqp_iteration_ms"] * row["iterations"] <= 1.5 * row["p90_ms"] + 1.0
        assert f"{row['iterations']} SQP iterations" in row["notes"]
    assert "sqp_iteration_ms" not in toy_rows[2]


@pytest.mark.parametrize("kind", ["numpy", "numba"])
def test_fused_covariances_match_their_definitions(kind):
    """The recursion ``F Σ Fᵀ`` is ``Ψ Σ Ψᵀ`` and the fused Π/Θ call is Π, Θ and their
    sandwiches, on either path, to rounding; sandwiches are symmetric (both branches)."""
    rng = np.random.default_rng(11)
    N, n, nu, npar = 9, 12, 4, 4
    Fx = np.eye(n) + 0.2 * rng.normal(size=(N, n, n))
    Fu, Fp = rng.normal(size=(N, n, nu)), rng.normal(size=(N, n, npar))
    K = 0.3 * rng.normal(size=(N, nu, n))
    A = rng.normal(size=(n, n))
    S, Sp = A @ A.T, np.diag(rng.uniform(0.5, 2.0, npar))
    with kernels.use_kernels(kind):
        psi = compute_psi(Fx)
        _close(propagate_covariance(Fx, S), np.matmul(np.matmul(psi, S), psi.transpose(0, 2, 1)))
        _close(propagate_covariance(Fx, None, S), propagate_noise(Fx, S))
        for gains in (K, None):
            Pi, Th, Sx, Su = pi_theta_covariance(Fx, Fu, Fp, gains, Sp)
            Pi0, Th0 = compute_pi_theta(Fx, Fu, Fp, gains)
            for a, b in ((Pi, Pi0), (Th, Th0), (Sx, Pi0 @ Sp @ Pi0.transpose(0, 2, 1)),
                         (Su, Th0 @ Sp @ Th0.transpose(0, 2, 1))):
                _close(a, b)
        for M, W in ((psi, S), (Pi0, Sp), (Th0, Sp)):
            out = sandwich(M, W)
            _close(out, np.matmul(np.matmul(M, W), M.transpose(0, 2, 1)))
            _close(out, out.transpose(0, 2, 1), 1e-12)


def test_wrong_shapes_raise_as_in_numpy():
    """Mismatched shapes never reach a kernel (no silent out-of-bounds reads): NumPy runs
    and raises its own error, as on the reference path."""
    rng = np.random.default_rng(8)
    with kernels.use_kernels("numba"):
        with pytest.raises(ValueError):
            sandwich(rng.normal(size=(3, 4, 5)), np.eye(4))
        with pytest.raises(ValueError):
            propagate_noise(np.tile(np.eye(3), (4, 1, 1)), np.eye(2))
        with pytest.raises((ValueError, IndexError)):
            compute_gains(np.tile(np.eye(3), (4, 1, 1)), np.ones((4, 3, 2)),
                          np.tile(np.eye(2), (5, 1, 1)), np.tile(np.eye(2), (4, 1, 1)))


def test_back_offs_knots_out_of_range_raise():
    from superr.constraints.base import ConstraintValues
    from superr.tightening import constraint_back_offs

    cv = ConstraintValues(g=np.zeros((2, 1)), Gx=np.ones((2, 1, 3)))
    c = HalfSpace([1.0, 0.0, 0.0], 1.0)
    for name in ("numpy", "numba"):
        with kernels.use_kernels(name), pytest.raises(IndexError):
            constraint_back_offs([cv], [np.array([1, 7])], [c], np.ones((4, 3, 3)), None, {},
                                 0.1)


def test_constant_jacobian_and_known_factor():
    """InputBounds' constant Gu is a contiguous read-only tile with the broadcast's values;
    the back-offs' δ table gives chance_factor's value."""
    from superr.constraints import InputBounds
    from superr.constraints.base import ConstraintData
    from superr.tightening import _known_factor, chance_factor

    c = InputBounds(-1.0, 1.0)

    class _M:
        nu, ndx, dt = 2, 3, 0.1

    d = c.create_data(_M(), 5)
    assert isinstance(d, ConstraintData)
    G = d.constant("Gu", d.Gu)
    K = len(d.knots)
    assert G.flags.c_contiguous and not G.flags.writeable and K > 1
    np.testing.assert_array_equal(G, np.broadcast_to(d.Gu, (K,) + d.Gu.shape))
    assert d.constant("Gu", d.Gu) is G
    for delta in (0.02, 0.1, 0.5):
        assert _known_factor(delta) == chance_factor(delta)
        assert _known_factor(delta) == chance_factor(delta)


def test_diagonal_range_and_first_failing_match_the_reference():
    """The contributions' value check: the compiled one-pass range (smallest / largest
    diagonal, finiteness from the exponent bits) equals the NumPy reductions, and the stack
    ``first_failing`` names is the first the reference rejects."""
    from superr.uncertainty.total import diagonal_range

    rng = np.random.default_rng(5)
    stacks = [np.abs(rng.normal(size=(21, 12, 12))), np.abs(rng.normal(size=(20, 4, 4))),
              np.zeros((3, 2, 2)), np.abs(rng.normal(size=(5, 1, 1)))]
    for bad in (np.nan, np.inf, -np.inf, -1e300):
        S = np.abs(rng.normal(size=(6, 3, 3)))
        S[2, 0, 1] = bad
        stacks.append(S)
    S = np.abs(rng.normal(size=(6, 3, 3)))
    S[4, 1, 1] = -1e-14  # within the tolerance
    stacks.append(S)
    for S in stacks:
        with kernels.use_kernels("numpy"):
            ref = diagonal_range(S)
        with kernels.use_kernels("numba"):
            got = diagonal_range(S)
        assert got[2] == ref[2]
        _close(got[:2], ref[:2])

    def reference(group):
        for t, S in enumerate(group):
            lo, hi, ok = diagonal_range(S)
            if not ok or (lo < 0.0 and lo < -1e-12 * max(1.0, hi, -lo)):
                return t
        return -1

    from superr.kernels.compiled import first_failing

    for group in (stacks[:4], stacks[4:], stacks[:1] + stacks[-1:], stacks[1:2] + stacks[5:],
                  [rng.normal(size=(20, 4, 4))] + stacks[:2]):
        with kernels.use_kernels("numpy"):
            assert first_failing(tuple(group)) == reference(group)
    assert first_failing(tuple(stacks[:4])) == -1 and first_failing(tuple(stacks[4:])) == 0


def test_step_size_matches_the_reference():
    """The SQP step's relative size: the compiled pass equals the NumPy reductions, on a
    vector state (relative to |x|) and on the quadrotor's manifold (absolute state step)."""
    from superr.solver import _step_size

    rng = np.random.default_rng(9)
    for state in (LinearToyModel().state, QuadrotorModel(0.025).state):
        xs, us = rng.normal(size=(11, state.nx)), rng.normal(size=(10, 3))
        dxs, dus = rng.normal(size=(11, state.ndx)), rng.normal(size=(10, 3))
        for scale in (1.0, 0.0):
            with kernels.use_kernels("numpy"):
                ref = _step_size(state, xs, us, scale * dxs, scale * dus)
            with kernels.use_kernels("numba"):
                got = _step_size(state, xs, us, scale * dxs, scale * dus)
            _close(got, ref)
            assert (got == 0.0) == (scale == 0.0)


def test_merit_hinge_sum_is_numpys_to_the_bit():
    """The ℓ1 merit's constraint part: the compiled hinge sum equals NumPy's pairwise
    reductions exactly (the line search compares merits), for sizes below, inside and above
    NumPy's 8- and 128-element blocks, with NaN propagated and mismatched pairs refused."""
    from types import SimpleNamespace

    from superr.solver import Solver

    problem = superr.ShootingProblem(LinearToyModel(), N=4, cost=QuadraticCost())
    solver = Solver(problem, qp="piqp")
    rng = np.random.default_rng(3)
    for sizes in ([(1, 1)], [(3, 2), (5, 1)], [(20, 2), (16, 8), (7, 3)], [(40, 9), (1, 300)]):
        cons = [SimpleNamespace(g=rng.normal(size=s) * 10.0 ** rng.integers(-4, 4))
                for s in sizes]
        betas = [np.abs(rng.normal(size=s)) for s in sizes]
        lin = SimpleNamespace(cons=cons, merit_base=(1.25, 0.5), xs=None, us=None)
        with kernels.use_kernels("numpy"):
            ref = solver.merit(lin, betas, 10.0)
        with kernels.use_kernels("numba"):
            got = solver.merit(lin, betas, 10.0)
        assert got == ref
    cons[0].g[0, 0] = np.nan
    with kernels.use_kernels("numba"):
        assert np.isnan(solver.merit(lin, betas, 10.0))
        with pytest.raises(ValueError):
            solver.merit(lin, betas[:1], 10.0)


def test_quadrotor_shift_matches_the_composition():
    """The MPC's shift with a linearisation: the compiled tail prediction and interpolation
    (StateQuadrotor.shift_batch) equal the reference composition of difference, integrate
    and interpolate, for a fractional and a whole-knot shift."""
    model = QuadrotorModel(0.025)
    problem = superr.ShootingProblem(model, N=6, cost=QuadraticCost(Q=1.0, R=1e-6))
    rng = np.random.default_rng(11)
    S, p = model.state, model.p_nominal
    us = np.full((6, 4), 5000.0) + rng.normal(size=(6, 4)) * 50.0
    xs = problem.rollout(S.integrate(S.zero(), rng.normal(size=12) * 0.1), us, p)
    lin = problem.linearize(xs, us, p)
    xs2 = S.integrate_batch(xs, rng.normal(size=(7, 12)) * 1e-2)
    us2 = us + rng.normal(size=us.shape)
    for fraction in (0.4, 1.0):
        with kernels.use_kernels("numpy"):
            ref = problem.shift(xs2, us2, p, fraction, lin=lin)
        with kernels.use_kernels("numba"):
            got = problem.shift(xs2, us2, p, fraction, lin=lin)
        _close(got[0], ref[0])
        assert np.array_equal(got[1], ref[1])


def test_slp_is_on_only_while_its_kernels_compile():
    """``jit(slp=True)`` switches numba's SLP vectoriser on for that kernel's compile only:
    the global setting is what it was before and after, and an inlined kernel (compiled with
    its caller) cannot ask for it."""
    from numba.core import config

    from superr.kernels import _jit
    from superr.kernels._rows import add_rows

    before = config.SLP_VECTORIZE
    out = np.zeros((1, 8))
    add_rows(out, out, np.ones((1, 2)), np.ones((2, 8)), 2, 8, 1)
    assert np.array_equal(out, np.full((1, 8), 2.0))
    assert config.SLP_VECTORIZE == before == 0
    with pytest.raises(ValueError, match="slp"):
        _jit.jit(lambda x: x, slp=True, inline=True)
