"""The multibody action model: derivatives against finite differences, the quadrotor rebuilt
from the generic model against the built-in one, payload derivatives against the physically
augmented model, and the errors of bad parameters."""

import numpy as np
import pinocchio as pin
import pytest

import superr
from superr.actions import IntegratedActionModelRK4
from superr.actions.multibody import MultibodyDynamics, MultibodyModel, Thrusters
from superr.actions.multibody_params import _log_cholesky
from superr.actions.quadrotor import QuadrotorDynamics, QuadrotorModel
from superr.exceptions import InputError, ShapeError
from superr.robots import BodyParameters, Payload, load


def random_state(model, rng, scale=0.5):
    pm = model.pin_model
    q = pin.integrate(pm, pin.neutral(pm), scale * rng.standard_normal(pm.nv))
    if model.state.euclidean:  # an arm: about its reference posture
        q = q + np.clip(rng.standard_normal(pm.nq), -1, 1) * 0.3
    return np.concatenate([q, scale * rng.standard_normal(pm.nv)])


CASES = [
    ("panda", {"payload": Payload("panda_hand", 0.5, (0.01, -0.02, 0.06))}),
    ("ur5", {"payload": Payload("tool0", 1.0, uncertain="mass"),
             "parameters": [BodyParameters("shoulder_lift_joint", ("m", "mx", "Iyy"))]}),
    ("iris", {"parameters": [BodyParameters("root_joint", "log_cholesky")]}),
    ("borinot", {"payload": Payload("flying_arm_2__ee", 0.2, (0, 0, 0.02), uncertain="all")}),
]


@pytest.mark.parametrize("name,kw", CASES, ids=[c[0] for c in CASES])
@pytest.mark.parametrize("integrator", ["symplectic", "euler", "rk4"])
def test_check_derivatives(name, kw, integrator):
    r = load(name, dt=0.01, integrator=integrator, **kw)
    rng = np.random.default_rng(7)
    for _ in range(2):
        x = random_state(r.model, rng)
        u = r.u0 + 0.3 * rng.standard_normal(r.model.nu)
        rep = superr.check_derivatives(r.model, x, u, eps=1e-6, rtol=1e-4, atol=1e-6)
        assert rep.ok, str(rep)


@pytest.mark.parametrize("name", ["panda", "iris"])
def test_batch_matches_knots(name):
    r = load(name, dt=0.02, payload=Payload(r_frame(name), 0.3))
    m, rng = r.model, np.random.default_rng(1)
    xs = np.stack([random_state(m, rng) for _ in range(5)])
    us = r.u0 + 0.2 * rng.standard_normal((5, m.nu))
    b = m.create_batch_data(5)
    m.calc_diff_batch(b, xs, us, m.p_nominal)
    for k in range(5):
        d = m.create_data()
        m.calc_diff(d, xs[k], us[k], m.p_nominal)
        for f in ("xnext", "Fx", "Fu", "Fp"):
            np.testing.assert_allclose(getattr(b, f)[k], getattr(d, f), atol=1e-12)
        m.calc(d, xs[k], us[k], m.p_nominal)
        np.testing.assert_allclose(d.xnext, b.xnext[k], atol=1e-12)


def r_frame(name):
    return {"panda": "panda_hand", "iris": "iris__base_link"}[name]


# -- the quadrotor of DESIGN.md, rebuilt from the generic model --------------------------------
def generic_quadrotor(dt):
    """Translation + spherical joints: q = (c world, quaternion), v = (v world, ω body), the
    built-in quadrotor's state; rotors as frames of the body, rpm inputs."""
    D = QuadrotorDynamics()
    pm = pin.Model()
    jt = pm.addJoint(0, pin.JointModelTranslation(), pin.SE3.Identity(), "translation")
    js = pm.addJoint(jt, pin.JointModelSpherical(), pin.SE3.Identity(), "body")
    pm.appendBodyToJoint(js, pin.Inertia(1.088, np.zeros(3), D.J), pin.SE3.Identity())
    pm.gravity = pin.Motion(D.gravity, np.zeros(3))
    for i, r in enumerate(D.rotor_positions):
        pm.addFrame(pin.Frame(f"rotor{i + 1}", js, 0, pin.SE3(np.eye(3), r),
                              pin.FrameType.OP_FRAME))
    thr = Thrusters([f"rotor{i + 1}" for i in range(4)], D.rotor_spin, kappa=D.c_t / D.c_f,
                    input="rpm", c_f=D.c_f)
    dyn = MultibodyDynamics(pm, actuation=np.zeros((6, 0)), thrusters=thr,
                            parameters=[BodyParameters("body", ("mass", "com"))])
    return MultibodyModel(dyn, dt, integrator="rk4")


# superr x = [c, v, q (w, x, y, z), ω], tangent [δc, δv, δθ, δω]; Pinocchio (translation +
# spherical) q = [c, (x, y, z, w)], v = [v, ω], tangent [δc, δθ, δv, δω]
TANGENT = np.r_[0:3, 6:9, 3:6, 9:12]  # pin tangent index -> superr tangent index


def to_pin(x):
    return np.concatenate([x[:3], x[7:10], x[6:7], x[3:6], x[10:13]])


def test_quadrotor_matches_builtin():
    """Next state and Jacobians of the generic RK4 to 1e-10: the joints make Pinocchio's ⊕
    the built-in's R³ × SO(3) one (a free-flyer's is SE(3)'s, which differs at O(dt²))."""
    dt, rng = 0.02, np.random.default_rng(3)
    ref, gen = QuadrotorModel(dt), generic_quadrotor(dt)
    for _ in range(3):
        S = ref.state
        x = S.integrate(S.zero(), np.r_[1, 1, 1, 1, 1, 1, .8, .8, .8, 3, 3, 3]
                        * rng.normal(size=12))
        u = ref.hover_input() + 300 * rng.standard_normal(4)
        p = np.array([1.2, 0.03, -0.02, 0.05])
        dr, dg = ref.create_data(), gen.create_data()
        ref.calc_diff(dr, x, u, p)
        gen.calc_diff(dg, to_pin(x), u, p)
        xg = dg.xnext
        q = xg[3:7] * np.sign(xg[6] * dr.xnext[6])  # same hemisphere
        np.testing.assert_allclose(to_pin(dr.xnext)[:3], xg[:3], atol=1e-10)
        np.testing.assert_allclose(np.r_[to_pin(dr.xnext)[3:7]], q, atol=1e-10)
        np.testing.assert_allclose(to_pin(dr.xnext)[7:], xg[7:], atol=1e-10)
        P = np.eye(12)[TANGENT]  # pin tangent = P superr tangent
        np.testing.assert_allclose(P.T @ dg.Fx @ P, dr.Fx, atol=1e-10)
        np.testing.assert_allclose(P.T @ dg.Fu, dr.Fu, atol=1e-10 * np.abs(dr.Fu).max())
        np.testing.assert_allclose(P.T @ dg.Fp, dr.Fp, atol=1e-10 * np.abs(dr.Fp).max())


def test_rk4_is_the_base_integrator():
    gen = generic_quadrotor(0.02)
    twin = IntegratedActionModelRK4(gen.dynamics, 0.02)
    x, u = to_pin(QuadrotorModel(0.02).state.zero()), np.full(4, 4200.0)
    np.testing.assert_allclose(gen.step(x, u), twin.step(x, u), atol=1e-14)


# -- payload derivatives against the payload physically appended ------------------------------
def augmented_step(r, frame, p, x, u):
    """The step of the robot with the payload appended as a body (no parametrisation)."""
    pm = r.pin_model.copy()
    f = pm.frames[pm.getFrameId(frame)]
    pm.appendBodyToJoint(f.parentJoint, pin.Inertia(p[0], p[1:4], np.zeros((3, 3))),
                         f.placement)
    plain = MultibodyModel(pm, r.model.dt)
    return plain.step(x, u)


def test_payload_derivative_against_augmented_model():
    base = load("panda", dt=0.02)
    r = load("panda", dt=0.02, payload=Payload("panda_hand", 0.7, (0.02, 0.01, 0.08)))
    rng = np.random.default_rng(5)
    x, u = random_state(r.model, rng), r.u0 + rng.standard_normal(7)
    p = r.model.p_nominal
    d = r.model.create_data()
    r.model.calc_diff(d, x, u, p)
    np.testing.assert_allclose(d.xnext, augmented_step(base, "panda_hand", p, x, u), atol=1e-12)
    h, num = 1e-5, np.empty((14, 4))
    for i in range(4):
        e = h * np.eye(4)[i]
        num[:, i] = (augmented_step(base, "panda_hand", p + e, x, u)
                     - augmented_step(base, "panda_hand", p - e, x, u)) / (2 * h)
    assert np.max(np.abs(d.Fp - num)) <= 1e-6 * np.max(np.abs(num))


def test_log_cholesky_round_trip_and_consistency():
    rng = np.random.default_rng(0)
    body = pin.Inertia(2.0, np.array([0.1, -0.05, 0.2]), np.diag([0.3, 0.2, 0.1]))
    th = _log_cholesky(body)
    back = pin.LogCholeskyParameters(th).toDynamicParameters()
    np.testing.assert_allclose(back, body.toDynamicParameters(), atol=1e-12)
    r = load("ur5", dt=0.01, parameters=BodyParameters("wrist_1_joint", "log_cholesky"))
    for _ in range(5):  # any sampled θ is a body: the step stays finite
        p = r.model.p_nominal + rng.standard_normal(10)
        assert np.all(np.isfinite(r.model.step(r.x0, r.u0, p)))


# -- errors -------------------------------------------------------------------------------------
def test_inconsistent_parameters_are_input_errors():
    r = load("panda", dt=0.02, payload=Payload("panda_hand", 0.5))
    with pytest.raises(InputError, match="^p: .*mass >= 0"):
        r.model.step(r.x0, r.u0, [-0.2, 0, 0, 0])
    with pytest.raises(ShapeError, match="^p:"):
        r.model.step(r.x0, r.u0, [0.2, 0, 0])
    b = load("ur5", dt=0.02, parameters=BodyParameters("wrist_1_joint", ("Ixx",)))
    with pytest.raises(InputError, match="^p: .*positive semi-definite"):
        b.model.step(b.x0, b.u0, [-1.0])
    m = load("ur5", dt=0.02, parameters=BodyParameters("wrist_1_joint", ("mass",)))
    with pytest.raises(InputError, match="^p: .*mass > 0"):
        m.model.step(m.x0, m.u0, [0.0])


def test_description_errors_name_the_argument():
    with pytest.raises(InputError, match="^payload.frame:"):
        load("panda", dt=0.02, payload=Payload("no_such_frame", 0.5))
    with pytest.raises(InputError, match="^mass:"):
        Payload("panda_hand", -1.0)
    with pytest.raises(InputError, match="^uncertain:"):
        Payload("panda_hand", 1.0, uncertain=("inertia",))
    with pytest.raises(InputError, match="^body:"):
        load("ur5", dt=0.02, parameters=BodyParameters("elbow"))
    with pytest.raises(InputError, match="^uncertain:"):
        BodyParameters("elbow_joint", ("m", "m"))
    with pytest.raises(InputError, match="^parameters:"):
        load("ur5", dt=0.02, parameters=[BodyParameters("elbow_joint"),
                                         BodyParameters("elbow_joint", "mass")])
    pm = load("iris", dt=0.02).pin_model
    with pytest.raises(InputError, match="^thrusters.frames:"):
        MultibodyDynamics(pm, thrusters=Thrusters(["rotor_x"], [1]))
    with pytest.raises(InputError, match="^integrator:"):
        MultibodyModel(pm, 0.02, integrator="midpoint")
    with pytest.raises(InputError, match="^actuation:"):
        MultibodyDynamics(pm, actuation=np.eye(3))


def test_thrust_coefficients_as_parameters():
    from superr.robots import ThrustCoefficients

    r = load("iris", dt=0.01, parameters=[BodyParameters("root_joint", ("mass",)),
                                          ThrustCoefficients(rotors=[0, 2])])
    m = r.model
    assert m.parameter_names == ("root_joint.mass", "thrust_scale_0", "thrust_scale_2")
    rng = np.random.default_rng(2)
    x = random_state(m, rng)
    p = np.array([1.6, 0.9, 1.1])
    rep = superr.check_derivatives(m, x, r.u0 + rng.standard_normal(4), p, rtol=1e-4,
                                   atol=1e-6)
    assert rep.ok, str(rep)
    # a scale of 0.5 on every rotor is the same as half the thrust
    half = load("iris", dt=0.01, parameters=ThrustCoefficients())
    np.testing.assert_allclose(half.model.step(x, r.u0, np.full(4, 0.5)),
                               half.model.step(x, 0.5 * r.u0, np.ones(4)), atol=1e-12)
    with pytest.raises(InputError, match="^p: .*thrust scales"):
        half.model.step(x, r.u0, [1, 1, -1, 1])
    with pytest.raises(InputError, match="^parameters:"):
        load("panda", dt=0.01, parameters=ThrustCoefficients())
    with pytest.raises(InputError, match="^rotors:"):
        load("iris", dt=0.01, parameters=ThrustCoefficients(rotors=[4]))
