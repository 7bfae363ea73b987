"""A second robot, defined only by subclassing: a differential-drive robot with an uncertain
wheel radius plans around an uncertain obstacle (D-TO against SuperR-TO).

Robot: state ``x = [x, y, θ]`` ([m], [m], [rad], Euclidean, θ unwrapped), inputs the wheel
speeds ``u = [ω_l, ω_r]`` [rad/s], parameter ``p = [r_wheel]`` [m] (nominal 0.05, known to
σ = 2 mm), track width 0.3 m:

    v = r (ω_l + ω_r) / 2,   ω = r (ω_r - ω_l) / L,   ẋ = v cos θ,  ẏ = v sin θ,  θ̇ = ω

written as a ``DifferentialActionModelAbstract`` with analytic Jacobians, batch-first: one
call gets the states (n, 3) and inputs (n, 2) of every knot and fills stacks with a leading
knot axis, ``xdot`` (n, 3), ``fx`` (n, 3, 3), ``fu`` (n, 3, 2), ``fp`` (n, 3, 1); RK4
integrates it and chains the Jacobians of all knots at once (``superr bench diffdrive``
times an MPC step of this model against the same model written knot by knot). The
obstacle's centre is known from a noisy estimate (σ 3 cm), handed to the tightening by an
``ObstacleEstimate`` source (docs/howto.md shows how to write such a source).

Success is judged by open-loop Monte Carlo rollouts with sampled wheel radius, initial state
and obstacle position (all rolled out at once: the model's ``calc_batch`` also takes one
wheel radius per row); a rollout fails if the robot's circle overlaps the obstacle at any
knot. Both plans are open loop (K = 0); SuperR-TO uses δ = 0.05 per row and knot and is
warm-started from D-TO. The cost pulls the wheels towards a 10 rad/s cruise (a well-posed
SQP: with tiny input weights the full-step SQP can cycle).

The model supplies its pose (``(x, y, 0)`` and the heading θ as a quaternion) and its look
(a box), so the standard viewer and replay show it: ``--viz`` serves a meshcat replay of
SuperR-TO's plan (the robot driving it, its δ position ellipsoids, D-TO's plan in green, the
obstacle with its centre's δ ellipsoid) on 127.0.0.1, ``--html FILE`` writes the same scene
as a self-contained HTML file.

Run ``python examples/diff_drive.py`` (``--fast`` for a quick run, ``--viz`` for meshcat,
``--html FILE`` for a static page).
"""

from __future__ import annotations

import argparse

import numpy as np

import superr
from superr.actions import DifferentialActionModelAbstract, IntegratedActionModelRK4
from superr.actions.visual import Visual, planar_poses
from superr.constraints import InputBounds, SphereObstacle
from superr.costs import QuadraticCost
from superr.uncertainty import ObstacleEstimate, Parameters, StateEstimate

TRACK = 0.3            # [m] distance between the wheels
R_WHEEL = 0.05         # [m] nominal wheel radius
SIGMA_R = 0.002        # [m] wheel-radius uncertainty
OMEGA_MAX = 13.0       # [rad/s] wheel-speed bound (0.65 m/s forward)
DT, N = 0.1, 40        # [s], knots (a 4 s horizon)
OMEGA_CRUISE = 10.0    # [rad/s] wheel-speed reference (0.5 m/s)
X0 = np.array([0.0, 0.0, 0.0])
GOAL = np.array([2.0, 0.0, 0.0])
SX0 = np.diag([0.02, 0.02, 0.02]) ** 2        # initial-state estimate [m², m², rad²]
OBSTACLE = np.array([1.0, 0.04])               # [m] estimated centre
OBSTACLE_RADIUS, ROBOT_RADIUS = 0.2, 0.15      # [m]
S_OBSTACLE = 0.03**2 * np.eye(2)               # [m²] centre estimate covariance
D_TO_COLOR = 0x2CA02C                           # D-TO's plan in the viewer (green)


class DiffDriveDynamics(DifferentialActionModelAbstract):
    """Unicycle kinematics driven by wheel speeds, ``ẋ = f_c(x, u, r)``, batch-first: each
    call gets every knot, ``xs`` (n, 3) and ``us`` (n, 2), and fills (n, ...) stacks."""

    parameter_names = ("r_wheel",)

    def __init__(self, track=TRACK, r_wheel=R_WHEEL):
        super().__init__(3, nu=2, npar=1, p_nominal=[r_wheel])
        self.track = float(track)  # [m]

    def calc_batch(self, bdata, xs, us, p):
        """``bdata.xdot`` (n, 3) = ``(v cos θ, v sin θ, ω)`` at every knot; ``p`` (1,), or
        (n, 1): one wheel radius per row (the Monte Carlo rolls out all samples at once)."""
        r, th = p[..., 0], xs[:, 2]
        v = 0.5 * r * (us[:, 0] + us[:, 1])  # [m/s]
        bdata.xdot[:, 0] = v * np.cos(th)
        bdata.xdot[:, 1] = v * np.sin(th)
        bdata.xdot[:, 2] = (r / self.track) * (us[:, 1] - us[:, 0])  # [rad/s]

    def calc_diff_batch(self, bdata, xs, us, p):
        """``bdata.xdot`` and ``fx`` (n, 3, 3), ``fu`` (n, 3, 2), ``fp`` (n, 3, 1)."""
        r, L, th = p[0], self.track, xs[:, 2]
        c, s = np.cos(th), np.sin(th)
        w = 0.5 * (us[:, 0] + us[:, 1])  # v / r
        wc, ws, dw = w * c, w * s, (us[:, 1] - us[:, 0]) / L
        bdata.xdot[:, 0], bdata.xdot[:, 1], bdata.xdot[:, 2] = r * wc, r * ws, r * dw
        bdata.fx[:, 0, 2], bdata.fx[:, 1, 2] = -r * ws, r * wc  # the rest of fx is 0
        bdata.fu[:, 0, 0] = bdata.fu[:, 0, 1] = 0.5 * r * c
        bdata.fu[:, 1, 0] = bdata.fu[:, 1, 1] = 0.5 * r * s
        bdata.fu[:, 2] = (-r / L, r / L)
        bdata.fp[:, :, 0] = np.stack((wc, ws, dw), axis=1)

    def pose(self, x):
        """``(x, y, 0)`` [m] and the heading θ about z as a quaternion (w, x, y, z)."""
        pos, quat = self.poses(np.asarray(x, dtype=float).reshape(1, 3))
        return pos[0], quat[0]

    def poses(self, xs):
        """Positions (K, 3) [m] and quaternions (K, 4) of states ``xs`` (K, 3)."""
        xs = np.asarray(xs, dtype=float)
        if xs.ndim != 2 or xs.shape[1] != 3:
            raise superr.InputError("xs", "states of shape (K, 3)", str(xs.shape))
        return planar_poses(xs[:, :2], xs[:, 2])

    def visual(self):
        """A 26 × 30 × 10 cm box on the floor (the wheels are 0.3 m apart, along body y)."""
        return Visual("box", (0.26, TRACK, 0.1), position=(0.0, 0.0, 0.05))


def make_model(dt=DT):
    return IntegratedActionModelRK4(DiffDriveDynamics(), dt)


def build(qp="piqp"):
    """Problem, solver and the three uncertainty sources."""
    model = make_model()
    obstacle = SphereObstacle(OBSTACLE, OBSTACLE_RADIUS, robot_radius=ROBOT_RADIUS,
                              position=(0, 1), name="obstacle")
    cons = [obstacle, InputBounds(-OMEGA_MAX, OMEGA_MAX, name="wheels")]
    cost = QuadraticCost(Q=[0.0, 0.0, 1.0], R=0.03, QT=[300.0, 300.0, 1.0], x_ref=GOAL,
                         u_ref=[OMEGA_CRUISE, OMEGA_CRUISE])
    problem = superr.ShootingProblem(model, N, cost, cons)
    sources = [StateEstimate(SX0), Parameters(SIGMA_R**2),
               ObstacleEstimate(obstacle, covs=S_OBSTACLE)]
    return problem, superr.Solver(problem, qp=qp), sources


def monte_carlo(model, us, n, rng):
    """Fraction of ``n`` open-loop rollouts of ``us`` that keep clear of the obstacle, each
    with its own sampled start, wheel radius and obstacle centre: all ``n`` rolled out at
    once, one row per rollout."""
    draws = [(rng.multivariate_normal(X0, SX0), rng.normal(R_WHEEL, SIGMA_R),
              rng.multivariate_normal(OBSTACLE, S_OBSTACLE)) for _ in range(n)]
    x, r, c = (np.array(a) for a in zip(*draws, strict=True))  # (n, 3), (n,), (n, 2)
    b, clear = model.create_batch_data(n), np.inf
    for u in us:  # one step of every rollout
        clear = np.minimum(clear, np.linalg.norm(x[:, :2] - c, axis=1))
        model.calc_batch(b, x, np.tile(u, (n, 1)), r[:, None])
        x = b.xnext.copy()
    clear = np.minimum(clear, np.linalg.norm(x[:, :2] - c, axis=1))
    return float(np.mean(clear > OBSTACLE_RADIUS + ROBOT_RADIUS))


def clearance(xs):
    """Smallest free distance [m] of a planned path to the estimated obstacle."""
    return float(np.min(np.linalg.norm(xs[:, :2] - OBSTACLE, axis=1))
                 - OBSTACLE_RADIUS - ROBOT_RADIUS)


def replay_record(plan, delta):
    """A replay record (:mod:`superr.viz.replay`) of a plan: the robot drives it nominally,
    with the δ ellipsoids of its position covariance and of the obstacle's centre."""
    return {"experiment": "diff_drive", "method": "SuperR-TO", "trial": 0,
            "model": "diff_drive", "dt": DT, "delta": delta, "t": DT * np.arange(N + 1),
            "x": plan.xs, "plans": {"k": [0], "xs": [plan.xs], "Sx_pos": [plan.Sx[:, :2, :2]]},
            "scene": {"obstacles": [{"radius": OBSTACLE_RADIUS, "centers": [[*OBSTACLE, 0.0]],
                                     "cov": [S_OBSTACLE], "height": 0.3}],
                      "robot_radius": ROBOT_RADIUS}}


def show(det, rob, delta, model, *, html=None, live=True):
    """The replay of SuperR-TO's plan and D-TO's plan (green) in a meshcat scene served on
    127.0.0.1: written to ``html`` (a path) if given, and shown ``live`` until Enter."""
    from superr.viz.meshcat import MeshcatScene
    from superr.viz.replay import play

    with MeshcatScene() as scene:
        play(replay_record(rob, delta), scene, model=model)
        scene.set_line("D-TO", model.poses(det.xs)[0], color=D_TO_COLOR)
        if html:
            print(f"wrote {scene.save_html(html)}")
        if live:
            print(f"meshcat: {scene.url()}")
            input("press Enter to quit ")


def main(fast=False, viz=False, seed=0, html=None):
    problem, solver, sources = build()
    model = problem.model
    det = solver.solve(X0)                                      # D-TO: no uncertainty
    delta = 0.05                                                # risk per row and knot
    rob = solver.solve(X0, sources=sources, delta=delta, xs=det.xs, us=det.us)  # SuperR-TO
    n = 200 if fast else 1000
    out = {}
    for label, plan in (("D-TO", det), ("SuperR-TO", rob)):
        rate = monte_carlo(model, plan.us, n, np.random.default_rng(seed))
        out[label] = dict(status=plan.status, cost=plan.cost, clearance=clearance(plan.xs),
                          max_wheel_speed=float(np.max(np.abs(plan.us))), success=rate,
                          plan=plan)
        print(f"{label:10s} status {plan.status:9s} cost {plan.cost:8.3f} "
              f"clearance {100 * out[label]['clearance']:5.1f} cm  "
              f"success {100 * rate:5.1f}% of {n} rollouts")
    if viz or html:
        show(det, rob, delta, model, html=html, live=viz)
    return out


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--fast", action="store_true", help="200 rollouts instead of 1000")
    ap.add_argument("--viz", action="store_true", help="show the plans in meshcat")
    ap.add_argument("--html", metavar="FILE", default=None,
                    help="write the scene as a self-contained HTML file")
    a = ap.parse_args()
    main(fast=a.fast, viz=a.viz, html=a.html)
