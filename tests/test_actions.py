"""Action models: every calc_diff against its finite-difference twin; batch == per knot."""

import numpy as np
import pytest

import superr
from superr.actions import (
    ActionModelNumDiff,
    DifferentialActionModelAbstract,
    IntegratedActionModelEuler,
    IntegratedActionModelRK4,
    LinearToyModel,
)


class Pendulum(DifferentialActionModelAbstract):
    """Nonlinear test dynamics: x = [θ, ω], p = [g/l, damping]."""

    def __init__(self):
        super().__init__(2, nu=1, npar=2, p_nominal=[9.81, 0.3])

    def calc(self, d, x, u, p):
        d.xdot[:] = [x[1], -p[0] * np.sin(x[0]) - p[1] * x[1] + u[0]]

    def calc_diff(self, d, x, u, p):
        self.calc(d, x, u, p)
        d.fx[:] = [[0, 1], [-p[0] * np.cos(x[0]), -p[1]]]
        d.fu[:] = [[0], [1]]
        d.fp[:] = [[0, 0], [-np.sin(x[0]), -x[1]]]


def _compare(model, x, u, p, tol=1e-6):
    d, nd = model.create_data(), ActionModelNumDiff(model).create_data()
    model.calc_diff(d, x, u, p)
    ActionModelNumDiff(model).calc_diff(nd, x, u, p)
    np.testing.assert_allclose(d.xnext, nd.xnext, atol=1e-12)
    for a in ("Fx", "Fu", "Fp"):
        np.testing.assert_allclose(getattr(d, a), getattr(nd, a), atol=tol, err_msg=a)


@pytest.mark.parametrize("integrator", [IntegratedActionModelEuler, IntegratedActionModelRK4])
def test_integrators_match_finite_differences(integrator, rng):
    model = integrator(Pendulum(), dt=0.05)
    for _ in range(5):
        _compare(model, rng.normal(size=2), rng.normal(size=1),
                 model.p_nominal + rng.normal(size=2) * 0.1)


def test_rk4_is_fourth_order():
    # halving dt divides the one-step error by ~32 (local error O(dt^5))
    x, u, p = np.array([1.0, 0.2]), np.array([0.1]), np.array([9.81, 0.3])
    fine = IntegratedActionModelRK4(Pendulum(), 1e-4)
    errs = []
    for dt in (0.1, 0.05):
        ref = fine.rollout(x, np.tile(u, (int(round(dt / 1e-4)), 1)), p)[-1]
        errs.append(np.linalg.norm(IntegratedActionModelRK4(Pendulum(), dt).step(x, u, p) - ref))
    assert 20 < errs[0] / errs[1] < 45


def test_toy_model_is_eq28(rng):
    m = LinearToyModel(0.01)
    x, u = rng.normal(size=2), rng.normal(size=2)
    p = np.array([0.1, 0.25])
    B = np.array([[1, 0.1 + p[0]], [0.1, 1 + p[1]]])
    expect = x + 0.01 * (np.diag([0.1, 0.2]) @ x + B @ u)
    np.testing.assert_allclose(m.step(x, u, p), expect, atol=1e-15)
    _compare(m, x, u, p + 0.05)


def test_batch_equals_per_knot(rng):
    m = LinearToyModel(0.01)
    xs, us, p = rng.normal(size=(7, 2)), rng.normal(size=(7, 2)), np.array([0.2, 0.1])
    b = m.create_batch_data(7)
    m.calc_diff_batch(b, xs, us, p)
    d = m.create_data()
    for k in range(7):
        m.calc_diff(d, xs[k], us[k], p)
        np.testing.assert_allclose(b.xnext[k], d.xnext)
        np.testing.assert_allclose(b.Fx[k], d.Fx)
        np.testing.assert_allclose(b.Fu[k], d.Fu)
        np.testing.assert_allclose(b.Fp[k], d.Fp)
    # and the knot data objects are views into the stacked buffers
    m.calc_diff(b.knots[3], xs[0], us[0], p)
    np.testing.assert_allclose(b.Fp[3], d.Fp if False else b.knots[3].Fp)


def test_model_input_errors_name_the_argument():
    m = LinearToyModel(0.01)
    with pytest.raises(superr.ShapeError, match=r"x: expected shape \(2,\), got \(3,\)"):
        m.step([0, 0, 0], [0, 0])
    with pytest.raises(superr.InputError, match="u: expected finite"):
        m.step([0, 0], [np.nan, 0])
    with pytest.raises(ValueError, match="dt"):
        LinearToyModel(dt=-0.1)
