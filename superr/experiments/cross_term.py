"""How much the joint filter's state–parameter cross-covariance changes the predicted
covariances on the racetrack (issue 23, item 3).

Adaptive-SuperR-MPC's joint UKF knows ``Σxp`` (the correlation of its state and parameter
errors); the planner's sources (``StateEstimate`` + ``Parameters``) treat the two as
independent. This module flies Adaptive-SuperR-MPC racetrack trials
(:func:`superr.experiments.racetrack.trial`, seed streams as the campaign's) with a hook
that, every ``every``-th step, takes the step's estimate ``(x̂, Σx, p̂, Σp, Σxp)`` and plan,
linearises there, computes the solver's gains (no active input rows) and propagates
SuperR-MPC's sources twice: with the estimate's blocks as one
:class:`~superr.uncertainty.JointEstimate` (the cross term) and without its ``Σxp`` (exactly
``StateEstimate + Parameters``), process noise in both. It reports the relative change
``with / without − 1`` of the position covariance's trace at every knot and of the walls'
back-offs (δ 0.02), over the probed steps.

``python -m superr.experiments.cross_term --trials 2 --seed 0`` prints the summary (the
numbers on ``docs/experiments/racetrack.md``). The planner itself is not changed: this
measures what handing the cross term over would do.
"""

from __future__ import annotations

import argparse

import numpy as np

from ..gains import compute_gains
from ..uncertainty import JointEstimate, ProcessNoise
from .closed_loop import ADAPTIVE


class CrossTermProbe:
    """ClosedLoop hook: the predicted covariances with and without ``Σxp`` every ``every``
    steps (see the module docstring); :attr:`rows` keeps one dict per probed step."""

    def __init__(self, every: int = 10, delta: float = 0.02):
        self.every, self.delta, self.n, self.rows = int(every), float(delta), 0, []

    def step(self, loop, info) -> None:
        """Probe one control instant (a :class:`~superr.sim.ClosedLoop` hook)."""
        self.n += 1
        est, res = info.estimate, info.result
        if (self.n - 1) % self.every or est.Sxp is None or res.xs is None:
            return
        mpc = loop.mpc
        solver, pb = mpc.solver, mpc.problem
        noise = [s for s in mpc.sources if isinstance(s, ProcessNoise)]
        lin = solver.linearize(res.xs, res.us, est.p)
        K = compute_gains(lin.Fx, lin.Fu, lin.Hxx, lin.Huu)
        out = {}
        for name, Sxp in (("with", est.Sxp), ("without", None)):
            bound = solver.bind([JointEstimate(est.Sx, est.Sp, Sxp), *noise])
            u = solver.uncertainty(lin, bound, self.delta, K)
            walls = [b for c, b in zip(pb.constraints, u.backoffs, strict=True)
                     if c.name.endswith("_wall")]
            out[name] = (np.trace(u.Sx[:, :3, :3], axis1=1, axis2=2),
                         np.concatenate([np.ravel(b) for b in walls]))
        sd = np.sqrt(np.r_[np.diag(est.Sx), np.diag(est.Sp)])
        corr = est.Sxp / np.outer(sd[:len(est.Sx)], sd[len(est.Sx):])
        self.rows.append({"t": info.t, "trace": out["with"][0] / out["without"][0] - 1.0,
                          "backoff": out["with"][1] / out["without"][1] - 1.0,
                          "max_corr": float(np.max(np.abs(corr)))})


def run(trials: int = 2, seed: int = 0, every: int = 10, T: float | None = None) -> dict:
    """Probe ``trials`` Adaptive-SuperR-MPC racetrack trials; the summary dict (relative
    changes as fractions; ``trace_N`` at the last knot (also split at t = 1 s:
    ``trace_N_first_second``, ``trace_N_after``), ``trace_mean`` over the knots,
    ``backoff_mean`` over the wall rows, each as median and largest |·| over the probed
    steps)."""
    from . import racetrack

    settings = {} if T is None else {"T": float(T)}
    rows, outcomes = [], []
    for spec in racetrack.specs(trials, seed, methods=[ADAPTIVE], settings=settings):
        probe = CrossTermProbe(every)
        outcomes.append(racetrack.trial(spec, hooks=[probe])["outcome"])
        rows += probe.rows

    def stats(v):
        v = np.asarray(v, float)
        return {"median": float(np.median(v)), "max_abs": float(np.max(np.abs(v)))}

    early = [r["trace"][-1] for r in rows if r["t"] < 1.0]
    late = [r["trace"][-1] for r in rows if r["t"] >= 1.0]
    return {"trials": trials, "seed": seed, "steps": len(rows), "outcomes": outcomes,
            "trace_N": stats([r["trace"][-1] for r in rows]),
            "trace_N_first_second": stats(early or [np.nan]),
            "trace_N_after": stats(late or [np.nan]),
            "trace_mean": stats([np.mean(r["trace"][1:]) for r in rows]),
            "backoff_mean": stats([np.mean(r["backoff"]) for r in rows]),
            "max_corr": stats([r["max_corr"] for r in rows])}


def format_summary(s: dict) -> str:
    """The summary of :func:`run` as text (percentages)."""
    def pct(d):
        return f"median {100 * d['median']:+.2f} %, largest {100 * d['max_abs']:.2f} %"

    return "\n".join([
        f"cross term on the racetrack: {s['trials']} Adaptive-SuperR-MPC trials, seed "
        f"{s['seed']}, {s['steps']} probed steps ({', '.join(s['outcomes'])})",
        f"  trace of the position covariance at the last knot: {pct(s['trace_N'])}",
        f"  ... in the first second:                           "
        f"{pct(s['trace_N_first_second'])}",
        f"  ... after it:                                      {pct(s['trace_N_after'])}",
        f"  ... averaged over knots 1..N:                      {pct(s['trace_mean'])}",
        f"  walls' back-off (δ 0.02), mean over rows and knots: {pct(s['backoff_mean'])}",
        f"  largest |corr(δx, δp)| of the estimate:             "
        f"median {s['max_corr']['median']:.2f}, largest {s['max_corr']['max_abs']:.2f}"])


def _count(minimum):
    def parse(text):
        try:
            n = int(text)
        except ValueError:
            n = None
        if n is None or n < minimum:
            raise argparse.ArgumentTypeError(f"expected an integer >= {minimum}, got {text!r}")
        return n
    return parse


def main(argv=None) -> int:
    """``python -m superr.experiments.cross_term [--trials N] [--seed S] [--every K]``."""
    positive_int, seed = _count(1), _count(0)
    p = argparse.ArgumentParser(prog="python -m superr.experiments.cross_term",
                                description="the cross term's effect on the racetrack")
    p.add_argument("--trials", type=positive_int, default=2)
    p.add_argument("--seed", type=seed, default=0)
    p.add_argument("--every", type=positive_int, default=10, help="probe every K-th step")
    a = p.parse_args(argv)
    print(format_summary(run(a.trials, a.seed, a.every)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
