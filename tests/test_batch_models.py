"""Batch-first differential models: the batch form against the per-knot form through both
integrators, the derived forms, and a per-knot-only model in a problem and an MPC."""

from __future__ import annotations

import runpy
from pathlib import Path

import numpy as np
import pytest

import superr
from superr.actions import (
    ActionModelNumDiff,
    DifferentialActionModelAbstract,
    IntegratedActionModelEuler,
    IntegratedActionModelRK4,
    LinearToyDynamics,
    StateVector,
)
from superr.bench import diffdrive as bench_dd
from superr.checks import check_derivatives

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
INTEGRATORS = {"euler": IntegratedActionModelEuler, "rk4": IntegratedActionModelRK4}
BLOCKS = ("xnext", "Fx", "Fu", "Fp")


@pytest.fixture(scope="module")
def example():
    return runpy.run_path(str(EXAMPLES / "diff_drive.py"), run_name="diff_drive_example")


def _diff_drive_points(rng, n):
    xs = np.column_stack([rng.normal(size=(n, 2)), rng.uniform(-np.pi, np.pi, n)])
    return xs, rng.uniform(-15.0, 15.0, size=(n, 2)), np.array([0.05 + 0.005 * rng.normal()])


def _toy_points(rng, n):
    return rng.normal(size=(n, 2)), 3.0 * rng.normal(size=(n, 2)), 0.1 + rng.normal(size=2)


def _per_knot(model, xs, us, p):
    """xnext, Fx, Fu, Fp of ``model.calc_diff`` knot by knot, stacked."""
    d, out = model.create_data(), {k: [] for k in BLOCKS}
    for x, u in zip(xs, us, strict=True):
        model.calc_diff(d, x, u, p)
        for k in BLOCKS:
            out[k].append(getattr(d, k).copy())
    return {k: np.stack(v) for k, v in out.items()}


def _assert_same(b, ref, tol=1e-12):
    for k in BLOCKS:
        np.testing.assert_allclose(getattr(b, k), ref[k], rtol=0, atol=tol, err_msg=k)


def _cases(example):
    """(batch-first dynamics, the same dynamics per knot, points) for the two models."""
    return {"diff_drive": (example["DiffDriveDynamics"](), bench_dd.DiffDrivePerKnot(),
                           _diff_drive_points),
            "toy": (LinearToyDynamics(), LinearToyDynamics(), _toy_points)}


@pytest.mark.parametrize("name", ["diff_drive", "toy"])
@pytest.mark.parametrize("integrator", list(INTEGRATORS))
def test_batch_form_equals_per_knot_form(example, name, integrator):
    """One batched call over 21 knots gives what the per-knot model gives knot by knot, to
    1e-12; so do the batch-first model's derived per-knot methods and its calc_batch."""
    batch_dyn, knot_dyn, points = _cases(example)[name]
    make = INTEGRATORS[integrator]
    fast, slow = make(batch_dyn, 0.1), make(knot_dyn, 0.1)
    xs, us, p = points(np.random.default_rng(7), 21)
    ref = _per_knot(slow, xs, us, p)
    assert np.abs(ref["Fp"]).max() > 1e-3 and np.abs(ref["Fx"] - np.eye(len(xs[0]))).max() > 1e-3
    b = fast.create_batch_data(21)
    b.Fx[:] = b.Fu[:] = b.Fp[:] = np.nan
    fast.calc_diff_batch(b, xs, us, p)
    _assert_same(b, ref)
    _assert_same(type("D", (), _per_knot(fast, xs, us, p)), ref)  # derived per-knot form
    c = fast.create_batch_data(21)
    fast.calc_batch(c, xs, us, p)
    np.testing.assert_allclose(c.xnext, ref["xnext"], rtol=0, atol=1e-12)
    slow_b = slow.create_batch_data(21)  # the per-knot model through the batched chain
    slow.calc_diff_batch(slow_b, xs, us, p)
    _assert_same(slow_b, ref)


def test_the_bench_model_is_the_example_model(example):
    xs, us, p = _diff_drive_points(np.random.default_rng(2), 9)
    for make in INTEGRATORS.values():
        a, b = make(example["DiffDriveDynamics"](), 0.1), make(bench_dd.DiffDriveDynamics(), 0.1)
        ba, bb = a.create_batch_data(9), b.create_batch_data(9)
        a.calc_diff_batch(ba, xs, us, p)
        b.calc_diff_batch(bb, xs, us, p)
        for k in BLOCKS:
            np.testing.assert_array_equal(getattr(ba, k), getattr(bb, k), err_msg=k)


@pytest.mark.parametrize("integrator", list(INTEGRATORS))
def test_check_derivatives_on_the_batch_first_diff_drive(example, integrator):
    model = INTEGRATORS[integrator](example["DiffDriveDynamics"](), 0.1)
    xs, us, p = _diff_drive_points(np.random.default_rng(3), 5)
    for x, u in zip(xs, us, strict=True):
        report = check_derivatives(model, x, u, p)
        assert report.ok, str(report)


def test_rk4_on_a_manifold_chains_jintegrate_batch():
    """The generic batched RK4 on SO(3) (the quadrotor's dynamics per knot, its state's
    Jintegrate_batch) against the per-knot RK4, and Jintegrate_batch against Jintegrate."""
    from superr.actions.quadrotor import QuadrotorDynamics

    model = IntegratedActionModelRK4(QuadrotorDynamics(), 0.02)
    rng = np.random.default_rng(4)
    q = rng.normal(size=(5, 4))
    xs = np.column_stack([rng.normal(size=(5, 6)), q / np.linalg.norm(q, axis=1)[:, None],
                          0.8 * rng.normal(size=(5, 3))])
    us = model.differential.hover_input() + 150.0 * rng.normal(size=(5, 4))
    p = np.array([1.1, 0.01, -0.02, 0.015])
    b = model.create_batch_data(5)
    model.calc_diff_batch(b, xs, us, p)
    _assert_same(b, _per_knot(model, xs, us, p), tol=1e-10)
    dxs = 0.3 * rng.normal(size=(5, 12))
    for S, x, d in ((model.state, xs, dxs), (StateVector(3), xs[:, :3], dxs[:, :3])):
        Jx, Jd = S.Jintegrate_batch(x, d)
        for k in range(5):
            jx, jd = S.Jintegrate(x[k], d[k])
            np.testing.assert_allclose(Jx[k], jx, atol=1e-14)
            np.testing.assert_allclose(Jd[k], jd, atol=1e-14)


def test_a_per_knot_only_model_solves_like_the_batch_first_one(example):
    """The same problem built on the per-knot and on the batch-first diff drive: the same
    D-TO and SuperR-TO plans (the per-knot model is looped over, nothing else changes)."""
    from superr.constraints import InputBounds, SphereObstacle
    from superr.costs import QuadraticCost
    from superr.uncertainty import ObstacleEstimate, Parameters

    plans = []
    for dyn in (bench_dd.DiffDrivePerKnot(), example["DiffDriveDynamics"]()):
        obstacle = SphereObstacle([1.0, 0.04], 0.2, robot_radius=0.15, position=(0, 1))
        cost = QuadraticCost(Q=[0.0, 0.0, 1.0], R=0.03, QT=[300.0, 300.0, 1.0],
                             x_ref=[2.0, 0.0, 0.0], u_ref=[10.0, 10.0])
        problem = superr.ShootingProblem(IntegratedActionModelRK4(dyn, 0.1), 40, cost,
                                         [obstacle, InputBounds(-13.0, 13.0)])
        solver = superr.Solver(problem)
        det = solver.solve(np.zeros(3))
        rob = solver.solve(np.zeros(3), sources=[Parameters(4e-6),
                                                 ObstacleEstimate(obstacle, covs=9e-4)],
                           delta=0.05, xs=det.xs, us=det.us)
        assert det.status == rob.status == "solved"
        plans.append((det, rob))
    for a, b in zip(*plans, strict=True):
        np.testing.assert_allclose(a.xs, b.xs, atol=1e-8)
        np.testing.assert_allclose(a.us, b.us, atol=1e-7)
    np.testing.assert_allclose(plans[0][1].Sx, plans[1][1].Sx, rtol=1e-7, atol=1e-14)


def test_the_bench_loop_runs_the_same_in_every_form():
    """One episode of the bench's SuperR-MPC in each form of the model: the same commands,
    and the robot passes the obstacle with a margin."""
    class Record:
        def __init__(self):
            self.u, self.x = [], []

        def step(self, loop, info):
            self.u.append(info.u.copy())
            self.x.append(info.x_true.copy())

    runs = []
    for form in bench_dd.FORMS:
        loop = bench_dd.build_loop(form, "SuperR-MPC", 10)
        rec = Record()
        loop.hooks = (rec,)
        assert loop.run(60).completed
        runs.append((np.array(rec.u), np.array(rec.x)))
    for u, _ in runs[1:]:
        np.testing.assert_allclose(u, runs[0][0], atol=1e-7)
    xy = runs[0][1][:, :2]
    assert xy[-1, 0] > 1.2  # past the obstacle at x = 1.0 after 3 s
    assert np.min(np.linalg.norm(xy - bench_dd.OBSTACLE, axis=1)) > 0.35  # 0.2 + 0.15
    r = bench_dd.bench_diffdrive(repeats=3, warmup=1, forms=("batch-first",))
    assert [row["method"] for row in r["rows"]] == ["D-MPC (batch-first)",
                                                     "SuperR-MPC (batch-first)"]
    for row in r["rows"]:
        assert set(row["phases_ms"]) == {"derivatives", "gains", "sensitivities", "qp_build",
                                         "qp_solve", "other"}
        assert row["p90_ms"] >= row["median_ms"] > 0


# -- which form a class gets ----------------------------------------------------------------
class Cart(DifferentialActionModelAbstract):
    """Batch-first: ẋ = [v, (u - c v) / m], p = [m, c]."""

    def __init__(self):
        super().__init__(2, nu=1, npar=2, p_nominal=[2.0, 0.5])

    def calc_batch(self, bdata, xs, us, p):
        bdata.xdot[:, 0], bdata.xdot[:, 1] = xs[:, 1], (us[:, 0] - p[1] * xs[:, 1]) / p[0]

    def calc_diff_batch(self, bdata, xs, us, p):
        self.calc_batch(bdata, xs, us, p)
        m, c = p
        bdata.fx = ((0.0, 1.0), (0.0, -c / m))  # assigned: copied into the stack J
        bdata.fu[:, 1, 0] = 1.0 / m
        bdata.fp[:, 1, 0] = -(us[:, 0] - c * xs[:, 1]) / m**2
        bdata.fp[:, 1, 1] = -xs[:, 1] / m


class CartNoMassDerivative(Cart):
    """A per-knot override of a batch-first model: its batch form must loop over it."""

    def calc_diff(self, data, x, u, p):
        super().calc_diff(data, x, u, p)
        data.fp[1, 0] = 0.0


def test_each_form_is_derived_from_the_one_a_class_defines():
    rng = np.random.default_rng(5)
    xs, us, p = rng.normal(size=(6, 2)), rng.normal(size=(6, 1)), np.array([2.2, 0.4])
    for make in INTEGRATORS.values():
        model = make(Cart(), 0.05)
        assert check_derivatives(model, xs[0], us[0], p).ok
        num = ActionModelNumDiff(model)
        b = model.create_batch_data(6)
        model.calc_diff_batch(b, xs, us, p)
        d = num.create_data()
        for k in range(6):
            num.calc_diff(d, xs[k], us[k], p)
            np.testing.assert_allclose(b.Fx[k], d.Fx, atol=1e-7)
            np.testing.assert_allclose(b.Fp[k], d.Fp, atol=1e-7)
        broken = make(CartNoMassDerivative(), 0.05)
        assert check_derivatives(broken, xs[0], us[0], p).failed == ("Fp",)
        bb = broken.create_batch_data(6)
        broken.calc_diff_batch(bb, xs, us, p)  # loops over the override, no recursion
        _assert_same(bb, _per_knot(broken, xs, us, p))
        assert not np.allclose(bb.Fp, b.Fp)
        few = model.create_batch_data(9)  # fewer rows than the buffers: the leading ones
        few.xnext[:] = np.nan
        model.calc_batch(few, xs, us, p)
        np.testing.assert_allclose(few.xnext[:6], b.xnext, atol=1e-15)
        assert np.isnan(few.xnext[6:]).all()


def test_an_integrated_subclass_overriding_calc_diff_gets_a_looping_batch():
    class Scaled(IntegratedActionModelEuler):
        def calc_diff(self, data, x, u, p):
            super().calc_diff(data, x, u, p)
            data.Fu *= 2.0

    rng = np.random.default_rng(6)
    xs, us, p = rng.normal(size=(4, 2)), rng.normal(size=(4, 1)), np.array([2.0, 0.5])
    model = Scaled(Cart(), 0.05)
    b = model.create_batch_data(4)
    model.calc_diff_batch(b, xs, us, p)
    _assert_same(b, _per_knot(model, xs, us, p))
    plain = IntegratedActionModelEuler(Cart(), 0.05)
    np.testing.assert_allclose(b.Fu, 2.0 * _per_knot(plain, xs, us, p)["Fu"])


def test_a_model_with_neither_form_cannot_be_made():
    class Nothing(DifferentialActionModelAbstract):
        pass

    with pytest.raises(TypeError, match="calc"):
        Nothing(2, nu=1, npar=0)
