"""The Panda reach problem of issue 26, as the peer (Crocoddyl + mim_solvers) states it.

example-robot-data ``panda``, fingers locked at q0 (nq = nv = nu = 7); x0 = (q0, 0) with the
SRDF's q0; symplectic Euler, dt 0.02 s. Costs (the peer's ``w ½‖r‖²``, running terms × dt;
superr's costs carry no ½, so every weight here is halved):

- running: ``dt [100 ½‖hand − target‖² + 0.1 ½‖x − x0‖² + 1e-4 ½‖u − g(q0)‖²]``,
- terminal: ``1000 ½‖hand − target‖² + 0.1 ½‖x_N − x0‖²``,

``hand`` the world position of ``panda_hand``, target (0.45, 0.35, 0.40) m. Constraints:
``|u| ≤`` the URDF's effort limits on knots 0..N−1; the URDF's joint position limits and
hand z ≥ 0.30 m (a table) on knots 1..N−1.
"""

from __future__ import annotations

import numpy as np

from ..constraints import InputBounds
from ..constraints.frames import FrameHalfSpace, JointLimits
from ..problem import ShootingProblem
from .costs import FramePositionCost
from .loader import Robot, load

__all__ = ["TARGET", "Z_TABLE", "reach_problem"]

TARGET = np.array([0.45, 0.35, 0.40])  # [m] world
Z_TABLE = 0.30  # [m] the hand stays above it
W_GOAL, W_GOAL_T, W_X, W_U = 100.0, 1000.0, 0.1, 1e-4


def reach_problem(N: int, *, robot: Robot | None = None, dt: float = 0.02, target=TARGET):
    """``(robot, problem)``: the reach problem of horizon ``N`` (module docstring).

    ``robot`` defaults to ``load("panda", dt=dt)``; pass one loaded with a ``payload`` for
    SuperR-TO with parameter uncertainty (the problem is the same).
    """
    r = load("panda", dt=dt) if robot is None else robot
    dt = r.model.dt
    cost = FramePositionCost(r.ee_frame, target, 0.5 * W_GOAL * dt, 0.5 * W_GOAL_T,
                             Q=0.5 * W_X * dt, QT=0.5 * W_X, R=0.5 * W_U * dt,
                             x_ref=r.x0, u_ref=r.u0)
    inner = range(1, N)
    cons = [InputBounds(r.u_min, r.u_max, name="torque"),
            JointLimits(velocity=False, knots=inner, name="joint limits"),
            FrameHalfSpace(r.ee_frame, (0.0, 0.0, -1.0), -Z_TABLE, knots=inner, name="table")]
    return r, ShootingProblem(r.model, N, cost, cons)
