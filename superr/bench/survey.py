"""Is each installed backend fit for the MPC loop? The measurements behind ``superr backends``.

Per backend: the toy's D-TO (median solve time, status, optimum), whether an infeasible QP
comes back "infeasible" in the solver's own words (the toy's QP at δ 0.03: a structured QP,
which every backend, ``riccati`` included, can be asked), and a short racetrack run (SuperR-MPC,
N 20, Δt 0.025 s, 100 Hz, nominal plant, perfect estimate) giving the median QP time of one
SQP iteration and the steps that fell back on the shifted plan. A backend is *suitable for
MPC* when its optimum matches PIQP's, it certifies infeasibility, no step of the run fell
back, and no limit measured on full campaigns is known (``UNSUITABLE``). Speed is reported,
never a criterion: the 10 ms control period is printed beside it.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from ..qp import StageQP, available_backends, formulation, make_backend
from .common import compiled_kernels

#: limits measured on full 500-step racetrack trials, beyond what a short run shows
UNSUITABLE = {
    "osqp": "ADMM stops at its 10000-iteration cap on the exact-penalty QP (l1 slacks beside "
            "rpm inputs) and the polished iterate fails the KKT check: 88-122 of 500 PS-/"
            "SuperR-MPC racetrack steps fall back on the shifted plan, 230-390 ms median per "
            "iteration (D-MPC and Adaptive-SuperR-MPC: no fallback)",
}

CONTROL_DT = 0.01  # [s] the racetrack's control period


@dataclass
class Survey:
    """One backend's measurements and the reasons (if any) it is unsuitable for MPC."""

    name: str
    formulation: str = ""
    toy_ms: float = float("nan")
    toy_status: str = ""
    toy_cost: float = float("nan")
    certifies: bool = False
    infeasible_reason: str = ""
    qp_ms: float = float("nan")
    steps: int = 0
    shifted: int = 0
    qp_failures: int = 0
    error: str = ""
    reasons: list = field(default_factory=list)

    @property
    def suitable(self) -> bool:
        """No reason against it."""
        return not self.reasons


def toy_infeasible(name: str):
    """The toy's tightened QP at δ 0.03 (infeasible): the backend's :class:`QPResult`."""
    from ..experiments import toy

    _, solver, sources, x0 = toy.build(name)
    det = solver.solve(x0)
    return solver.solve(x0, sources=sources, delta=0.03, xs=det.xs, us=det.us).qp


def toy_dto(name: str, repeats: int):
    """Median time [s] of ``repeats`` toy D-TO solves after one untimed, and the plan."""
    from ..experiments import toy

    _, solver, _, x0 = toy.build(name)
    plan, ts = solver.solve(x0), []
    for _ in range(repeats):
        t = time.perf_counter()
        plan = solver.solve(x0)
        ts.append(time.perf_counter() - t)
    return float(np.median(ts)), plan


def racetrack_run(name: str, steps: int):
    """``steps`` SuperR-MPC steps of the racetrack: (QP times per iteration [s], results)."""
    from .. import Estimate
    from ..actions.quadrotor import QuadrotorModel
    from ..experiments import racetrack as rt
    from ..experiments.closed_loop import P_NOMINAL, build_mpc, hover_state

    N, dt = 20, 0.025
    mpc = build_mpc("SuperR-MPC", rt.walls(), N=N, dt=dt, control_dt=CONTROL_DT, delta=0.02,
                    Sp=5e-4 * np.eye(4), qp=name)
    plant, ref = QuadrotorModel(CONTROL_DT), rt.make_reference(N, dt)
    x, qp_t, results = hover_state([0, 0, 1]), [], []
    for i in range(steps):
        t = i * CONTROL_DT
        mpc.problem.set_reference(x_ref=ref(t))
        res = mpc.step(Estimate(x=x, Sx=1e-4 * np.eye(12), p=P_NOMINAL), t=t)
        qp_t.append(res.timings.get("qp_solve", np.nan) / max(res.iterations, 1))
        results.append(res)
        x = plant.step(x, np.asarray(res.u), P_NOMINAL)
    return np.asarray(qp_t), results


def survey(name: str, reference_cost: float | None, *, repeats: int = 5, steps: int = 50):
    """Measure backend ``name`` (``steps=0``: no racetrack run) and judge it."""
    s = Survey(name, formulation(name))
    try:
        s.toy_ms, plan = toy_dto(name, repeats)
        s.toy_ms *= 1e3
        s.toy_status, s.toy_cost = plan.status, plan.cost
        r = toy_infeasible(name)
        s.certifies, s.infeasible_reason = r.status == "infeasible", r.info
        if steps:
            qp_t, results = racetrack_run(name, steps)
            s.qp_ms, s.steps = float(np.nanmedian(qp_t) * 1e3), len(results)
            s.shifted = sum(r.fallback for r in results)
            s.qp_failures = sum(r.qp_status not in ("solved", "none") for r in results)
    except Exception as exc:  # a backend that crashes is reported, not raised
        s.error = f"{type(exc).__name__}: {exc}"
        s.reasons.append(f"error: {s.error}")
        return s
    if s.toy_status != "solved":
        s.reasons.append(f"toy D-TO {s.toy_status}")
    elif reference_cost is not None and abs(s.toy_cost - reference_cost) > 1e-6 * reference_cost:
        s.reasons.append(f"toy optimum {s.toy_cost:.8f} ≠ piqp's {reference_cost:.8f}")
    if not s.certifies:
        s.reasons.append(f"cannot certify infeasibility ({s.infeasible_reason or 'no reason'})")
    if s.shifted:
        s.reasons.append(f"{s.shifted} of {s.steps} racetrack steps fell back on the "
                         f"shifted plan")
    if name in UNSUITABLE:
        s.reasons.append(UNSUITABLE[name])
    return s


def survey_all(names=None, *, repeats: int = 5, steps: int = 50, progress=None):
    """:class:`Survey` of each backend (default: every installed one), piqp's optimum as the
    reference."""
    compiled_kernels()
    names = list(names or available_backends())
    ref = None
    if "piqp" in available_backends():
        ref = toy_dto("piqp", 1)[1].cost
    out = []
    for n in names:
        out.append(survey(n, ref, repeats=repeats, steps=steps))
        if progress is not None:
            progress(out[-1])
    return out


def format_row(s: Survey) -> str:
    """One line of ``superr backends``: name, the form of the QP it reads, verdict, loop
    figures, toy D-TO (status and optimum last, so scripts can read them)."""
    qp = f"{s.qp_ms:.2f} ms/iter" if np.isfinite(s.qp_ms) else "not run"
    if s.suitable:
        verdict = "yes" + (f" (QP {s.qp_ms:.1f} ms > {CONTROL_DT * 1e3:.0f} ms control period "
                           f"on this machine)" if s.qp_ms > CONTROL_DT * 1e3 else "")
    else:
        verdict = "unsuitable for MPC: " + "; ".join(s.reasons)
    return (f"{s.name:12s} [{s.formulation}] {verdict} | QP {qp}, {s.shifted}/{s.steps} "
            f"shifted, infeasible certified: {'yes' if s.certifies else 'no'} | toy D-TO "
            f"{s.toy_ms:.2f} ms {s.toy_status or 'error'} {s.toy_cost:.8f}")


def header(steps: int, repeats: int) -> str:
    """The first line of ``superr backends``: what each part of a row means."""
    return (f"{'backend':12s} [QP it reads] suitable for MPC | median QP time per SQP "
            f"iteration over {steps} racetrack SuperR-MPC steps, steps on the shifted plan, "
            f"infeasible toy QP (δ 0.03) certified | toy D-TO median of {repeats}, status, "
            "optimum")


def record_qps(N: int, steps: int, qp: str = "auto"):
    """The stage-wise QPs ``(structure, lin, dx0, back-offs)`` of ``steps`` racetrack
    SuperR-MPC steps at horizon ``N`` (nominal plant, perfect estimate, 100 Hz) after the
    first (the MPC's warm start, 50 SQP iterations), in the order the MPC solved them: the
    hard QP and, where it fell back, its slack twins."""
    from ..experiments import racetrack as rt
    from ..experiments.closed_loop import build_mpc, hover_state
    from .quadrotor import nominal_loop

    mpc = build_mpc("SuperR-MPC", rt.walls(), N=N, dt=0.025, control_dt=CONTROL_DT,
                    delta=0.02, Sp=5e-4 * np.eye(4), qp=qp)
    solver, rec, on = mpc.solver, [], []
    first_step = mpc.step

    def step(*args, **kwargs):  # recording starts once the first step is done
        out = first_step(*args, **kwargs)
        on.append(True)
        return out

    def spy(structure, backend):
        solve_staged = backend.solve_staged

        def recorded(qp, warm=None):  # what the QP was made from (the arrays are owned)
            if on:
                rec.append((structure, qp.lin, qp.dx0.copy(), [b.copy() for b in qp.backoffs]))
            return solve_staged(qp, warm=warm)

        backend.solve_staged = recorded

    mpc.step = step
    spy(solver.structure, solver.backend)
    for kind in ("state", "all"):
        spy(*solver.soft(kind))
    nominal_loop(mpc, hover_state([0, 0, 1]), rt.make_reference(N, 0.025),
                  CONTROL_DT).run(steps + 1)
    return rec


def replay(name: str, rec) -> dict:
    """Solve a recorded QP sequence with a fresh backend ``name`` per structure (each kept
    across the sequence, as in the MPC): wall times [s] and statuses."""
    from ..solver import Solver

    backends, last, times, statuses, iters = {}, {}, [], [], []
    for structure, lin, dx0, betas in rec:
        be = backends.get(id(structure))
        if be is None:
            be = backends[id(structure)] = make_backend(name)
            be.configure(structure)
        # timed as the MPC hands it over: a backend's own load of the stage-wise QP counts,
        # a CSC rendering (the solver's build) does not
        t = time.perf_counter()
        qp = be.stage(structure, lin, dx0, betas)
        if qp is None:
            qp = StageQP(structure, lin, dx0, betas)
            qp.matrices()
            t = time.perf_counter()
        res = last[id(structure)] = Solver.solve_qp(be, qp, last.get(id(structure)))
        times.append(time.perf_counter() - t)
        statuses.append(res.status)
        iters.append(res.iterations)
    return {"times": np.asarray(times), "statuses": statuses, "iterations": iters}


def qp_comparison(Ns=(8, 20, 40, 80), steps: int = 100, names=None) -> list[dict]:
    """Each backend on the same recorded racetrack QP sequences, by horizon: median and p90
    solve time, median iterations, and QPs whose verdict differs from PIQP's."""
    compiled_kernels()
    names = list(names or [n for n in available_backends() if n not in UNSUITABLE])
    rows = []
    for N in Ns:
        rec = record_qps(N, steps)
        ref = replay("piqp", rec)["statuses"] if "piqp" in available_backends() else None
        for name in names:
            r = replay(name, rec)
            t = r["times"] * 1e3
            differ = (sum(a != b for a, b in zip(r["statuses"], ref, strict=True))
                      if ref is not None else 0)
            rows.append({"method": name, "N": N, "median_ms": float(np.median(t)),
                         "p90_ms": float(np.percentile(t, 90)),
                         "first_call_ms": float(t[0]), "qps": len(t),
                         "iterations": float(np.median(r["iterations"])),
                         "verdicts_differ": int(differ),
                         "phases_ms": {"qp_solve": float(np.median(t))}})
    return rows
