"""``superr bench arm``: MPC steps on the Panda reach problem of issue 26, closed loop.

The problem is :func:`superr.robots.reach.reach_problem` (the one the peer
``peers/panda_mim.py``, Crocoddyl + mim_solvers CSQP, solves): dt 0.02 s, N 20 and 40; the
MPC runs at 100 Hz (half a knot per step), one SQP iteration per step (RTI), on a plant of
the same nominal dynamics stepped at 0.01 s, from x0, for at least 300 steps (3 s).

- D-MPC: no sources.
- SuperR-MPC: the state estimate (1e-6 I), the mass of a payload at the hand (nominal 0 kg,
  variance 0.05 kg²: the plant carries none) and process noise (1e-8 I), δ = 0.05.

Both solve the hard QP first (``MPC(soft=False)``: the peer's constraints are hard too) and
the exact-penalty QP only when that is infeasible (never on this problem). The MPC's default,
the exact-penalty QP at every step, gives each of the 15 state rows of a knot an ℓ1 slack
(285 slacks at N 20); the interior point then takes 9 iterations instead of 6 (cold 14
against 10) and each costs 20 % more: 1.8 against 1.0 ms per QP at N 20.

Each row is timed by the steps' own ``timings`` (phases as in ``superr bench quadrotor``);
its notes give the hand's distance to the target at 3 s, the largest violation of the
torque, joint and table limits over the run, the steps whose first (hard) QP was not solved,
and the median time of the derivatives of all ``N + 1`` knots alone (``problem.linearize``:
dynamics, cost and constraint Jacobians, the peer's ``problem.calcDiff``).
"""

from __future__ import annotations

import time

import numpy as np

from ..kernels import get_kernels
from ..qp import DEFAULT_QP
from .common import compiled_kernels, first_call, phases_ms, stats

STEPS = 300  # 3 s at 100 Hz
SX, SP, SQ = 1e-6, 0.05, 1e-8
SOFT = False  # hard QP first, the exact-penalty one as the fallback (module docstring)


def _mpc(N, method, qp):
    import superr
    from superr.robots import Payload, load
    from superr.robots.reach import reach_problem
    from superr.uncertainty import Parameters, ProcessNoise, StateEstimate

    payload = Payload("panda_hand", 0.0, uncertain="mass") if method != "D-MPC" else None
    robot, problem = reach_problem(N, robot=load("panda", dt=0.02, payload=payload))
    nd = robot.model.ndx
    sources = [] if method == "D-MPC" else [
        StateEstimate(SX * np.eye(nd)), Parameters(SP * np.eye(1)), ProcessNoise(SQ * np.eye(nd))]
    mpc = superr.MPC(problem, sources=sources, delta=0.05, qp=qp, control_dt=0.01,
                     soft=SOFT)
    return robot, problem, mpc


def reach_loop(N, method, steps=STEPS, qp=DEFAULT_QP) -> dict:
    """One closed loop: per-step timings, the outcome, and the first command's wall time."""
    import superr
    from superr.robots import load
    from superr.robots.reach import TARGET, Z_TABLE

    robot, problem, mpc = _mpc(N, method, qp)
    m = robot.model
    plant = load("panda", dt=0.01).model
    x, p = robot.x0.copy(), m.p_nominal
    Sx, Sp = SX * np.eye(m.ndx), (SP * np.eye(m.npar) if m.npar else None)
    t0 = time.perf_counter()
    mpc.reset(x, p)
    timings, viol, fallback = [], 0.0, 0
    for i in range(steps):
        res = mpc.step(superr.Estimate(x, Sx, p, Sp, t=0.01 * i))
        if i == 0:
            first = (time.perf_counter() - t0) * 1e3
        timings.append(res.timings)
        fallback += res.qp_status != "solved"  # the first QP failed: a fallback QP ran
        x = plant.step(x, res.u, np.zeros(0))
        z = robot.frame_position(x)[2]
        viol = max(viol, Z_TABLE - z, np.max(robot.q_lower - x[:7]),
                   np.max(x[:7] - robot.q_upper), np.max(np.abs(res.u) - robot.u_max))
    err = float(np.linalg.norm(robot.frame_position(x) - TARGET))
    lin = _linearize_ms(problem, mpc)
    return {"timings": timings, "error_m": err, "violation": float(viol), "first_ms": first,
            "linearize_ms": lin, "fallbacks": fallback}


def _linearize_ms(problem, mpc, reps=100):
    """Median [ms] of ``problem.linearize`` at the MPC's last plan (all knots' Jacobians)."""
    xs, us, p = mpc.xs, mpc.us, mpc.p
    out = []
    for _ in range(reps):
        out.append(first_call(lambda: problem.linearize(xs, us, p))[1])
    return float(np.median(out))


def bench_arm(repeats: int = 280, qp: str = DEFAULT_QP, Ns=(20, 40),
              methods=("D-MPC", "SuperR-MPC"), warmup: int = 20) -> dict:
    """Rows by N and method: step median / p90 over ``repeats`` steps after ``warmup``,
    phases, first call, and the notes (module docstring)."""
    compiled_kernels()
    from ..solver import PHASES

    rows = []
    for N in Ns:
        for method in methods:
            run = reach_loop(N, method, steps=max(STEPS, repeats + warmup), qp=qp)
            tm = run["timings"][warmup:warmup + repeats]
            total = np.array([t["total"] for t in tm])
            ph = {k: np.array([t.get(k, 0.0) for t in tm]) for k in PHASES}
            st = stats(total)
            rows.append({"method": method, "N": N, "median_ms": st["median_ms"],
                         "p90_ms": st["p90_ms"], "mean_ms": st["mean_ms"],
                         "phases_ms": phases_ms(total, ph), "first_call_ms": run["first_ms"],
                         "error_m": run["error_m"], "violation": run["violation"],
                         "linearize_ms": run["linearize_ms"],
                         "notes": (f"hand error {100 * run['error_m']:.2f} cm at 3 s, max "
                                   f"violation {run['violation']:.1e}, derivatives of "
                                   f"{N + 1} knots {run['linearize_ms']:.3f} ms, first QP "
                                   f"unsolved in {run['fallbacks']} steps")})
    return {"benchmark": "arm", "qp": qp, "kernels": get_kernels(), "repeats": repeats,
            "rows": rows}
