"""What every ``superr bench`` target shares: compiled kernels, statistics, the phase split,
timing a first call, timing repeated solves, and the text table."""

from __future__ import annotations

import time

import numpy as np

from ..solver import PHASES


def compiled_kernels() -> str:
    """Make the process time compiled kernels: wait for a background compile that runs, or
    compile in the foreground (:func:`superr.kernels.wait`), unless the NumPy reference is
    chosen explicitly or numba is missing; returns the active kernels' name. Every target
    calls it first: a benchmark run on a cold cache must not time the NumPy reference that
    the tiered start would run meanwhile."""
    from ..kernels import wait

    return wait(unless_numpy=True)


def stats(samples):
    """Median, p90 and mean [ms] of wall times ``samples`` [s], and their count."""
    a = np.asarray(samples) * 1e3
    return {"median_ms": float(np.median(a)), "p90_ms": float(np.percentile(a, 90)),
            "mean_ms": float(a.mean()), "n": int(a.size)}


def phases_ms(total, phases) -> dict:
    """Median [ms] of each phase and of ``other = total - sum(phases)``, per step (s arrays)."""
    out = {k: float(np.median(phases[k]) * 1e3) for k in PHASES}
    out["other"] = float(np.median(total - sum(phases[k] for k in PHASES)) * 1e3)
    return out


def loop_row(results, warmup: int) -> dict:
    """Statistics of the MPC steps of closed-loop runs (:class:`~superr.sim.LoopResult`),
    the first ``warmup`` steps left out."""
    def cat(k):
        return np.concatenate([r.timings.get(k, np.zeros(r.steps)) for r in results])[warmup:]

    total = cat("total")
    st = stats(total)
    return {"median_ms": st["median_ms"], "p90_ms": st["p90_ms"], "mean_ms": st["mean_ms"],
            "phases_ms": phases_ms(total, {k: cat(k) for k in PHASES}),
            "qp_iterations": float(np.median(cat("qp_iterations")))}


def first_call(fn):
    """``(result, wall time [ms])`` of one call."""
    t = time.perf_counter()
    out = fn()
    return out, (time.perf_counter() - t) * 1e3


def first_step(loop, x0) -> float:
    """Wall time [ms] of a fresh loop's first command (the MPC's warm start and its first
    step); the plant then starts over from ``x0``."""
    t = time.perf_counter()
    loop.run(1)
    ms = (time.perf_counter() - t) * 1e3
    loop.plant.x, loop.plant.t = np.array(x0, dtype=float), 0.0
    return ms


def timed(fn, repeats, warmup=3):
    """Statistics of ``repeats`` calls of a solve ``fn`` (after ``warmup``), by phase."""
    first = first_call(fn)[1]
    for _ in range(warmup - 1):
        fn()
    wall, phases, per_it, qp_its = [], {k: [] for k in PHASES}, [], []
    for _ in range(repeats):
        t = time.perf_counter()
        plan = fn()
        wall.append(time.perf_counter() - t)
        for k in PHASES:
            phases[k].append(plan.timings.get(k, 0.0))
        qp_its.append(plan.timings.get("qp_iterations", 0))
        if "sqp" in plan.timings:
            per_it.append(plan.timings["sqp"] / max(plan.iterations, 1))
    out = stats(wall)
    out["phases_ms"] = phases_ms(np.asarray(wall), {k: np.asarray(v) for k, v in phases.items()})
    out["iterations"] = int(plan.iterations)
    out["qp_iterations"] = float(np.median(qp_its))
    if per_it:  # one SQP iteration: the solve's iterations alone, without its set-up and report
        out["sqp_iteration_ms"] = float(np.median(per_it) * 1e3)
        out["notes"] = (f"{out['iterations']} SQP iterations, "
                        f"{out['sqp_iteration_ms']:.3f} ms each")
    out["status"] = plan.status
    out["first_call_ms"] = first
    return out


def format_rows(result: dict) -> str:
    """The rows of a bench result as a text table (median, p90, first call, phases, the
    interior-point iterations per step or solve where measured)."""
    lines = [f"superr bench {result['benchmark']} (qp={result['qp']}, "
             f"kernels={result.get('kernels', '?')}, {result['repeats']} repeats, one process)"]
    hdr = (f"{'method':44s} {'N':>3s} {'median':>8s} {'p90':>8s} {'first':>9s}  "
           "phases (median ms)")
    lines.append(hdr)
    for r in result["rows"]:
        ph = " ".join(f"{k}={v:.2f}" for k, v in r["phases_ms"].items())
        its = f" qp_iterations={r['qp_iterations']:g}" if "qp_iterations" in r else ""
        lines.append(f"{r['method']:44s} {str(r.get('N', '')):>3s} {r['median_ms']:7.2f}ms "
                     f"{r['p90_ms']:7.2f}ms {r.get('first_call_ms', float('nan')):7.1f}ms  {ph}"
                     + its + (f"  ({r['notes']})" if r.get("notes") else ""))
    return "\n".join(lines)
