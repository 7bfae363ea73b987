"""``superr bench quadrotor`` and ``superr bench obstacle``: MPC steps of the paper's
quadrotor experiments, closed loop on the nominal plant."""

from __future__ import annotations

import numpy as np

from ..kernels import get_kernels
from ..qp import DEFAULT_QP
from .common import compiled_kernels, first_step, loop_row


def nominal_loop(mpc, x0, reference, control_dt):
    """The bench's loop: the nominal plant, no noise, no saturation, perfect estimation."""
    from ..actions.quadrotor import QuadrotorModel
    from ..experiments.closed_loop import P_NOMINAL
    from ..sim import ClosedLoop, PerfectEstimator, Plant

    plant = Plant(QuadrotorModel(control_dt), x0, P_NOMINAL)
    est = PerfectEstimator(plant, Sx=1e-4 * np.eye(12), p=P_NOMINAL)
    return ClosedLoop(plant, est, mpc, reference=reference)


def bench_quadrotor(repeats: int = 300, qp: str = DEFAULT_QP, Ns=(8, 20, 40, 80),
                    methods=("D-MPC", "SuperR-MPC"), warmup: int = 20) -> dict:
    """MPC iterations on the racetrack, closed loop on the nominal plant, by N and method.

    Each row: median / p90 of the step time (``timings["total"]``) over ``repeats``
    consecutive steps (after ``warmup`` steps), and the median of each phase.
    """
    compiled_kernels()
    from ..experiments import racetrack as rt
    from ..experiments.closed_loop import build_mpc, hover_state

    rows = []
    for N in Ns:
        for method in methods:
            mpc = build_mpc(method, rt.walls(), N=N, dt=0.025, control_dt=0.01, delta=0.02,
                            Sp=5e-4 * np.eye(4), qp=qp)
            loop = nominal_loop(mpc, hover_state([0, 0, 1]), rt.make_reference(N, 0.025),
                                 0.01)
            first = first_step(loop, hover_state([0, 0, 1]))
            rows.append({"method": method, "N": N,
                         **loop_row([loop.run(repeats + warmup)], warmup),
                         "first_call_ms": first})
    return {"benchmark": "quadrotor", "qp": qp, "kernels": get_kernels(), "repeats": repeats,
            "rows": rows}


def bench_obstacle(repeats: int = 300, qp: str = DEFAULT_QP, counts=(1, 10),
                   methods=("D-MPC", "SuperR-MPC"), warmup: int = 20,
                   episode: int = 200) -> dict:
    """MPC iterations of the obstacle experiment (N 8, Δt 0.05, 50 Hz) with 1 and 10
    uncertain obstacles (fixed 5e-3 I centre covariance), closed loop on the nominal plant.

    The robot flies the line in episodes of ``episode`` steps (4 s), each from the start
    with a fresh warm start, so the steps keep passing the obstacle.
    """
    compiled_kernels()
    from ..constraints import CylinderWall
    from ..experiments import obstacle as ob
    from ..experiments.closed_loop import build_mpc, hover_state
    from ..uncertainty import ObstacleEstimate

    s = ob.SETTINGS
    rows = []
    for n in counts:
        for method in methods:
            # the experiment's obstacle plus n-1 more beside the line
            centers = [s["obstacle"][:2]] + [[0.3 + 0.25 * i, 1.2 * (-1) ** i]
                                             for i in range(n - 1)]
            cons = [CylinderWall(c, s["radius"], robot_radius=s["robot_radius"],
                                 name=f"obstacle{i}") for i, c in enumerate(centers)]
            extra = ([ObstacleEstimate(c, covs=s["obstacle_meas_cov"]) for c in cons]
                     if method == "SuperR-MPC" else [])
            mpc = build_mpc(method, cons, N=s["N"], dt=s["dt"], control_dt=s["control_dt"],
                            delta=s["delta"], Sp=s["Sp"] * np.eye(4), qp=qp, hardware=True,
                            extra_sources=extra)
            loop = nominal_loop(mpc, hover_state(s["start"]),
                                 ob.make_reference(s["N"], s["dt"]), s["control_dt"])
            first = first_step(loop, hover_state(s["start"]))
            results, left = [], repeats + warmup
            while left > 0:
                loop.plant.x, loop.plant.t = hover_state(s["start"]), 0.0
                results.append(loop.run(min(episode, left)))
                left -= results[-1].steps
            rows.append({"method": f"{method} ({n} obstacle{'s' if n > 1 else ''})",
                         "N": s["N"], "obstacles": n, **loop_row(results, warmup),
                         "first_call_ms": first})
    return {"benchmark": "obstacle", "qp": qp, "kernels": get_kernels(), "repeats": repeats,
            "rows": rows}
