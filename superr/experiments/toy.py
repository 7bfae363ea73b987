"""The paper's 2-D toy (§VII-A, Fig. 2): D-TO against SuperR-TO, judged by perturbed rollouts.

Setting (paper): eq. 28 with explicit Euler, Δt 0.01 s, N 20, x0 (0, 0.1) → target (1, 0.1),
corridor 0 ≤ y ≤ 0.2, circular obstacle (0.5, 0.2) of radius 0.175, |u| ≤ 6, Q_T 500 I,
R 5e-3 I, Σx0 2e-5 I, Σp 2e-3 I, ΣQ 2e-6 I, open loop (K = 0), 1000 perturbed rollouts.

Choices where the paper is silent (fixed for every method):

- SuperR-TO is warm-started from the D-TO solution (Algorithm 1 solves deterministically
  first); "infeasible at δ" means a QP of that SQP has no solution.
- The lowest feasible δ is found by bisection on that feasibility, to 5e-4.
- A rollout applies the plan's inputs open loop with x0 ~ N(x̂0, Σx0), p ~ N(p̂, Σp) drawn
  once per rollout and w_k ~ N(0, ΣQ) added every step; it fails if any knot 0..N leaves
  0 ≤ y ≤ 0.2 or lies inside the obstacle (robot treated as a point, as in the paper).
- Process noise is propagated through the dynamics (``ProcessNoise(propagate=True)``); the
  paper's ``k ΣQ`` is at most 4 % smaller here.

Variants (``build(variant=...)``, :data:`VARIANTS`; not the paper's): ``"wide"`` shrinks the
obstacle to radius 0.125 so the corridor beneath it is 7.5 cm wide instead of 2.5 cm. Under
the obstacle the plan's lateral spread is σ_y ≈ 0.7 cm; the paper's gap (about 3 σ_y) puts
both walls of the corridor within reach at the same knots, so no plan keeps the joint risk
of the whole plan at 0.1, while the wide gap (about 10 σ_y) leaves the obstacle as the binding
constraint (D-TO still hits it in about half of its rollouts) and joint budgets from 0.02 on
have plans. Everything else is the paper's setting.
"""

from __future__ import annotations

import os

import numpy as np

from ..actions import LinearToyModel
from ..constraints import HalfSpace, InputBounds, SphereObstacle
from ..costs import QuadraticCost
from ..exceptions import InputError
from ..problem import ShootingProblem
from ..qp import DEFAULT_QP
from ..risk import RiskBudget
from ..solver import Solver
from ..uncertainty import Parameters, ProcessNoise, StateEstimate
from .campaign import TrialError, check_folder, check_results_path, run_campaign, trial_seeds
from .report import wilson_interval

PAPER = {
    "D-TO": {"success_rate": None, "text": "nearly half fail"},
    "SuperR-TO(0.1)": {"success_rate": 0.884},
    "SuperR-TO(0.048)": {"success_rate": 0.904},
    "lowest_feasible_delta": 0.048,
}

SETTINGS = dict(dt=0.01, N=20, x0=(0.0, 0.1), target=(1.0, 0.1), y_max=0.2,
                obstacle=(0.5, 0.2), radius=0.175, u_max=6.0, QT=500.0, R=5e-3,
                Sx0=2e-5, Sp=2e-3, SQ=2e-6)

VARIANTS = {"paper": {}, "wide": {"radius": 0.125}}  # radius [m]; see the module docstring


def variant_settings(variant: str | None = None, settings: dict | None = None) -> dict:
    """The settings of ``variant`` (:data:`VARIANTS`; None: the paper's) updated by
    ``settings``."""
    if variant is not None and variant not in VARIANTS:
        raise InputError("variant", f"one of {', '.join(map(repr, VARIANTS))}",
                         f"{variant!r:.40}")
    return {**SETTINGS, **VARIANTS[variant or "paper"], **(settings or {})}


def build(qp: str = DEFAULT_QP, settings: dict | None = None, variant: str | None = None):
    """The toy's problem, solver and sources: ``(problem, solver, sources, x0)``.

    ``variant`` (:data:`VARIANTS`, default the paper's) sets the geometry; ``settings``
    overrides single entries of :data:`SETTINGS` on top of it."""
    s = variant_settings(variant, settings)
    model = LinearToyModel(s["dt"])
    cost = QuadraticCost(R=s["R"], QT=s["QT"], x_ref=s["target"])
    cons = [HalfSpace([[0, 1], [0, -1]], [s["y_max"], 0.0], name="corridor"),
            SphereObstacle(s["obstacle"], s["radius"], name="obstacle"),
            InputBounds(-s["u_max"], s["u_max"], name="inputs")]
    problem = ShootingProblem(model, s["N"], cost, cons)
    sources = [StateEstimate(s["Sx0"]), Parameters(s["Sp"]), ProcessNoise(s["SQ"])]
    return problem, Solver(problem, qp=qp), sources, np.array(s["x0"])


def rollout_chunk(spec: dict) -> dict:
    """Campaign trial: ``spec["n"]`` perturbed open-loop rollouts of ``spec["us"]``."""
    s = {**SETTINGS, **spec.get("settings", {})}
    rng = np.random.default_rng(spec["seed"])
    model = LinearToyModel(s["dt"])
    us = np.asarray(spec["us"])
    n, N = int(spec["n"]), len(us)
    A = np.eye(2) + s["dt"] * model.differential.A
    x = rng.multivariate_normal(s["x0"], s["Sx0"] * np.eye(2), size=n)
    p = rng.multivariate_normal(model.p_nominal, s["Sp"] * np.eye(2), size=n)
    w = rng.multivariate_normal(np.zeros(2), s["SQ"] * np.eye(2), size=(n, N))
    paths = np.empty((n, N + 1, 2))
    paths[:, 0] = x
    for k in range(N):
        u = us[k]
        Bu = np.stack([u[0] + (0.1 + p[:, 0]) * u[1], 0.1 * u[0] + (1.0 + p[:, 1]) * u[1]], 1)
        x = x @ A.T + s["dt"] * Bu + w[:, k]
        paths[:, k + 1] = x
    y = paths[:, :, 1]
    wall = np.any((y < 0.0) | (y > s["y_max"]), axis=1)
    hit = np.any(np.linalg.norm(paths - np.asarray(s["obstacle"]), axis=2) < s["radius"], axis=1)
    ok = ~(wall | hit)
    return {"success": ok.tolist(), "wall": int(wall.sum()), "obstacle": int(hit.sum()),
            "paths": np.round(paths, 6).tolist() if spec.get("keep_paths") else None}


def check_chunk(spec: dict, result: dict) -> str | None:
    """Why ``result`` is no :func:`rollout_chunk` result of ``spec`` (None if it is one)."""
    n, ok = int(spec["n"]), result.get("success")
    if not (isinstance(ok, list) and len(ok) == n and all(isinstance(v, bool) for v in ok)):
        return f"'success' must be a list of {n} booleans"
    for k in ("wall", "obstacle"):
        v = result.get(k)
        if not (isinstance(v, int) and not isinstance(v, bool) and 0 <= v <= n):
            return f"{k!r} must be an integer count from 0 to {n}, got {v!r:.40}"
    if result.get("paths") is not None and not isinstance(result["paths"], list):
        return "'paths' must be a list or null"
    return None


def evaluate(plan, trials: int, seed: int, *, workers=None, progress=True, label="",
             chunk: int = 100, keep_paths: int = 0, results_path=None, scheduler=None,
             variant: str | None = None):
    """Success statistics of ``trials`` perturbed rollouts of a plan (deterministic in seed).

    The rollouts run in the geometry of ``variant`` (:data:`VARIANTS`; None: the paper's).
    Chunks that ``results_path`` records with an error run again; a chunk that errors now
    raises :class:`~superr.experiments.campaign.TrialError`, a malformed recorded result a
    :class:`~superr.experiments.campaign.CampaignFileError` (each naming the file)."""
    variant_settings(variant)  # (an unknown variant: InputError)
    geometry = VARIANTS[variant or "paper"]
    extra = {"settings": geometry} if geometry else {}
    nchunks = max(1, -(-trials // chunk))
    seeds = trial_seeds(seed, nchunks)
    specs = []
    for i, sd in enumerate(seeds):
        n = min(chunk, trials - i * chunk)
        specs.append({"key": f"{label}/{i}", "seed": sd, "n": n, "us": plan.us.tolist(),
                      "keep_paths": i * chunk < keep_paths, **extra})
    recs = run_campaign(rollout_chunk, specs, results_path, workers=workers, progress=progress,
                        desc=f"toy {label}", scheduler=scheduler, rerun_errors=True,
                        check=check_chunk)
    bad = [r for r in recs if "error" in r["result"]]
    if bad:
        where = f" (recorded in {results_path}; rerun to retry it)" if results_path else ""
        raise TrialError(f"{len(bad)} toy rollout chunk(s) of {label} failed; first "
                         f"{bad[0]['key']!r}: {bad[0]['result']['error']}{where}")
    ok = np.concatenate([r["result"]["success"] for r in recs])
    paths = [np.asarray(r["result"]["paths"]) for r in recs if r["result"].get("paths")]
    return {"trials": int(ok.size), "successes": int(ok.sum()),
            "success_rate": float(ok.mean()),
            "wall_failures": sum(r["result"]["wall"] for r in recs),
            "obstacle_failures": sum(r["result"]["obstacle"] for r in recs),
            "success_flags": ok, "paths": np.concatenate(paths)[:keep_paths] if paths else None}


def lowest_feasible_delta(solver, x0, sources, det, lo=1e-3, hi=0.1, tol=5e-4):
    """Bisection for the smallest δ whose SuperR-TO (warm-started from D-TO) is feasible."""
    if not solver.solve(x0, sources=sources, delta=hi, xs=det.xs, us=det.us).feasible:
        return None
    if solver.solve(x0, sources=sources, delta=lo, xs=det.xs, us=det.us).feasible:
        return lo
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        if solver.solve(x0, sources=sources, delta=mid, xs=det.xs, us=det.us).feasible:
            hi = mid
        else:
            lo = mid
    return hi


def _row(method, plan, stats, problem):
    row = {"method": method, "delta": plan.delta, "feasible": plan.feasible,
           "status": plan.status}
    if stats is not None:
        row.update(trials=stats["trials"], successes=stats["successes"],
                   success_rate=stats["success_rate"], wall_failures=stats["wall_failures"],
                   obstacle_failures=stats["obstacle_failures"])
    else:
        row.update(trials=0, successes=0, success_rate=None)
    row["plan"] = {"x": plan.xs.tolist(), "u": plan.us.tolist(),
                   "cost": problem.cost_value(plan.xs, plan.us)}
    return row


def run(trials: int = 1000, seed: int = 0, workers=None, qp: str = DEFAULT_QP, progress=True,
        keep_paths: int = 300, results_dir=None, scheduler=None):
    """The whole experiment; returns the JSON-ready result dict (plus ``_figure`` data).

    ``results_dir`` (the per-plan JSON-lines files, resumable) is checked writable before
    anything is solved."""
    if results_dir is not None:
        check_folder(results_dir, "toy's campaign files")
        for name in sorted(os.listdir(results_dir)):
            if name.endswith(".jsonl"):
                check_results_path(os.path.join(results_dir, name))
    problem, solver, sources, x0 = build(qp)
    det = solver.solve(x0)
    runs = [("D-TO", det)]
    for d in (0.1, PAPER["lowest_feasible_delta"]):
        runs.append(("SuperR-TO", solver.solve(x0, sources=sources, delta=d, xs=det.xs,
                                               us=det.us)))
    d_min = lowest_feasible_delta(solver, x0, sources, det)
    if d_min is not None and all(abs(d_min - p.delta) > 1e-12 for _, p in runs):
        runs.append(("SuperR-TO", solver.solve(x0, sources=sources, delta=d_min, xs=det.xs,
                                               us=det.us)))
    results, fig = [], []
    for method, plan in runs:
        stats = None
        if plan.feasible:
            rp = (None if results_dir is None
                  else f"{results_dir}/toy_{method}_{plan.delta:.4f}.jsonl")
            stats = evaluate(plan, trials, seed, workers=workers, progress=progress,
                             label=f"{method}@{plan.delta:.4f}", keep_paths=keep_paths,
                             results_path=rp, scheduler=scheduler)
            fig.append((method, plan, stats))
        results.append(_row(method, plan, stats, problem))
    return {"experiment": "toy", "trials": trials, "seed": seed, "qp": qp,
            "results": results, "lowest_feasible_delta": d_min, "paper": PAPER,
            "_figure": fig}


def lowest_feasible_budget(solver, x0, sources, det, allocation, lo=0.01, hi=0.99, tol=0.01,
                           bound="hunter"):
    """Bisection for the smallest joint budget Δ with a plan (``allocation``, ``bound``), or
    None."""
    def ok(d):
        return solver.solve(x0, sources=sources, delta=RiskBudget(d, allocation, bound=bound),
                            xs=det.xs, us=det.us).feasible

    if not ok(hi):
        return None
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if ok(mid) else (mid, hi)
    return hi


def run_budget(budget: float, allocations=("uniform", "iterative"), trials: int = 20000,
               seed: int = 0, workers=None, qp: str = DEFAULT_QP, progress=True,
               results_dir=None, scheduler=None, bound: str = "hunter",
               variant: str | None = None):
    """Calibration of a joint risk budget Δ over the whole plan (:class:`~superr.RiskBudget`):
    per allocation, the plan's cost, its guaranteed bound (``bound``: Hunter's or Boole's;
    Boole's Σ δ of the same allocation beside it) and the empirical probability that a
    rollout violates any constraint at any knot (1 − success rate); beside them the per-row
    δ = Δ of the paper, whose joint risk nothing bounds. A budget with no plan gives an
    infeasible row and the smallest budget that has one (bisection to 0.01).

    On the toy no plan reaches a joint risk near 0.1: the plan of the lowest feasible
    per-row δ (0.049) violates some row in about 12 % of its rollouts (two knots under the
    obstacle, where the wall and the obstacle each take about 5 %), so budgets of 0.1 and
    below are infeasible under any sound bound. ``variant="wide"`` (:data:`VARIANTS`) has
    plans at those budgets; its first row, D-TO, shows how far the untightened plan is from
    them."""
    problem, solver, sources, x0 = build(qp, variant=variant)
    det = solver.solve(x0)
    per_row = min(budget, 0.5)
    runs = [("D-TO", None, det),
            (f"per-row δ={per_row:g}", None, solver.solve(x0, sources=sources, delta=per_row,
                                                        xs=det.xs, us=det.us))]
    for a in allocations:
        runs.append((f"budget Δ={budget:g}", a, solver.solve(
            x0, sources=sources, delta=RiskBudget(budget, a, bound=bound), xs=det.xs,
            us=det.us)))
    rows = []
    for method, a, plan in runs:
        row = {"method": method, "allocation": a, "budget": budget, "feasible": plan.feasible,
               "status": plan.status, "cost": plan.cost, "trials": 0, "violation_rate": None,
               "ci": None, "bound": None, "bound_method": None, "boole_bound": None,
               "estimate": None, "passes": None, "lowest_feasible_budget": None}
        if plan.risk is not None:
            r = plan.risk
            row.update(bound=r.total, bound_method=r.method, passes=r.passes,
                       boole_bound=float(sum(r.boole.values())),
                       estimate=sum(r.estimate.values()) if r.estimate else None)
        if plan.feasible:
            label = f"{a or ('D-TO' if plan is det else 'per-row')}@{budget:.4f}"
            rp = None if results_dir is None else f"{results_dir}/toy_budget_{label}.jsonl"
            s = evaluate(plan, trials, seed, workers=workers, progress=progress, label=label,
                         keep_paths=0, results_path=rp, scheduler=scheduler, variant=variant)
            fails = s["trials"] - s["successes"]
            row.update(trials=s["trials"], violation_rate=fails / s["trials"],
                       ci=wilson_interval(fails, s["trials"]))
        elif a is not None:
            row["lowest_feasible_budget"] = lowest_feasible_budget(solver, x0, sources, det, a,
                                                                   bound=bound)
        rows.append(row)
    return {"experiment": "toy-budget", "budget": budget, "bound": bound, "trials": trials,
            "seed": seed, "qp": qp, "variant": variant or "paper", "results": rows}
