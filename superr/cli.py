"""The ``superr`` command: the paper's experiments, benchmarks and tools.

Every experiment takes ``--trials``, ``--seed``, ``--workers``, ``--qp``, ``--out DIR``,
``--json FILE`` and ``--quiet``; results print beside the paper's numbers.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import sys
import warnings
from importlib.metadata import version as _dist_version

from . import cli_args as ca
from .exceptions import SuperrError
from .qp import DEFAULT_QP

_ROLE = re.compile(r":(?:py:)?[a-z]+:`~?([^`]+)`")


def plain(text: str) -> str:
    """A docstring line as a terminal shows it: reStructuredText roles (``:class:`~a.B```)
    as their name (``B``), literals without their double backticks."""
    text = _ROLE.sub(lambda m: m.group(1).rsplit(".", 1)[-1] if m.group(0).count("~")
                     else m.group(1), text)
    return text.replace("``", "")


class _Parser(argparse.ArgumentParser):
    """argparse with the house error format: one line ``superr: error: …``, exit 2."""

    def error(self, message):
        self.exit(2, f"superr: error: {message} (see `{self.prog} --help`)\n")


def _common(p, trials):
    p.add_argument("--trials", type=ca.positive_int, default=trials,
                   help=f"Monte Carlo trials (default {trials})")
    p.add_argument("--seed", type=ca.seed, default=0, help="base seed (default 0)")
    p.add_argument("--workers", type=ca.positive_int, default=None,
                   help="worker processes (default: all cores)")
    p.add_argument("--qp", default=DEFAULT_QP, help="QP backend (see `superr backends`)")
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


def _toy_dir(a):
    """Where the toy's campaign keeps its per-chunk JSONL (resumable)."""
    return os.path.join(a.out, f"toy_{a.seed}_{a.trials}_{a.qp}")


def _trial_errors(records) -> int:
    """Print the first errored trial of a campaign; the number that errored."""
    bad = [r for r in records if "error" in r["result"]]
    if bad:
        first = bad[0]
        print(f"superr: error: {len(bad)} of {len(records)} trials failed; first "
              f"({first['key']}): {first['result']['error']}", file=sys.stderr)
    return len(bad)


def cmd_toy_budget(a):
    """``superr toy --budget Δ``: a joint risk budget's calibration (uniform and iterative
    allocation beside D-TO and the per-row δ = Δ) on the toy of ``--variant``."""
    from .experiments import toy
    from .experiments.campaign import to_jsonable

    allocations = ("uniform", "iterative") if a.allocation in (None, "both") else (a.allocation,)
    a.bound, variant = a.bound or "hunter", a.variant or "paper"
    folder = "budget" if variant == "paper" else f"budget_{variant}"
    r = toy.run_budget(a.budget, allocations, trials=a.trials, seed=a.seed, workers=a.workers,
                       qp=a.qp, progress=not a.quiet, bound=a.bound, variant=a.variant,
                       results_dir=os.path.join(_toy_dir(a), folder))
    print(f"\nsuperr toy --variant {variant} --budget {a.budget:g} --bound {a.bound} — "
          f"{a.trials} perturbed "
          f"rollouts per plan, seed {a.seed}, qp {a.qp}; P(violation) = a rollout leaves the "
          "constraints at any knot; bound = the plan's guarantee, Boole = Σδ of its allocation")
    print(f"{'method':16s} {'allocation':>10s} {'status':>10s} {'cost':>9s} {'bound':>7s} "
          f"{'Boole':>7s} {'P(violation)':>13s} {'95% interval':>16s}")
    for row in r["results"]:
        bound = "" if row["bound"] is None else f"{row['bound']:.4f}"
        boole = "" if row["boole_bound"] is None else f"{row['boole_bound']:.4f}"
        rate = "" if row["violation_rate"] is None else f"{row['violation_rate']:.4f}"
        ci = "" if row["ci"] is None else f"[{row['ci'][0]:.4f}, {row['ci'][1]:.4f}]"
        cost = f"{row['cost']:9.5f}" if row["feasible"] else "-"
        print(f"{row['method']:16s} {row['allocation'] or '-':>10s} {row['status']:>10s} "
              f"{cost:>9s} {bound:>7s} {boole:>7s} {rate:>13s} {ci:>16s}")
        if row["lowest_feasible_budget"] is not None:
            print(f"  no plan within Δ={a.budget:g} ({row['allocation']}): the smallest budget "
                  f"with one is {row['lowest_feasible_budget']:.2f}")
    _write_json(a.json_file, to_jsonable(r))
    return 0


def cmd_toy(a):
    """``superr toy``: D-TO vs SuperR-TO (§VII-A, Fig. 2), a resumable campaign."""
    from .experiments import toy
    from .experiments.campaign import to_jsonable

    if a.budget is not None:
        return cmd_toy_budget(a)
    for opt in ("allocation", "bound", "variant"):
        if getattr(a, opt) is not None:
            raise ca.ArgumentError(f"--{opt}", "--budget beside it",
                                   f"--{opt} {getattr(a, opt)} alone")

    r = toy.run(trials=a.trials, seed=a.seed, workers=a.workers, qp=a.qp,
                progress=not a.quiet, results_dir=_toy_dir(a))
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
    try:
        from .viz.plots import toy_figure

        png = toy_figure(panels, toy.SETTINGS, os.path.join(a.out, "toy_fig2.png"))
        print(f"wrote {png}")
    except ImportError as exc:  # figures are optional output (extra "viz")
        print(f"figure skipped: {exc}")
    _write_json(a.json_file, to_jsonable(r))
    return 0


EXPERIMENTS = {  # name -> (module, figure function, title)
    "racetrack": ("racetrack", "racetrack_figure", "superr racetrack (§VII-B1, Fig. 4)"),
    "obstacle": ("obstacle", "obstacle_figure", "superr obstacle (§VII-B2, Fig. 5)"),
    "crossing": ("crossing", "crossing_figure", "superr crossing (Fig. 1)"),
}


def run_mpc_experiment(name, a, *, quick=False, hooks=()):
    """Run one closed-loop experiment campaign; returns (rows, text, module). ``hooks``
    (:class:`superr.sim.ClosedLoop` hooks) run the trials in this process."""
    import importlib

    from .experiments.report import format_mpc_rows, mpc_rows

    modname, _, title = EXPERIMENTS[name]
    mod = importlib.import_module(f".experiments.{modname}", __package__)
    from .experiments.files import check_experiment_files

    os.makedirs(a.out, exist_ok=True)
    results_path = os.path.join(a.out, f"{name}_{a.seed}_{a.trials}_{a.qp}.jsonl")
    check_experiment_files(a.out, name, results_path, record=getattr(a, "record", False))
    kw = dict(trials=a.trials, seed=a.seed, workers=a.workers, qp=a.qp,
              progress=not a.quiet, out=a.out if a.record else None,
              results_path=results_path, scheduler=getattr(a, "scheduler", None))
    if getattr(a, "source", None):
        kw["sources"] = a.source
    if getattr(a, "methods", None):
        kw["methods"] = a.methods
    if getattr(a, "budget", None) is not None:  # SuperR-MPC with a joint budget, beside
        from .experiments.closed_loop import ALL_METHODS, budget_method

        kw["methods"] = [*kw.get("methods", ALL_METHODS), budget_method(a.budget)]
    if hooks:
        kw["hooks"] = list(hooks)
    recs = mod.run(**kw)
    a.errored = getattr(a, "errored", 0) + _trial_errors(recs)
    methods = list(dict.fromkeys(r["spec"]["method"] for r in recs))
    rows = mpc_rows(recs, mod.PAPER, methods)
    text = format_mpc_rows(f"\n{title} — {a.trials} trials per method, seed {a.seed}, qp {a.qp}",
                           rows, mod.PAPER)
    return rows, text, mod


def cmd_mpc(a):
    """``superr racetrack|obstacle|crossing``: one closed-loop campaign, its table and figure."""
    from .experiments.campaign import to_jsonable

    name = a.command
    hooks = []
    if a.viz:  # live meshcat: a hook on every trial's loop, trials in this process
        from .viz.live import LiveHook

        hooks.append(LiveHook())
        a.workers = 1
        print(f"meshcat: open {hooks[0].scene.url()}")
    rows, text, mod = run_mpc_experiment(name, a, hooks=hooks)
    print(text)
    if a.record:
        try:
            from .experiments.files import load_records
            from .viz import plots

            fig = getattr(plots, EXPERIMENTS[name][1])
            by = load_records(a.out, name)
            png = fig(by if name != "crossing" else [r for v in by.values() for r in v],
                      os.path.join(a.out, f"{name}.png"))
            print(f"wrote {png}")
            png = plots.parameter_figure(load_records(a.out, name),
                                         os.path.join(a.out, f"{name}_parameters.png"))
            if png:
                print(f"wrote {png}")
        except (ImportError, AttributeError) as exc:  # figures are optional output
            print(f"figure skipped: {exc}")
    _write_json(a.json_file, to_jsonable({"experiment": name, "trials": a.trials,
                                          "seed": a.seed, "qp": a.qp, "results": rows,
                                          "paper": mod.PAPER}))
    return 1 if a.errored else 0


def cmd_bench(a):
    """``superr bench TARGET``: medians and p90 by phase (never a test)."""
    from . import bench

    fn = bench.TARGETS.get(a.target)
    if fn is None:
        from .exceptions import UnknownNameError

        raise UnknownNameError("bench target", a.target, list(bench.TARGETS))
    res = fn(repeats=a.repeats, qp=a.qp)
    print(bench.format_rows(res))
    _write_json(a.json_file, res)
    return 0


QUICK = {"toy": 1000, "racetrack": 8, "obstacle": 8, "crossing": 8}
FULL = {"toy": 1000, "racetrack": 100, "obstacle": 20, "crossing": 20}


def _toy_rows(a, counts):
    """The toy's rows of the reproduce table and its result dict."""
    from .experiments import toy
    from .experiments.report import wilson_interval

    r = toy.run(trials=counts["toy"], seed=a.seed, workers=a.workers, qp=a.qp,
                progress=not a.quiet, scheduler=a.scheduler,
                results_dir=os.path.join(a.out, f"toy_{a.seed}_{counts['toy']}_{a.qp}"))
    r.pop("_figure")
    paper_toy = {0.5: "nearly half fail", 0.1: 0.884, 0.048: 0.904}
    table = []
    for row in r["results"]:
        d = row["delta"]
        name = "D-TO" if d >= 0.5 else f"SuperR-TO δ={d:.3g}"
        if d == r["lowest_feasible_delta"] and round(d, 3) != 0.048:
            name += " (lowest feasible)"
        ci = wilson_interval(row["successes"], row["trials"]) if row["trials"] else None
        table.append({"experiment": "toy", "method": name,
                      "ours": row["success_rate"] if row["feasible"] else "infeasible",
                      "ci": ci, "paper": paper_toy.get(round(d, 3)),
                      "iter_ms": None, "paper_ms": None})
    return table, r


def _mpc_rows(a, name, counts):
    """One closed-loop experiment's rows of the reproduce table and its result dict."""
    ns = argparse.Namespace(trials=counts[name], seed=a.seed, workers=a.workers, qp=a.qp,
                            quiet=a.quiet, out=a.out, record=False, scheduler=a.scheduler)
    rows, _, mod = run_mpc_experiment(name, ns)
    a.errored = getattr(a, "errored", 0) + ns.errored
    table = [{"experiment": name, "method": row["method"], "ours": row["success_rate"],
              "ci": row["ci95"], "paper": mod.PAPER.get(row["method"]),
              "iter_ms": (row["iteration_ms"] or {}).get("median"),
              "paper_ms": mod.PAPER.get("iteration_ms") if row["method"] == "SuperR-MPC"
              else None,
              "backoff": row.get("mean_backoff"), "rmse": row.get("tracking_rmse")}
             for row in rows]
    return table, {"results": rows, "paper": mod.PAPER}


def _print_reproduce(table, mode, counts, a):
    from .experiments.report import SUCCESS_NOTE, format_table

    def pct(v):
        return "-" if v is None else (v if isinstance(v, str) else f"{100 * v:.1f}%")

    def ci(v):
        return "-" if v is None else f"[{100 * v[0]:.0f}, {100 * v[1]:.0f}]"

    def ms(v):
        return "-" if v is None else f"{v:.2f} ms"

    def metres(v):
        return "-" if v is None else f"{v:.4f} m"

    print(f"\nsuperr reproduce ({mode}: trials per method {counts}, seed {a.seed}, qp {a.qp})")
    print(format_table(table, ["experiment", "method", "ours", "ci", "paper", "iter_ms",
                               "paper_ms", "backoff", "rmse"],
                       ["experiment", "method", "our success rate", "95% CI",
                        "paper's success rate", "our median iter", "paper iter",
                        "mean backoff", "tracking rmse"],
                       formats={"ours": pct, "ci": ci, "paper": pct, "iter_ms": ms,
                                "paper_ms": ms, "backoff": metres, "rmse": metres}))
    print("success rate: toy, the share of perturbed open-loop rollouts whose every knot stays "
          "in the corridor and clear of the obstacle;\n  closed loop, the share of trials "
          + SUCCESS_NOTE)
    print("mean backoff: first-knot back-off of the state constraints (walls, obstacle);"
          " tracking rmse: true position to the reference.")
    print("paper iteration times: C++ on an i7 (racetrack), Odroid XU4 (obstacle, crossing);"
          " ours: Python, one core per worker process.")
    if any(r["method"].startswith("Adaptive") for r in table):
        from .experiments.closed_loop import FILTER_NOTE

        print(FILTER_NOTE)


def cmd_reproduce(a):
    """All four experiments, one table: ours (95 % CI) beside the paper's, with timings."""
    from .experiments.campaign import to_jsonable

    counts = QUICK if a.quick else FULL
    table, per = [], {}
    rows, per["toy"] = _toy_rows(a, counts)
    table += rows
    for name in ("racetrack", "obstacle", "crossing"):
        rows, per[name] = _mpc_rows(a, name, counts)
        table += rows
    from .experiments import arm_cli  # beyond the paper: the Panda's carry

    beyond, per["arm"] = arm_cli.reproduce_rows(a, a.quick)
    mode = "quick" if a.quick else "full"
    _print_reproduce(table, mode, counts, a)
    print(arm_cli.format_beyond(beyond, per["arm"]["counts"]))
    _write_json(a.json_file, to_jsonable({"mode": mode, "counts": counts, "table": table,
                                          "beyond_the_paper": beyond, "experiments": per}))
    return 1 if getattr(a, "errored", 0) else 0


def cmd_sources(a):
    """``superr sources``: the registered uncertainty sources and where they come from."""
    from .uncertainty import SOURCES

    for name in SOURCES.names():
        cls = SOURCES.get(name)
        doc = plain((cls.__doc__ or "").strip().splitlines()[0]) if cls.__doc__ else ""
        print(f"{name:18s} {SOURCES.origin(name)}\n{'':18s} {doc}")
    return 0


def cmd_backends(a):
    """Installed backends: toy D-TO time and optimum, infeasibility certificate, the QP time
    of one SQP iteration over a short racetrack run, and whether each is fit for MPC."""
    from .bench.survey import format_row, header, survey_all

    print(header(a.steps, a.repeats), flush=True)
    rows = survey_all(repeats=a.repeats, steps=a.steps,
                      progress=lambda s: print(format_row(s), flush=True))
    return 0 if any(s.suitable for s in rows) else 1


def _method_list(text):
    """``--methods``: comma-separated names of the closed-loop methods, checked."""
    from .experiments.closed_loop import KNOWN_METHODS

    names = [m.strip() for m in str(text).split(",") if m.strip()]
    bad = [m for m in names if m not in KNOWN_METHODS]
    if bad or not names:
        raise argparse.ArgumentTypeError(
            f"expected comma-separated names from {', '.join(KNOWN_METHODS)}, got {text!r}")
    return list(dict.fromkeys(names))


def _add_toy(sub):
    """``superr toy``: the toy's campaign, or the calibration of a joint budget."""
    t = sub.add_parser("toy", help="the paper's 2-D toy example (§VII-A, Fig. 2)")
    _common(t, 1000)
    t.add_argument("--budget", type=ca.probability, default=None,
                   help="joint risk budget over the whole plan: calibrate it instead")
    t.add_argument("--allocation", choices=("uniform", "iterative", "both"), default=None,
                   help="risk allocation of --budget (default both)")
    t.add_argument("--bound", choices=("hunter", "boole"), default=None,
                   help="the joint bound --budget keeps: hunter (default; counts the rows' "
                        "correlations across knots) or boole (Σ δ)")
    t.add_argument("--variant", choices=("paper", "wide"), default=None,
                   help="the toy's geometry for --budget: paper (default) or wide (obstacle "
                        "radius 0.125, a 7.5 cm gap beneath it, where budgets of 0.1 and 0.05 "
                        "have plans)")
    t.set_defaults(fn=cmd_toy)


def _add_experiments(sub):
    """``superr racetrack | obstacle | crossing``: the paper's MPC experiments."""
    for name, (_, _, title) in EXPERIMENTS.items():
        e = sub.add_parser(name, help=title.replace("superr ", "the paper's "))
        _common(e, 100 if name == "racetrack" else 20)
        e.add_argument("--no-record", dest="record", action="store_false",
                       help="do not keep per-trial trajectories (no figure)")
        e.add_argument("--viz", action="store_true",
                       help="watch the trials live in meshcat (127.0.0.1; runs in-process)")
        e.add_argument("--scheduler", default=None,
                       help="Dask scheduler address tcp://HOST:PORT (superr[cluster])")
        if name == "racetrack":
            e.add_argument("--source", action="append", default=[],
                           help="extra registered source for SuperR-MPC, NAME or NAME:ARG")
            e.add_argument("--budget", type=ca.probability, default=None,
                           help="also run SuperR-MPC with this joint risk budget per step "
                                "over the walls (iterative allocation; the rotor bounds "
                                "keep the per-row delta 0.02) beside the per-row delta")
        e.add_argument("--methods", type=_method_list, default=None,
                       help="comma-separated subset of the methods (default: all of "
                            "D-MPC,PS-MPC,SuperR-MPC,Adaptive-SuperR-MPC)")
        e.set_defaults(fn=cmd_mpc)


def build_parser():
    """The ``superr`` argument parser (one-line errors, checked types)."""
    p = _Parser(prog="superr", description=plain(__doc__.splitlines()[0]))
    p.add_argument("--version", action="version", version=f"%(prog)s {_dist_version('superr')}")
    sub = p.add_subparsers(dest="command", required=True)
    _add_toy(sub)
    _add_experiments(sub)
    from .experiments import arm_cli

    e = arm_cli.add_parser(sub, _common, ca.positive_int, ca.probability)
    e._option_string_actions["--trials"].help = ("trials per method (default: all of "
                                                 "--payloads x --seeds)")
    b = sub.add_parser("bench", help="timing medians of solves, by phase")
    from . import bench

    b.add_argument("target", choices=tuple(bench.TARGETS),
                   help="toy, quadrotor, obstacle, or qp (every backend on the same "
                        "recorded racetrack QPs, by horizon)")
    b.add_argument("--repeats", type=ca.positive_int, default=200,
                   help="timed solves or MPC steps per row (default 200)")
    b.add_argument("--qp", default=DEFAULT_QP,
                   help="backend (for `bench qp`: comma-separated backends to compare)")
    b.add_argument("--json", dest="json_file", default=None, help="write the rows as JSON here")
    b.set_defaults(fn=cmd_bench)
    r = sub.add_parser("reproduce", help="all four experiments, ours beside the paper's")
    r.add_argument("--quick", action="store_true", help="few trials (what `make run` runs)")
    r.add_argument("--seed", type=ca.seed, default=0, help="base seed (default 0)")
    r.add_argument("--workers", type=ca.positive_int, default=None,
                   help="worker processes (default: all cores)")
    r.add_argument("--qp", default=DEFAULT_QP, help="QP backend (see `superr backends`)")
    r.add_argument("--out", default="results",
                   help="output directory: the campaigns' trials (a rerun resumes them)")
    r.add_argument("--json", dest="json_file", default=None,
                   help="write the table and every experiment's results as JSON here")
    r.add_argument("--quiet", action="store_true", help="no progress bars")
    r.add_argument("--scheduler", default=None, help="Dask scheduler tcp://HOST:PORT")
    r.set_defaults(fn=cmd_reproduce)
    s = sub.add_parser("sources", help="list registered uncertainty sources")
    s.set_defaults(fn=cmd_sources)
    from .viz import replay

    replay.add_parser(sub)
    q = sub.add_parser("backends", help="installed QP backends: timed, checked, fit for MPC?")
    q.add_argument("--repeats", type=ca.positive_int, default=10,
                   help="timed toy D-TO solves per backend")
    q.add_argument("--steps", type=ca.positive_int, default=50,
                   help="racetrack SuperR-MPC steps per backend (QP time, fallbacks)")
    q.set_defaults(fn=cmd_backends)
    return p


def _format_warning(message, category, filename, lineno, line=None):
    """superr's own warnings as one line ``superr: warning: …`` (others as Python shows them)."""
    from .warnings import SuperrWarning

    if issubclass(category, SuperrWarning):
        return f"superr: warning: {message}\n"
    return _PY_FORMAT_WARNING(message, category, filename, lineno, line)


_PY_FORMAT_WARNING = warnings.formatwarning


def main(argv=None) -> int:
    """The ``superr`` command. Exit 0 on success, 1 if trials errored, 2 on a bad argument or
    a superr error, 130 when interrupted; errors are one line (``SUPERR_DEBUG=1`` re-raises)."""
    args = build_parser().parse_args(argv)
    old, warnings.formatwarning = warnings.formatwarning, _format_warning
    try:
        ca.check_common(args)
        return int(args.fn(args) or 0)
    except SuperrError as exc:
        if os.environ.get("SUPERR_DEBUG"):
            raise
        print(f"superr: error: {exc}", file=sys.stderr)
        from .experiments.campaign import TrialError

        return 1 if isinstance(exc, TrialError) else 2  # trials that errored: 1
    except KeyboardInterrupt:
        print("superr: interrupted (finished trials are kept; rerun to resume)", file=sys.stderr)
        return 130
    except Exception as exc:  # noqa: BLE001 - a command never ends in a traceback
        if os.environ.get("SUPERR_DEBUG"):
            raise
        print(f"superr: error: internal error {type(exc).__name__}: {exc} "
              "(SUPERR_DEBUG=1 shows the traceback)", file=sys.stderr)
        return 1
    finally:
        warnings.formatwarning = old


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
