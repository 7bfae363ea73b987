"""``superr bench``: wall-time medians and p90 of solves, split by phase (never a test).

Trajectory optimisation (``toy``) is timed with ``time.perf_counter`` around whole solves;
MPC steps (``quadrotor``, ``obstacle``) run in a :class:`superr.sim.ClosedLoop` and are
timed by the step's own ``timings["total"]``. The phase split comes from the solver's own
accounting (derivatives, gains, sensitivities, QP build, QP solve) plus ``other``, the rest
of each step or solve, so that the phases add up to the total (each phase's column is the
median of its per-step values).

Trajectory-optimisation rows also have ``sqp_iteration_ms``: the median time of one SQP
iteration (the solver's iterations alone, per iteration: the phases and their bookkeeping,
without the solve's set-up and the covariances it reports at the final trajectory).

Every row also has ``first_call_ms``: the wall time of the row's first call, what a user
waits for before the first answer — the first solve (``toy``), or the MPC's warm start plus
its first step (``quadrotor``, ``obstacle``: one step of the closed loop, after which the
plant starts over). In the first row of a process it includes loading the compiled kernels
of :mod:`superr.kernels` from numba's on-disk cache (or compiling them, the first time on a
machine); the result's ``kernels`` says which kernels ran.
"""

from __future__ import annotations

import time

import numpy as np

from .kernels import get_kernels
from .qp import DEFAULT_QP
from .solver import PHASES


def _stats(samples):
    a = np.asarray(samples) * 1e3
    return {"median_ms": float(np.median(a)), "p90_ms": float(np.percentile(a, 90)),
            "mean_ms": float(a.mean()), "n": int(a.size)}


def _phases_ms(total, phases) -> dict:
    """Median [ms] of each phase and of ``other = total - sum(phases)``, per step (s arrays)."""
    out = {k: float(np.median(phases[k]) * 1e3) for k in PHASES}
    out["other"] = float(np.median(total - sum(phases[k] for k in PHASES)) * 1e3)
    return out


def _loop_row(results, warmup: int) -> dict:
    """Statistics of the MPC steps of closed-loop runs (:class:`~superr.sim.LoopResult`),
    the first ``warmup`` steps left out."""
    def cat(k):
        return np.concatenate([r.timings.get(k, np.zeros(r.steps)) for r in results])[warmup:]

    total = cat("total")
    st = _stats(total)
    return {"median_ms": st["median_ms"], "p90_ms": st["p90_ms"], "mean_ms": st["mean_ms"],
            "phases_ms": _phases_ms(total, {k: cat(k) for k in PHASES})}


def _nominal_loop(mpc, x0, reference, control_dt):
    """The bench's loop: the nominal plant, no noise, no saturation, perfect estimation."""
    from .actions.quadrotor import QuadrotorModel
    from .experiments.closed_loop import P_NOMINAL
    from .sim import ClosedLoop, PerfectEstimator, Plant

    plant = Plant(QuadrotorModel(control_dt), x0, P_NOMINAL)
    est = PerfectEstimator(plant, Sx=1e-4 * np.eye(12), p=P_NOMINAL)
    return ClosedLoop(plant, est, mpc, reference=reference)


def _first(fn):
    """``(result, wall time [ms])`` of one call."""
    t = time.perf_counter()
    out = fn()
    return out, (time.perf_counter() - t) * 1e3


def _first_step(loop, x0) -> float:
    """Wall time [ms] of a fresh loop's first command (the MPC's warm start and its first
    step); the plant then starts over from ``x0``."""
    t = time.perf_counter()
    loop.run(1)
    ms = (time.perf_counter() - t) * 1e3
    loop.plant.x, loop.plant.t = np.array(x0, dtype=float), 0.0
    return ms


def _timed(fn, repeats, warmup=3):
    first = _first(fn)[1]
    for _ in range(warmup - 1):
        fn()
    wall, phases, per_it = [], {k: [] for k in PHASES}, []
    for _ in range(repeats):
        t = time.perf_counter()
        plan = fn()
        wall.append(time.perf_counter() - t)
        for k in PHASES:
            phases[k].append(plan.timings.get(k, 0.0))
        if "sqp" in plan.timings:
            per_it.append(plan.timings["sqp"] / max(plan.iterations, 1))
    out = _stats(wall)
    out["phases_ms"] = _phases_ms(np.asarray(wall), {k: np.asarray(v) for k, v in phases.items()})
    out["iterations"] = int(plan.iterations)
    if per_it:  # one SQP iteration: the solve's iterations alone, without its set-up and report
        out["sqp_iteration_ms"] = float(np.median(per_it) * 1e3)
        out["notes"] = (f"{out['iterations']} SQP iterations, "
                        f"{out['sqp_iteration_ms']:.3f} ms each")
    out["status"] = plan.status
    out["first_call_ms"] = first
    return out


def bench_toy(repeats: int = 200, qp: str = DEFAULT_QP) -> dict:
    """D-TO solve, SuperR-TO solve (δ 0.1, warm-started from D-TO) and the two together."""
    from .experiments import toy

    problem, solver, sources, x0 = toy.build(qp)
    det, first = _first(lambda: solver.solve(x0))
    rows = [
        {"method": "D-TO", **_timed(lambda: solver.solve(x0), repeats), "first_call_ms": first},
        {"method": "SuperR-TO (from D-TO warm start)",
         **_timed(lambda: solver.solve(x0, sources=sources, delta=0.1, xs=det.xs, us=det.us),
                  repeats)},
    ]

    def full():
        d = solver.solve(x0)
        s = solver.solve(x0, sources=sources, delta=0.1, xs=d.xs, us=d.us)
        for k in PHASES:
            s.timings[k] += d.timings[k]
        s.timings.pop("sqp", None)  # two solves: no one per-iteration figure
        return s

    rows.append({"method": "SuperR-TO total (D-TO + fixed point)", **_timed(full, repeats)})
    return {"benchmark": "toy", "qp": qp, "kernels": get_kernels(), "repeats": repeats,
            "rows": rows}


def bench_qp(repeats: int = 100, qp: str = DEFAULT_QP, Ns=(8, 20, 40, 80)) -> dict:
    """Every suitable QP backend (or those named in ``qp``, comma-separated) on the same
    recorded racetrack SuperR-MPC QP sequences: ``repeats`` MPC steps per horizon ``N``."""
    from .qp.survey import qp_comparison

    names = None if qp == DEFAULT_QP else [n.strip() for n in qp.split(",") if n.strip()]
    rows = qp_comparison(Ns, repeats, names)
    for r in rows:
        r["notes"] = (f"{r['qps']} QPs, {r['iterations']:.0f} iterations (median), "
                      f"{r['verdicts_differ']} verdicts differ from piqp's")
    return {"benchmark": "qp", "qp": qp if names else "every suitable backend",
            "kernels": get_kernels(), "repeats": repeats, "rows": rows}


def format_rows(result: dict) -> str:
    """The rows of a bench result as a text table (median, p90, first call, phases)."""
    lines = [f"superr bench {result['benchmark']} (qp={result['qp']}, "
             f"kernels={result.get('kernels', '?')}, {result['repeats']} repeats, one process)"]
    hdr = (f"{'method':44s} {'N':>3s} {'median':>8s} {'p90':>8s} {'first':>9s}  "
           "phases (median ms)")
    lines.append(hdr)
    for r in result["rows"]:
        ph = " ".join(f"{k}={v:.2f}" for k, v in r["phases_ms"].items())
        lines.append(f"{r['method']:44s} {str(r.get('N', '')):>3s} {r['median_ms']:7.2f}ms "
                     f"{r['p90_ms']:7.2f}ms {r.get('first_call_ms', float('nan')):7.1f}ms  {ph}"
                     + (f"  ({r['notes']})" if r.get("notes") else ""))
    return "\n".join(lines)


def bench_quadrotor(repeats: int = 300, qp: str = DEFAULT_QP, Ns=(8, 20, 40, 80),
                    methods=("D-MPC", "SuperR-MPC"), warmup: int = 20) -> dict:
    """MPC iterations on the racetrack, closed loop on the nominal plant, by N and method.

    Each row: median / p90 of the step time (``timings["total"]``) over ``repeats``
    consecutive steps (after ``warmup`` steps), and the median of each phase.
    """
    from .experiments import racetrack as rt
    from .experiments.closed_loop import build_mpc, hover_state

    rows = []
    for N in Ns:
        for method in methods:
            mpc = build_mpc(method, rt.walls(), N=N, dt=0.025, control_dt=0.01, delta=0.02,
                            Sp=5e-4 * np.eye(4), qp=qp)
            loop = _nominal_loop(mpc, hover_state([0, 0, 1]), rt.make_reference(N, 0.025),
                                 0.01)
            first = _first_step(loop, hover_state([0, 0, 1]))
            rows.append({"method": method, "N": N,
                         **_loop_row([loop.run(repeats + warmup)], warmup),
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
    from .constraints import CylinderWall
    from .experiments import obstacle as ob
    from .experiments.closed_loop import build_mpc, hover_state
    from .uncertainty import ObstacleEstimate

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
            loop = _nominal_loop(mpc, hover_state(s["start"]),
                                 ob.make_reference(s["N"], s["dt"]), s["control_dt"])
            first = _first_step(loop, hover_state(s["start"]))
            results, left = [], repeats + warmup
            while left > 0:
                loop.plant.x, loop.plant.t = hover_state(s["start"]), 0.0
                results.append(loop.run(min(episode, left)))
                left -= results[-1].steps
            rows.append({"method": f"{method} ({n} obstacle{'s' if n > 1 else ''})",
                         "N": s["N"], "obstacles": n, **_loop_row(results, warmup),
                         "first_call_ms": first})
    return {"benchmark": "obstacle", "qp": qp, "kernels": get_kernels(), "repeats": repeats,
            "rows": rows}
