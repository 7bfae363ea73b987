"""``superr bench toy``: the paper's toy (§VII-A), D-TO and SuperR-TO solves."""

from __future__ import annotations

from ..kernels import get_kernels
from ..qp import DEFAULT_QP
from ..solver import PHASES
from .common import compiled_kernels, first_call, timed


def bench_toy(repeats: int = 200, qp: str = DEFAULT_QP) -> dict:
    """D-TO solve, SuperR-TO solve (δ 0.1, warm-started from D-TO) and the two together."""
    compiled_kernels()
    from ..experiments import toy

    problem, solver, sources, x0 = toy.build(qp)
    det, first = first_call(lambda: solver.solve(x0))
    rows = [
        {"method": "D-TO", **timed(lambda: solver.solve(x0), repeats), "first_call_ms": first},
        {"method": "SuperR-TO (from D-TO warm start)",
         **timed(lambda: solver.solve(x0, sources=sources, delta=0.1, xs=det.xs, us=det.us),
                  repeats)},
    ]

    def full():
        d = solver.solve(x0)
        s = solver.solve(x0, sources=sources, delta=0.1, xs=d.xs, us=d.us)
        for k in (*PHASES, "qp_iterations"):
            s.timings[k] += d.timings[k]
        s.timings.pop("sqp", None)  # two solves: no one per-iteration figure
        return s

    rows.append({"method": "SuperR-TO total (D-TO + fixed point)", **timed(full, repeats)})
    return {"benchmark": "toy", "qp": qp, "kernels": get_kernels(), "repeats": repeats,
            "rows": rows}
