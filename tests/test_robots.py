"""superr.robots: the loaders' models and rest inputs, frame costs and constraints against
finite differences, errors, and D-TO / SuperR-TO / MPC on the Panda reach problem."""

import numpy as np
import pytest

import superr
from superr.constraints import FrameHalfSpace, FrameSphereObstacle, JointLimits
from superr.exceptions import InputError, UnknownNameError
from superr.robots import ROBOTS, FramePositionCost, Payload, load
from superr.robots.reach import TARGET, Z_TABLE, reach_problem
from superr.uncertainty import ObstacleEstimate, Parameters, ProcessNoise, StateEstimate


@pytest.mark.parametrize("name", sorted(ROBOTS))
def test_rest_input_holds_the_reference_posture(name):
    r = load(name, dt=0.02)
    m = r.model
    assert r.x0.shape == (m.nx,) and r.u0.shape == (m.nu,)
    assert np.all(r.u_min <= r.u0) and np.all(r.u0 <= r.u_max)
    xn = m.step(r.x0, r.u0)
    assert np.max(np.abs(m.difference(r.x0, xn))) < 1e-9  # at rest: no acceleration
    # and a different input moves it
    assert np.max(np.abs(m.difference(r.x0, m.step(r.x0, r.u0 + 0.1)))) > 1e-6


def test_panda_is_reduced_and_has_urdf_limits():
    r = load("panda", dt=0.02)
    assert (r.model.nq, r.model.nv, r.model.nu) == (7, 7, 7)
    np.testing.assert_allclose(r.u_max, [87, 87, 87, 87, 12, 12, 12])
    np.testing.assert_allclose(r.model.u_min, -r.model.u_max)
    assert r.visual_model is not None and len(r.visual_model.geometryObjects) > 0
    full = load("panda", dt=0.02, locked_joints=())
    assert full.model.nv == 9


def test_payload_moves_the_holding_torques():
    r0 = load("panda", dt=0.02)
    r1 = load("panda", dt=0.02, payload=Payload("panda_hand", 1.0))
    assert r1.model.npar == 4 and r1.model.parameter_names[0] == "payload.mass"
    assert np.max(np.abs(r1.u0 - r0.u0)) > 0.5  # a 1 kg payload needs torque to hold
    xn = r1.model.step(r1.x0, r1.u0)
    assert np.max(np.abs(r1.model.difference(r1.x0, xn))) < 1e-9


def test_loader_errors():
    with pytest.raises(UnknownNameError, match="^name:"):
        load("pandas", dt=0.02)
    with pytest.raises(InputError, match="^locked_joints:"):
        load("panda", dt=0.02, locked_joints=["finger"])
    with pytest.raises(InputError, match="^dt:"):
        load("ur5", dt=-1)
    r = load("panda", dt=0.02)
    with pytest.raises(InputError, match="^frame:"):
        r.frame_position(r.x0, "hand")


def _fd_tangent(model, fn, x, h=1e-6):
    cols = []
    for i in range(model.ndx):
        e = h * np.eye(model.ndx)[i]
        cols.append((fn(model.integrate(x, e)) - fn(model.integrate(x, -e))) / (2 * h))
    return np.stack(cols, axis=-1)


@pytest.mark.parametrize("name", ["panda", "borinot"])
def test_frame_constraints_gradients(name):
    r = load(name, dt=0.02)
    m, rng = r.model, np.random.default_rng(2)
    f = r.ee_frame
    cons = [FrameHalfSpace(f, (0.3, -0.2, -1.0), -0.2),
            FrameSphereObstacle((0.4, 0.1, 0.5), 0.1, [f, m.pin_model.frames[5].name],
                                [0.05, 0.1])]
    x = m.integrate(r.x0, 0.3 * rng.standard_normal(m.ndx))
    for c in cons:
        d = c.create_data(m, 1)
        vals = c.evaluate(d, x[None], None)
        num = _fd_tangent(m, lambda y, c=c, d=d: c.evaluate(d, y[None], None).g[0], x)
        np.testing.assert_allclose(vals.Gx[0], num, atol=1e-7)
    # the sphere's centre Jacobian and value
    c = cons[1]
    d = c.create_data(m, 1)
    v = c.evaluate(d, x[None], None)
    p = r.frame_position(x)
    assert np.isclose(v.g[0, 0], 0.15 - np.linalg.norm(p - c.center))
    eps = 1e-6
    shifted = FrameSphereObstacle(c.center + [eps, 0, 0], 0.1, c.frames, c.radii)
    g2 = shifted.evaluate(shifted.create_data(m, 1), x[None], None).g[0]
    np.testing.assert_allclose((g2 - v.g[0]) / eps, v.Ge[0][:, 0], atol=1e-5)


def test_joint_limits_rows():
    r = load("panda", dt=0.02)
    c = JointLimits()
    d = c.create_data(r.model, 5)
    assert d.nrows == 2 * 7 + 2 * 7  # position both sides, velocity both sides
    x = r.x0.copy()
    x[3] = r.q_upper[3] + 0.1
    g = c.evaluate(d, x[None], None).g[0]
    assert np.isclose(g.max(), 0.1) and np.sum(g > 0) == 1
    with pytest.raises(InputError, match="^frame:"):
        FrameHalfSpace("no_frame", (0, 0, 1), 0.0).create_data(r.model, 5)


def test_reach_qp_is_written_into_the_riccati_stages():
    # riccati copies the stage-wise QP into its stage blocks at the build (no CSC rendering)
    pytest.importorskip("numba")
    from superr.qp import StageQP

    r, pb = reach_problem(4)
    s = superr.Solver(pb, qp="riccati")
    lin = s.linearize(np.tile(r.x0, (5, 1)), np.tile(r.u0, (4, 1)), r.model.p_nominal)
    zero = [np.zeros(cv.g.shape) for cv in lin.cons]
    assert all(cv.g.flags.c_contiguous for cv in lin.cons)
    qp = s.build_qp(s.structure, lin, r.x0, zero, s.backend)
    assert isinstance(qp, StageQP) and s.backend._stages.staged is qp
    assert s.structure.rendered is None  # (no CSC matrices were made)


def test_frame_cost_gauss_newton_gradient():
    r = load("ur5", dt=0.02)
    m, N = r.model, 3
    cost = FramePositionCost(r.ee_frame, (0.3, 0.2, 0.4), 2.0, 5.0, Q=0.1, x_ref=r.x0)
    d = cost.create_data(m, N)
    rng = np.random.default_rng(4)
    xs = np.stack([m.integrate(r.x0, 0.2 * rng.standard_normal(m.ndx)) for _ in range(N + 1)])
    us = rng.standard_normal((N, m.nu))
    gx = cost.quadratic(d, xs, us)[0]
    for k in (0, N):
        def J(y, k=k):
            z = xs.copy()
            z[k] = y
            return np.array(cost.value(d, z, us))
        np.testing.assert_allclose(gx[k], _fd_tangent(m, J, xs[k]), rtol=1e-5, atol=1e-7)


# -- the reach problem: D-TO, SuperR-TO and a short MPC ------------------------------------------
@pytest.fixture(scope="module")
def reach():
    return reach_problem(20, robot=load("panda", dt=0.02, payload=Payload(
        "panda_hand", 0.2, uncertain="mass")))


def _sources(n):
    return [StateEstimate(1e-6 * np.eye(14)), Parameters(np.diag([0.05] * n)),
            ProcessNoise(1e-8 * np.eye(14))]


def test_reach_trajectory_optimisation(reach):
    r, prob = reach
    solver = superr.Solver(prob, tol=1e-4)
    d = solver.solve(r.x0)
    assert d.status in ("solved", "max_iter") and d.violation < 1e-6
    assert np.linalg.norm(r.frame_position(d.xs[-1]) - TARGET) < 0.02
    s = solver.solve(r.x0, sources=_sources(1), delta=0.05)
    assert s.violation < 1e-6
    table = next(b for c, b in zip(prob.constraints, s.backoffs, strict=True)
                 if c.name == "table")
    assert np.all(table[1:] > 0)  # the table's rows are tightened by the uncertainty
    z_d = [r.frame_position(x)[2] for x in d.xs[1:-1]]
    z_s = [r.frame_position(x)[2] for x in s.xs[1:-1]]
    assert min(z_s) >= min(z_d) - 1e-9 and min(z_d) >= Z_TABLE - 1e-6


def test_reach_mpc_moves_towards_the_target(reach):
    r, prob = reach
    mpc = superr.MPC(prob, sources=_sources(1), delta=0.05, control_dt=0.01)
    plant = load("panda", dt=0.01, payload=Payload("panda_hand", 0.2, uncertain="mass")).model
    x, p = r.x0.copy(), r.model.p_nominal
    mpc.reset(x, p)
    e0 = np.linalg.norm(r.frame_position(x) - TARGET)
    for i in range(30):
        res = mpc.step(superr.Estimate(x, 1e-6 * np.eye(14), p, np.diag([0.05]), t=0.01 * i))
        assert np.all(np.abs(res.u) <= r.u_max + 1e-9)
        x = plant.step(x, res.u, p)
        assert r.frame_position(x)[2] >= Z_TABLE - 1e-3
    assert np.linalg.norm(r.frame_position(x) - TARGET) < 0.5 * e0


def test_obstacle_estimate_on_frame_spheres():
    r, prob0 = reach_problem(20)
    obs = FrameSphereObstacle((0.35, 0.15, 0.65), 0.05, ["panda_hand"], 0.06)
    prob = superr.ShootingProblem(r.model, 20, prob0.cost, prob0.constraints + [obs])
    solver = superr.Solver(prob, tol=1e-4)
    plan = solver.solve(r.x0, sources=[ObstacleEstimate(obs, covs=1e-4 * np.eye(3))],
                        delta=0.05)
    b = plan.backoffs[-1]
    assert np.all(b > 0) and b.shape == (20, 1)
    g = obs.evaluate(prob.data_of(obs), plan.xs[1:], None).g
    assert plan.violation < 1e-6 and np.all(g + b <= 1e-5)  # the tightened rows hold


def test_shared_frame_kinematics_match_a_fresh_computation():
    """The batch derivative fills the frames the cost and table asked for; what they read
    from it equals forward kinematics, and states changed in place are recomputed."""
    r, prob = reach_problem(6)
    m, rng = r.model, np.random.default_rng(8)
    xs = np.stack([m.integrate(r.x0, 0.3 * rng.standard_normal(m.ndx)) for _ in range(7)])
    us = np.tile(r.u0, (6, 1))
    lin = prob.linearize(xs, us, m.p_nominal)  # fills m.kinematics at xs
    kin = m.kinematics
    P, J = kin.compute(xs, kin.fids)
    idx = np.arange(len(kin.fids))
    for rows in (slice(None), slice(1, 6)):
        Pc, Jc = kin.get(xs[rows], idx)
        np.testing.assert_allclose(Pc, P[rows], atol=1e-14)
        np.testing.assert_allclose(Jc, J[rows], atol=1e-14)
    table = prob.constraints[2]
    g = lin.cons[2].g[:, 0]
    np.testing.assert_allclose(g, Z_TABLE - P[1:6, 0, 2], atol=1e-14)
    xs[3, :7] += 0.1  # in place: the cached values no longer apply
    g2 = table.evaluate(prob.data_of(table), xs[1:6], None).g[:, 0]
    assert abs(g2[2] - g[2]) > 1e-4
    np.testing.assert_allclose(g2[2], Z_TABLE - r.frame_position(xs[3])[2], atol=1e-14)


def test_pose_for_the_viewer():
    iris = load("iris", dt=0.02)
    m = iris.model
    x = m.integrate(iris.x0, np.r_[0.1, 0.2, 0.3, 0.4, -0.2, 0.1, np.zeros(6)])
    pos, quat = m.pose(x)
    np.testing.assert_allclose(pos, x[:3], atol=1e-12)  # the base frame is the root joint's
    np.testing.assert_allclose(quat, np.r_[x[6], x[3:6]] * np.sign(quat[0] * x[6]), atol=1e-12)
    assert m.visual().kind == "mesh" and m.visual().mesh_path.endswith("iris.stl")
    panda = load("panda", dt=0.02)
    np.testing.assert_allclose(panda.model.pose(panda.x0)[0], panda.frame_position(panda.x0))
    with pytest.raises(InputError, match="^x:"):
        panda.model.pose(np.zeros(3))
