"""The ``superr`` command: the paper's experiments, benchmarks and tools.

Every experiment takes ``--trials``, ``--seed``, ``--workers``, ``--qp``, ``--out DIR``,
``--json FILE`` and ``--quiet``; results print beside the paper's numbers.
"""

from __future__ import annotations

import argparse
import json
import os
import sys

from .exceptions import SuperrError


def _common(p, trials):
    p.add_argument("--trials", type=int, default=trials, help=f"Monte Carlo trials (default {trials})")
    p.add_argument("--seed", type=int, default=0, help="base seed (default 0)")
    p.add_argument("--workers", type=int, default=None, help="worker processes (default: all cores)")
    p.add_argument("--qp", default="piqp", help="QP backend (see `superr backends`)")
    p.add_argument("--out", default="results", help="output directory (figures, trials)")
    p.add_argument("--json", dest="json_file", default=None, help="write results as JSON here")
    p.add_argument("--quiet", action="store_true", help="no progress bars")


def _write_json(path, obj):
    if path:
        os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
        with open(path, "w") as f:
            json.dump(obj, f, indent=1)
        print(f"wrote {path}")


def _pct(x):
    return "   n/a" if x is None else f"{100 * x:5.1f}%"


def cmd_toy(a):
    from .experiments import toy
    from .experiments.campaign import to_jsonable
    from .viz.plots import toy_figure

    r = toy.run(trials=a.trials, seed=a.seed, workers=a.workers, qp=a.qp,
                progress=not a.quiet)
    fig = r.pop("_figure")
    paper = {0.5: "nearly half fail", 0.1: "88.4%", 0.048: "90.4%"}
    print(f"\nsuperr toy — {a.trials} perturbed rollouts per plan, seed {a.seed}, qp {a.qp}")
    print(f"{'method':10s} {'delta':>8s} {'feasible':>8s} {'success':>8s} {'paper':>17s}")
    for row in r["results"]:
        d = row["delta"]
        ref = paper.get(round(d, 3), "(lowest feasible)" if d == r["lowest_feasible_delta"] else "")
        print(f"{row['method']:10s} {d:8.4f} {str(row['feasible']):>8s} "
              f"{_pct(row['success_rate']):>8s} {ref:>17s}")
    lf = r["lowest_feasible_delta"]
    print(f"lowest feasible delta: {lf if lf is None else round(lf, 4)}  (paper 0.048)")
    panels = [f for f in fig if f[0] == "D-TO" or abs(f[1].delta - 0.1) < 1e-12]
    png = toy_figure(panels, toy.SETTINGS, os.path.join(a.out, "toy_fig2.png"))
    print(f"wrote {png}")
    _write_json(a.json_file, to_jsonable(r))
    return 0


def cmd_bench(a):
    from . import bench

    fn = {"toy": bench.bench_toy}.get(a.target)
    if fn is None:
        from .exceptions import UnknownNameError

        raise UnknownNameError("bench target", a.target, ["toy"])
    res = fn(repeats=a.repeats, qp=a.qp)
    print(bench.format_rows(res))
    _write_json(a.json_file, res)
    return 0


def cmd_sources(a):
    from .uncertainty import SOURCES

    for name in SOURCES.names():
        cls = SOURCES.get(name)
        doc = (cls.__doc__ or "").strip().splitlines()[0] if cls.__doc__ else ""
        print(f"{name:18s} {SOURCES.origin(name):45s} {doc}")
    return 0


def cmd_backends(a):
    from .qp import available_backends

    for n in available_backends():
        print(n)
    return 0


def build_parser():
    p = argparse.ArgumentParser(prog="superr", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="command", required=True)
    t = sub.add_parser("toy", help="the paper's 2-D toy example (§VII-A, Fig. 2)")
    _common(t, 1000)
    t.set_defaults(fn=cmd_toy)
    b = sub.add_parser("bench", help="timing medians of solves, by phase")
    b.add_argument("target", help="toy")
    b.add_argument("--repeats", type=int, default=200)
    b.add_argument("--qp", default="piqp")
    b.add_argument("--json", dest="json_file", default=None)
    b.set_defaults(fn=cmd_bench)
    s = sub.add_parser("sources", help="list registered uncertainty sources")
    s.set_defaults(fn=cmd_sources)
    q = sub.add_parser("backends", help="list installed QP backends")
    q.set_defaults(fn=cmd_backends)
    return p


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(args.fn(args) or 0)
    except SuperrError as exc:
        print(f"superr: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
