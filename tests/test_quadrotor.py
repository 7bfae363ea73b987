"""Quadrotor model: manifold, Pinocchio reference derivatives, vectorised batch path, physics."""

import os

import numpy as np
import pinocchio as pin
import pytest

from superr.actions import ActionModelNumDiff
from superr.actions.quadrotor import (
    QuadrotorDynamics,
    QuadrotorModel,
    StateQuadrotor,
    display_mesh_path,
    quat_to_rot,
)
from superr.exceptions import InputError, ShapeError, SuperrError

G = 9.81  # [m/s²]
P_OFF = np.array([1.2, 0.03, -0.02, 0.05])  # heavier, CoM offset on all axes
_STATE = StateQuadrotor()  # random_state's default manifold


def random_state(rng, S=_STATE):
    """A tilted, moving, spinning state (rotation up to ~2 rad, ω up to ~5 rad/s)."""
    scale = np.r_[1, 1, 1, 1, 1, 1, 0.8, 0.8, 0.8, 3, 3, 3]
    return S.integrate(S.zero(), scale * rng.normal(size=12))


def rel_err(a, b):
    return np.max(np.abs(a - b)) / max(1.0, np.max(np.abs(b)))


@pytest.fixture(scope="module")
def model():
    return QuadrotorModel(0.025)


# -- manifold ---------------------------------------------------------------------------------
def test_state_round_trip_and_batch():
    S, rng = StateQuadrotor(), np.random.default_rng(0)
    assert (S.nx, S.ndx) == (13, 12)
    for _ in range(10):
        x, dx = random_state(rng), rng.normal(size=12)
        dx[6:9] *= 2.5 / max(1.0, np.linalg.norm(dx[6:9]))  # keep |δθ| < π
        np.testing.assert_allclose(S.difference(x, S.integrate(x, dx)), dx, atol=1e-12)
        x1 = random_state(rng)
        x1b = S.integrate(x, S.difference(x, x1))
        np.testing.assert_allclose(quat_to_rot(x1b[6:10]), quat_to_rot(x1[6:10]), atol=1e-12)
        np.testing.assert_allclose(S.difference(x1, x1b), 0.0, atol=1e-12)
    xs = np.stack([random_state(rng) for _ in range(5)])
    dxs = 0.3 * rng.normal(size=(5, 12))
    np.testing.assert_array_equal(S.integrate_batch(xs, dxs),
                                  np.stack([S.integrate(a, b)
                                            for a, b in zip(xs, dxs, strict=True)]))
    np.testing.assert_allclose(S.difference_batch(xs[:-1], xs[1:]),
                               np.stack([S.difference(a, b)
                                         for a, b in zip(xs, xs[1:], strict=False)]))


def test_state_jacobians_against_finite_differences():
    S, rng, h = StateQuadrotor(), np.random.default_rng(1), 1e-6
    for _ in range(3):
        x, x1, dx = random_state(rng), random_state(rng), rng.normal(size=12)
        Jx, Jd = S.Jintegrate(x, dx)
        J0, J1 = S.Jdifference(x, x1)
        f0 = S.integrate(x, dx)
        for i, e in enumerate(h * np.eye(12)):
            fd = (S.difference(f0, S.integrate(S.integrate(x, e), dx))
                  - S.difference(f0, S.integrate(S.integrate(x, -e), dx))) / (2 * h)
            np.testing.assert_allclose(Jx[:, i], fd, atol=1e-8)
            fd = (S.difference(f0, S.integrate(x, dx + e))
                  - S.difference(f0, S.integrate(x, dx - e))) / (2 * h)
            np.testing.assert_allclose(Jd[:, i], fd, atol=1e-8)
            fd = (S.difference(S.integrate(x, e), x1) - S.difference(S.integrate(x, -e), x1))
            np.testing.assert_allclose(J0[:, i], fd / (2 * h), atol=1e-8)
            fd = (S.difference(x, S.integrate(x1, e)) - S.difference(x, S.integrate(x1, -e)))
            np.testing.assert_allclose(J1[:, i], fd / (2 * h), atol=1e-8)


def test_quaternion_convention_matches_pinocchio():
    q = np.random.default_rng(2).normal(size=4)
    q /= np.linalg.norm(q)  # (w, x, y, z)
    R_pin = pin.Quaternion(q[0], q[1], q[2], q[3]).toRotationMatrix()  # (w, x, y, z) ctor
    np.testing.assert_allclose(quat_to_rot(q), R_pin, atol=1e-14)


# -- derivatives --------------------------------------------------------------------------------
def test_differential_calc_diff_against_finite_differences():
    D, rng, h = QuadrotorDynamics(), np.random.default_rng(3), 1e-6
    d, dp, dm = D.create_data(), D.create_data(), D.create_data()
    x, u = random_state(rng), rng.uniform(2000, 5500, 4)
    D.calc_diff(d, x, u, P_OFF)
    for J, n, step in ((d.fx, 12, lambda e: (D.state.integrate(x, e), u, P_OFF)),
                       (d.fu, 4, lambda e: (x, u + e * 1e3, P_OFF)),
                       (d.fp, 4, lambda e: (x, u, P_OFF + e))):
        fd = np.empty((12, n))
        for i, e in enumerate(h * np.eye(n)):
            D.calc(dp, *step(e))
            D.calc(dm, *step(-e))
            fd[:, i] = (dp.xdot - dm.xdot) / (2 * h) / (1e3 if J is d.fu else 1.0)
        assert rel_err(J, fd) < 1e-6


@pytest.mark.parametrize("seed", [10, 11, 12])
def test_rk4_calc_diff_against_numdiff(model, seed):
    rng = np.random.default_rng(seed)
    x, u = random_state(rng), rng.uniform(2500, 5500, 4)
    nd = ActionModelNumDiff(model)
    d, dn = model.create_data(), nd.create_data()
    model.calc_diff(d, x, u, P_OFF)
    nd.calc_diff(dn, x, u, P_OFF)
    np.testing.assert_allclose(d.xnext, dn.xnext, atol=1e-14)
    for a in ("Fx", "Fu", "Fp"):
        assert rel_err(getattr(d, a), getattr(dn, a)) < 1e-6, a
    assert np.max(np.abs(d.Fp[9:, 1:])) > 1.0  # the CoM offset matters


def test_batch_path_equals_pinocchio_path(model):
    rng, n = np.random.default_rng(4), 20
    xs = np.stack([random_state(rng) for _ in range(n)])
    xs[0] = model.state.zero()  # exactly zero rotation and spin: the small-angle branches
    us = rng.uniform(1000, 6000, (n, 4))
    for p in (model.p_nominal, P_OFF):
        bv, bk = model.create_batch_data(n), model.create_batch_data(n)
        model.calc_diff_batch(bv, xs, us, p)
        for d, x, u in zip(bk.knots, xs, us, strict=True):
            model.calc_diff(d, x, u, p)
        for a in ("xnext", "Fx", "Fu", "Fp"):
            assert rel_err(getattr(bv, a), getattr(bk, a)) < 1e-11, a
        bc = model.create_batch_data(n)
        model.calc_batch(bc, xs, us, p)
        np.testing.assert_allclose(bc.xnext, bk.xnext, atol=1e-13)


# -- physics --------------------------------------------------------------------------------------
def test_hover_equilibrium(model):
    D = model.differential
    m = model.p_nominal[0]
    closed_form = np.sqrt(m * G / (4 * D.c_f)) * 60.0
    assert abs(model.hover_rpm() - closed_form) < 1.0
    assert abs(model.hover_rpm() - 4035.0) < 1.0
    assert abs(model.hover_rpm(2.0) - np.sqrt(2.0 * G / (4 * D.c_f)) * 60.0) < 1e-9
    x, u = model.state.zero(), model.hover_input()
    d = D.create_data()
    D.calc(d, x, u, model.p_nominal)
    np.testing.assert_allclose(d.xdot, 0.0, atol=1e-12)
    np.testing.assert_allclose(model.step(x, u), x, atol=1e-12)
    np.testing.assert_array_equal(model.u_min, 960.0 * np.ones(4))
    np.testing.assert_array_equal(model.u_max, 6000.0 * np.ones(4))


@pytest.mark.parametrize("r", [(0.02, 0, 0), (0, 0.03, 0), (0.02, -0.01, 0.04)])
def test_com_offset_gravity_torque(model, r):
    D, m = model.differential, 1.088
    p = np.r_[m, r]
    tau = np.cross(r, m * np.array([0.0, 0.0, -G]))  # gravity at the CoM, about the CoM
    expected = np.linalg.solve(D.J, tau)  # thrust = m g at O balances, ω = 0
    x, u = D.state.zero(), D.hover_input(m)
    d = D.create_data()
    D.calc(d, x, u, p)
    np.testing.assert_allclose(d.xdot[9:], expected, atol=1e-12)
    xdot_batch = D.batch(np.eye(3)[None], x[None, 3:6], x[None, 10:], u[None], p, jac=False)[0]
    np.testing.assert_allclose(xdot_batch[0], d.xdot, atol=1e-12)
    if r == (0.02, 0, 0):  # +x side heavy: nose-down pitch, positive about body y
        assert d.xdot[10] > 0 and abs(d.xdot[10] - m * G * 0.02 / 0.015) < 1e-9


def test_mixer_layout():
    D = QuadrotorDynamics()
    T = D.mix @ np.array([1.0, 0, 0, 0])  # rotor 1 (+x) alone: pitch nose up, −τy
    assert T[0] > 0 and T[2] < 0 and T[1] == 0 and T[3] < 0
    T = D.mix @ np.array([0, 1.0, 0, 0])  # rotor 2 (+y): roll, +τx; yaw reaction +z
    assert T[1] > 0 and T[3] > 0
    np.testing.assert_allclose(D.mix[1:3], (np.cross(D.rotor_positions, [0, 0, D.c_f]).T)[:2])


def test_quaternion_stays_unit(model):
    rng = np.random.default_rng(5)
    x = random_state(rng)
    x[10:] = (3.0, -4.0, 6.0)  # fast tumble
    us = np.tile(rng.uniform(3000, 5000, 4), (400, 1))
    xs = model.rollout(x, us)
    np.testing.assert_allclose(np.linalg.norm(xs[:, 6:10], axis=1), 1.0, atol=1e-13)
    b, X = model.create_batch_data(4), np.tile(x, (4, 1))
    for _ in range(500):
        model.calc_batch(b, X, us[:4], model.p_nominal)
        X = b.xnext.copy()
    np.testing.assert_allclose(np.linalg.norm(X[:, 6:10], axis=1), 1.0, atol=1e-13)


# -- bad input ----------------------------------------------------------------------------------
@pytest.mark.parametrize("dt", [0.0, -0.01, np.nan, np.inf, "fast", None])
def test_bad_dt(dt):
    with pytest.raises(InputError) as e:
        QuadrotorModel(dt)
    assert e.value.argument == "dt" and "dt" in str(e.value)


@pytest.mark.parametrize("p", [(1.0, 0.0, 0.0), (np.nan, 0, 0, 0), (-1.0, 0, 0, 0), "x"])
def test_bad_p_nominal(p):
    with pytest.raises(SuperrError) as e:
        QuadrotorModel(0.01, p_nominal=p)
    assert e.value.argument == "p_nominal" and isinstance(e.value, ValueError)


def test_bad_step_arguments(model):
    x, u = model.state.zero(), model.hover_input()
    with pytest.raises(ShapeError, match="x: expected shape \\(13,\\)"):
        model.step(x[:12], u)
    with pytest.raises(InputError, match="^u:"):
        model.step(x, np.r_[u[:3], np.nan])
    with pytest.raises(ShapeError, match="^p:"):
        model.step(x, u, p=np.ones(3))


def test_display_mesh_path():
    path = display_mesh_path()
    assert path is None or (os.path.isfile(path) and path.endswith("quadrotor_base.dae"))
    assert QuadrotorModel(0.01).display_mesh_path() == path
