"""``superr bench qp``: every suitable QP backend on the same recorded MPC QPs."""

from __future__ import annotations

from ..kernels import get_kernels
from ..qp import DEFAULT_QP
from .common import compiled_kernels


def bench_qp(repeats: int = 100, qp: str = DEFAULT_QP, Ns=(8, 20, 40, 80)) -> dict:
    """Every suitable QP backend (or those named in ``qp``, comma-separated) on the same
    recorded racetrack SuperR-MPC QP sequences: ``repeats`` MPC steps per horizon ``N``."""
    compiled_kernels()
    from .survey import qp_comparison

    names = None if qp == DEFAULT_QP else [n.strip() for n in qp.split(",") if n.strip()]
    rows = qp_comparison(Ns, repeats, names)
    for r in rows:
        r["notes"] = (f"{r['qps']} QPs, {r['iterations']:.0f} iterations (median), "
                      f"{r['verdicts_differ']} verdicts differ from piqp's")
    return {"benchmark": "qp", "qp": qp if names else "every suitable backend",
            "kernels": get_kernels(), "repeats": repeats, "rows": rows}
