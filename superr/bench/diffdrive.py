"""``superr bench diffdrive``: MPC steps of a user's own NumPy model, the diff-drive robot of
``examples/diff_drive.py``, closed loop on the nominal plant.

The model is the example's: unicycle kinematics driven by wheel speeds with an uncertain
wheel radius, RK4. It is timed in three forms, the same maths each time:

- ``batch-first``: as the example writes it (``calc_batch`` / ``calc_diff_batch`` over
  arrays with a leading knot axis), integrated for all knots at once;
- ``per-knot model``: the same dynamics written knot by knot (``calc`` / ``calc_diff``),
  looped over by the default batch methods, the integrator still batched;
- ``knot by knot``: the per-knot model with the integrator called knot by knot too (what
  every user model paid before the batch-first form).

The task: start at rest at the origin, track a reference moving along the x axis at
0.5 m/s towards (2, 0), past an obstacle of radius 0.2 m at (1.0, 0.04) whose centre is
known to σ 3 cm; wheel speeds bounded by 13 rad/s. N knots of 0.1 s, replanned at 20 Hz
(control period 0.05 s) with one SQP iteration per step; D-MPC has no source, SuperR-MPC
the state estimate, the wheel radius and the obstacle's centre (δ 0.05). The robot drives
the line in episodes of ``episode`` steps (4 s), each from the start with a fresh warm
start, so the steps keep passing the obstacle.
"""

from __future__ import annotations

import numpy as np

from ..actions import ActionModelAbstract, DifferentialActionModelAbstract
from ..actions import IntegratedActionModelRK4 as RK4
from ..kernels import get_kernels
from ..qp import DEFAULT_QP
from .common import compiled_kernels, first_step, loop_row

TRACK, R_WHEEL, SIGMA_R = 0.3, 0.05, 0.002  # [m] track width, wheel radius and its σ
DT, CONTROL_DT, SPEED = 0.1, 0.05, 0.5       # [s] knots, [s] control period, [m/s] reference
GOAL = 2.0                                    # [m] where the reference stops, on the x axis
SX0 = np.diag([0.02, 0.02, 0.02]) ** 2        # [m², m², rad²] state estimate
OBSTACLE, S_OBSTACLE = (1.0, 0.04), 0.03**2 * np.eye(2)  # [m] centre, [m²] its covariance


class DiffDriveDynamics(DifferentialActionModelAbstract):
    """``examples/diff_drive.py``'s model, batch-first (``xs`` (n, 3), ``us`` (n, 2))."""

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


class DiffDrivePerKnot(DifferentialActionModelAbstract):
    """The same dynamics written knot by knot (``x`` (3,), ``u`` (2,)): the example before."""

    parameter_names = ("r_wheel",)

    def __init__(self, track=TRACK, r_wheel=R_WHEEL):
        super().__init__(3, nu=2, npar=1, p_nominal=[r_wheel])
        self.track = float(track)  # [m]

    def calc(self, data, x, u, p):
        """``data.xdot`` (3,) at one knot."""
        r, c, s = p[0], np.cos(x[2]), np.sin(x[2])
        v = 0.5 * r * (u[0] + u[1])
        data.xdot[:] = (v * c, v * s, r * (u[1] - u[0]) / self.track)

    def calc_diff(self, data, x, u, p):
        """``data.xdot`` and ``fx`` (3, 3), ``fu`` (3, 2), ``fp`` (3, 1) at one knot."""
        self.calc(data, x, u, p)
        r, c, s, L = p[0], np.cos(x[2]), np.sin(x[2]), self.track
        v = 0.5 * r * (u[0] + u[1])
        data.fx[:] = 0.0
        data.fx[0, 2], data.fx[1, 2] = -v * s, v * c
        data.fu[:] = ((0.5 * r * c, 0.5 * r * c), (0.5 * r * s, 0.5 * r * s), (-r / L, r / L))
        data.fp[:, 0] = (0.5 * (u[0] + u[1]) * c, 0.5 * (u[0] + u[1]) * s, (u[1] - u[0]) / L)


class KnotByKnotRK4(RK4):
    """RK4 whose batch methods loop over its per-knot ones (no batched chaining)."""

    calc_batch = ActionModelAbstract.calc_batch
    calc_diff_batch = ActionModelAbstract.calc_diff_batch


#: the forms timed: (row label, the integrated model of a time step)
FORMS = {"batch-first": lambda dt: RK4(DiffDriveDynamics(), dt),
         "per-knot model": lambda dt: RK4(DiffDrivePerKnot(), dt),
         "knot by knot": lambda dt: KnotByKnotRK4(DiffDrivePerKnot(), dt)}


def reference(N, dt=DT):
    """``ref(t)`` → (N+1, 3) states along the x axis at ``SPEED`` from ``t``, up to ``GOAL``."""
    ks = dt * np.arange(N + 1)

    def ref(t):
        out = np.zeros((N + 1, 3))
        out[:, 0] = np.minimum(SPEED * (t + ks), GOAL)
        return out
    return ref


def build_loop(form, method, N, qp=DEFAULT_QP):
    """The closed loop of one row: the ``form``'s model, the ``method``'s MPC at ``N``."""
    from ..constraints import InputBounds, SphereObstacle
    from ..costs import QuadraticCost
    from ..mpc import MPC
    from ..problem import ShootingProblem
    from ..sim import ClosedLoop, PerfectEstimator, Plant
    from ..uncertainty import ObstacleEstimate, Parameters, StateEstimate

    make = FORMS[form]
    obstacle = SphereObstacle(OBSTACLE, 0.2, robot_radius=0.15, position=(0, 1),
                              name="obstacle")
    cost = QuadraticCost(Q=[10.0, 10.0, 0.1], R=0.03, QT=[10.0, 10.0, 0.1],
                         u_ref=[SPEED / R_WHEEL] * 2)
    problem = ShootingProblem(make(DT), N, cost,
                              [obstacle, InputBounds(-13.0, 13.0, name="wheels")])
    sources = ([] if method == "D-MPC" else
               [StateEstimate(SX0), Parameters(SIGMA_R**2),
                ObstacleEstimate(obstacle, covs=S_OBSTACLE)])
    mpc = MPC(problem, sources, delta=0.05, qp=qp, control_dt=CONTROL_DT)
    plant = Plant(make(CONTROL_DT), np.zeros(3), [R_WHEEL])
    est = PerfectEstimator(plant, Sx=SX0, p=[R_WHEEL], Sp=[[SIGMA_R**2]])
    return ClosedLoop(plant, est, mpc, reference=reference(N))


def bench_diffdrive(repeats: int = 300, qp: str = DEFAULT_QP, Ns=(20,),
                    methods=("D-MPC", "SuperR-MPC"), forms=tuple(FORMS), warmup: int = 20,
                    episode: int = 80) -> dict:
    """MPC steps of the diff-drive robot by form of its model, N and method.

    Each row: median / p90 of the step time (``timings["total"]``) over ``repeats`` steps
    (after ``warmup``), in episodes of ``episode`` steps from the start, and the median of
    each phase.
    """
    compiled_kernels()
    rows = []
    for form in forms:
        for N in Ns:
            for method in methods:
                loop = build_loop(form, method, N, qp)
                first = first_step(loop, np.zeros(3))
                results, left = [], repeats + warmup
                while left > 0:
                    loop.plant.x, loop.plant.t = np.zeros(3), 0.0
                    results.append(loop.run(min(episode, left)))
                    left -= results[-1].steps
                rows.append({"method": f"{method} ({form})", "N": N, "form": form,
                             **loop_row(results, warmup), "first_call_ms": first})
    return {"benchmark": "diffdrive", "qp": qp, "kernels": get_kernels(), "repeats": repeats,
            "rows": rows}
