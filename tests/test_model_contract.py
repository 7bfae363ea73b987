"""The action-model contract, checked once for every model superr and its examples ship.

Crocoddyl's ``ActionModelAbstractTestCase`` idea: one set of checks (data shapes, ``calc``,
analytic Jacobians against finite differences on the manifold, batch paths against the
single-knot ones, ⊕/⊖ round trips) parametrised over every model. A new model class in
``superr/actions/`` must be added to ``CASES`` (``test_every_shipped_model_is_covered``).
"""

from __future__ import annotations

import importlib.util
import inspect
import pkgutil
from pathlib import Path

import numpy as np
import pytest

import superr
import superr.actions
from superr.actions import (
    ActionModelAbstract,
    ActionModelNumDiff,
    DifferentialActionModelAbstract,
    IntegratedActionModelEuler,
    IntegratedActionModelRK4,
    LinearToyDynamics,
    LinearToyModel,
    QuadrotorModel,
)
from superr.checks import DerivativeCheckError, DerivativeReport, check_derivatives

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def _example(name):
    """Import ``examples/<name>.py`` as a module (examples are scripts, not a package)."""
    spec = importlib.util.spec_from_file_location(f"superr_example_{name}", EXAMPLES / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


# -- random, non-trivial evaluation points per model ------------------------------------------
def _toy_point(model, rng):
    return rng.normal(size=2), 3.0 * rng.normal(size=2), model.p_nominal + 0.05 * rng.normal(size=2)


def _quadrotor_point(model, rng):
    """A rotated attitude, non-zero velocities, rotors near hover, a CoM offset."""
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    x = np.concatenate([rng.normal(size=3), 0.5 * rng.normal(size=3), q,  # [m], [m/s], quat
                        0.8 * rng.normal(size=3)])  # [rad/s] body
    u = model.differential.hover_input(1.1) + 150.0 * rng.normal(size=4)  # [rpm]
    p = np.array([1.1, 0.01, -0.02, 0.015]) + 0.005 * rng.normal(size=4)  # [kg, m, m, m]
    return x, u, p


def _diff_drive_point(model, rng):
    x = np.array([rng.normal(), rng.normal(), rng.uniform(-np.pi, np.pi)])  # [m, m, rad]
    u = 10.0 + 2.0 * rng.normal(size=2)  # [rad/s]
    return x, u, model.p_nominal * (1.0 + 0.05 * rng.normal(size=1))


def _quadrotor():
    return QuadrotorModel(0.025)


def _per_knot_diff_drive():
    """The diff drive written knot by knot (superr bench diffdrive's comparison form)."""
    from superr.bench.diffdrive import DiffDrivePerKnot

    return DiffDrivePerKnot()


def _quadrotor_euler():
    from superr.actions.quadrotor import QuadrotorDynamics

    return IntegratedActionModelEuler(QuadrotorDynamics(), 0.01)


def _panda():
    from superr.robots import Payload, load

    return load("panda", dt=0.02, payload=Payload("panda_hand", 0.4, (0.0, 0.01, 0.05))).model


def _borinot_rk4():
    from superr.robots import load

    return IntegratedActionModelRK4(load("borinot", dt=0.01).model.dynamics, 0.01)


def _multibody_point(model, rng):
    """A configuration near the reference posture, moving; inputs near the rest ones."""
    pm = getattr(model, "pin_model", None) or model.differential.pin_model
    import pinocchio as pin

    q = pin.integrate(pm, pin.neutral(pm), 0.5 * rng.normal(size=pm.nv))
    x = np.concatenate([q, 0.5 * rng.normal(size=pm.nv)])  # [rad, m], [rad/s, m/s]
    u = 3.0 + rng.normal(size=model.nu)  # [N m] or [N]
    return x, u, model.p_nominal * (1.0 + 0.05 * rng.normal(size=model.npar))


CASES = {
    "LinearToyModel-euler": (lambda: LinearToyModel(dt=0.01), _toy_point),
    "LinearToyDynamics-rk4": (lambda: IntegratedActionModelRK4(LinearToyDynamics(), 0.01),
                              _toy_point),
    "ActionModelNumDiff-of-toy": (lambda: ActionModelNumDiff(LinearToyModel(dt=0.01)),
                                  _toy_point),
    "QuadrotorModel-rk4": (_quadrotor, _quadrotor_point),
    "QuadrotorDynamics-euler": (_quadrotor_euler, _quadrotor_point),
    "examples.diff_drive-rk4": (lambda: _example("diff_drive").make_model(), _diff_drive_point),
    "examples.diff_drive-euler": (
        lambda: IntegratedActionModelEuler(_example("diff_drive").DiffDriveDynamics(), 0.1),
        _diff_drive_point),
    "bench.DiffDrivePerKnot-rk4": (lambda: IntegratedActionModelRK4(_per_knot_diff_drive(), 0.1),
                                   _diff_drive_point),
    "MultibodyModel-panda-payload": (_panda, _multibody_point),
    "MultibodyDynamics-borinot-rk4": (_borinot_rk4, _multibody_point),
}


@pytest.fixture(scope="module", params=list(CASES), ids=list(CASES))
def case(request):
    make, point = CASES[request.param]
    return make(), point


def _points(case, n, seed=3):
    model, point = case
    rng = np.random.default_rng(seed)
    return [point(model, rng) for _ in range(n)]


# ---------------------------------------------------------------------------------------------
# the contract
# ---------------------------------------------------------------------------------------------
def test_dimensions_and_data_shapes(case):
    model, _ = case
    assert (model.nx, model.ndx) == (model.state.nx, model.state.ndx)
    assert model.p_nominal.shape == (model.npar,) and model.dt > 0
    d = model.create_data()
    assert d.xnext.shape == (model.nx,)
    assert d.Fx.shape == (model.ndx, model.ndx)
    assert d.Fu.shape == (model.ndx, model.nu)
    assert d.Fp.shape == (model.ndx, model.npar)
    assert model.create_data() is not d and not np.shares_memory(model.create_data().Fx, d.Fx)


def _constants(model):
    return {k: np.array(v, copy=True) for k, v in vars(model).items()
            if isinstance(v, (np.ndarray, float, int))}


def test_calc_fills_xnext_and_leaves_the_model_alone(case):
    model, _ = case
    before = _constants(model)
    for x, u, p in _points(case, 3):
        d = model.create_data()
        d.xnext[:] = np.nan
        args = (x.copy(), u.copy(), p.copy())
        model.calc(d, *args)
        assert d.xnext.shape == (model.nx,) and np.all(np.isfinite(d.xnext))
        np.testing.assert_array_equal(model.step(x, u, p), d.xnext)
        for a, b in zip(args, (x, u, p), strict=True):
            np.testing.assert_array_equal(a, b)  # the inputs are not written to
    after = _constants(model)
    assert before.keys() == after.keys()
    for k in before:
        np.testing.assert_array_equal(before[k], after[k], err_msg=k)


def test_analytic_derivatives_match_finite_differences(case):
    model, _ = case
    for x, u, p in _points(case, 3):
        report = check_derivatives(model, x, u, p)
        assert report.ok, str(report)
        assert [b.name for b in report.blocks] == ["xnext", "Fx", "Fu", "Fp"]


def test_batch_paths_agree_with_single_knots(case):
    model, _ = case
    pts = _points(case, 4)
    p = pts[0][2]
    xs, us = np.stack([a[0] for a in pts]), np.stack([a[1] for a in pts])
    b = model.create_batch_data(len(pts))
    assert b.xnext.shape == (4, model.nx) and b.Fx.shape == (4, model.ndx, model.ndx)
    assert b.Fu.shape == (4, model.ndx, model.nu) and b.Fp.shape == (4, model.ndx, model.npar)
    assert all(np.shares_memory(b.knots[k].Fx, b.Fx[k]) for k in range(4))
    model.calc_batch(b, xs, us, p)
    single = [model.create_data() for _ in pts]
    for k, d in enumerate(single):
        model.calc(d, xs[k], us[k], p)
        np.testing.assert_allclose(model.difference(d.xnext, b.xnext[k]), 0.0, atol=1e-11)
    b.Fx[:] = b.Fu[:] = b.Fp[:] = np.nan
    model.calc_diff_batch(b, xs, us, p)
    for k, d in enumerate(single):
        model.calc_diff(d, xs[k], us[k], p)
        np.testing.assert_allclose(model.difference(d.xnext, b.xnext[k]), 0.0, atol=1e-11)
        for name in ("Fx", "Fu", "Fp"):
            np.testing.assert_allclose(getattr(b, name)[k], getattr(d, name), rtol=1e-8,
                                       atol=1e-11, err_msg=f"{name} at knot {k}")


def test_integrate_and_difference_round_trip(case):
    model, _ = case
    rng = np.random.default_rng(11)
    pts = _points(case, 4)
    for (a, _, _), (b, _, _) in zip(pts[:-1], pts[1:], strict=True):
        back = model.integrate(a, model.difference(a, b))
        assert back.shape == (model.nx,)
        np.testing.assert_allclose(model.difference(b, back), 0.0, atol=1e-10)
        dx = 0.3 * rng.normal(size=model.ndx)
        np.testing.assert_allclose(model.difference(a, model.integrate(a, dx)), dx, atol=1e-10)
        np.testing.assert_allclose(model.difference(a, a), 0.0, atol=1e-12)


def test_every_shipped_model_is_covered():
    """Each concrete model class of superr/actions/ appears in CASES (directly or wrapped)."""
    shipped = set()
    for info in pkgutil.iter_modules(superr.actions.__path__):
        module = importlib.import_module(f"superr.actions.{info.name}")
        for _, cls in inspect.getmembers(module, inspect.isclass):
            if (cls.__module__ == module.__name__ and not inspect.isabstract(cls)
                    and issubclass(cls, (ActionModelAbstract, DifferentialActionModelAbstract))):
                shipped.add(cls)
    covered = set()
    for make, _ in CASES.values():
        model = make()
        covered |= {type(model), type(getattr(model, "differential", None)),
                    type(getattr(model, "model", None))}
    missing = sorted(c.__qualname__ for c in shipped - covered)
    assert not missing, f"add these models to CASES: {missing}"


# ---------------------------------------------------------------------------------------------
# check_derivatives itself: it finds wrong Jacobians and rejects bad input
# ---------------------------------------------------------------------------------------------
class WrongFu(LinearToyModel):
    """The toy with one entry of Fu off by 10 %."""

    def calc_diff(self, data, x, u, p):
        super().calc_diff(data, x, u, p)
        data.Fu[1, 0] *= 1.1


class NaiveRotation(QuadrotorModel):
    """The quadrotor with the rotation block of Fx taken as I (no SO(3) transport)."""

    def calc_diff(self, data, x, u, p):
        super().calc_diff(data, x, u, p)
        data.Fx[6:9, 6:9] = np.eye(3)


class StaleXnext(LinearToyModel):
    """A calc_diff that forgets to fill xnext."""

    def calc_diff(self, data, x, u, p):
        xnext = data.xnext.copy()
        super().calc_diff(data, x, u, p)
        data.xnext[:] = xnext


def test_a_wrong_jacobian_is_detected_and_named():
    model = WrongFu()
    x, u, p = np.array([0.1, 0.2]), np.array([1.0, -2.0]), model.p_nominal
    report = check_derivatives(model, x, u, p)
    assert isinstance(report, DerivativeReport) and not report.ok and not report
    assert report.failed == ("Fu",)
    fu = report["Fu"]
    assert fu.worst == (1, 0) and fu.shape == (2, 2)
    assert fu.analytic == pytest.approx(1.1 * fu.numeric)
    assert fu.max_rel == pytest.approx(0.1, rel=1e-4)
    assert report["Fx"].ok and report["Fp"].ok
    text = str(report)
    assert "FAILED" in text and "WrongFu" in text
    fu_line = next(line for line in text.splitlines() if line.strip().startswith("Fu"))
    assert "(1, 0)" in fu_line and "FAIL" in fu_line and "(2, 2)" in fu_line
    with pytest.raises(DerivativeCheckError, match="Fu") as err:
        check_derivatives(model, x, u, p, raise_on_failure=True)
    assert isinstance(err.value, superr.SuperrError) and err.value.report.failed == ("Fu",)
    assert check_derivatives(LinearToyModel(), x, u, p, raise_on_failure=True).ok


def test_a_jacobian_that_ignores_the_manifold_is_detected():
    model = NaiveRotation(0.025)
    x, u, p = _quadrotor_point(model, np.random.default_rng(5))
    report = check_derivatives(model, x, u, p)
    assert report.failed == ("Fx",)
    r, c = report["Fx"].worst
    assert 6 <= r < 9 and 6 <= c < 9


def test_a_calc_diff_that_does_not_fill_xnext_is_detected():
    report = check_derivatives(StaleXnext(), [0.1, 0.2], [1.0, -2.0])
    assert report.failed == ("xnext",)


@pytest.mark.parametrize("kwargs, argument", [
    (dict(x=np.zeros(3)), "x"),
    (dict(u=[1.0]), "u"),
    (dict(p=[0.1, np.nan]), "p"),
    (dict(p=np.zeros((2, 1))), "p"),
    (dict(eps=0.0), "eps"),
    (dict(rtol=-1.0), "rtol"),
    (dict(atol="tight"), "atol"),
    (dict(model=object()), "model"),
])
def test_bad_input_names_the_argument(kwargs, argument):
    args = dict(model=LinearToyModel(), x=np.zeros(2), u=np.ones(2), p=None)
    args.update(kwargs)
    model, x, u, p = (args.pop(k) for k in ("model", "x", "u", "p"))
    with pytest.raises(superr.InputError) as err:
        check_derivatives(model, x, u, p, **args)
    assert isinstance(err.value, ValueError)
    assert err.value.argument == argument and str(err.value).startswith(f"{argument}:")


def test_bad_state_shape_message_has_the_shapes():
    with pytest.raises(superr.InputError, match=r"x: expected shape \(13,\), got \(12,\)"):
        check_derivatives(_quadrotor(), np.zeros(12), np.zeros(4))
