"""The ``superr arm`` command and the arm's rows of ``superr reproduce`` ("beyond the paper").

The campaign is resumable: every finished trial goes to
``OUT/arm_{seed}_{payloads}x{seeds}_{qp}[_crossing].jsonl`` at once, and a rerun with the same
options skips the trials already there. ``--trials N`` keeps the first ``N`` trials per
method of the ``--payloads × --seeds`` grid (payload sets first). ``--record`` writes each
trial it runs (not those resumed from the results file) as a replay record
(``OUT/arm/METHOD/trial_NNNN.json``, see :mod:`~superr.experiments.arm_record`) for
``superr viz OUT --experiment arm --trial N``.
"""

from __future__ import annotations

import argparse
import os

from .report import format_mpc_rows, mpc_rows

TITLE = "superr arm (beyond the paper: Panda, uncertain payload and obstacle)"
QUICK = {"payloads": 2, "seeds": 2}  # `superr reproduce --quick`: 4 trials per method
#: what an arm trial's success means (printed under its table)
SUCCESS = ("in which no collision sphere (hand, payload) touches the table or the true "
           "obstacle at any step, every torque command stays inside the limits, and the hand "
           "ends within 3 cm of the goal")
NOTE = ("Adaptive-SuperR-MPC: joint UKF on (q, v, payload) with state noise q_joint_v; the "
        "other methods' UKF uses q_ukf_v (100x larger) to cover the payload's torque. "
        "'Joint filter (payload fixed)' = the same joint filter, payload held at the prior.")


def method_list(text):
    """``--methods``: comma-separated names of the arm's methods, checked."""
    from .arm_trial import KNOWN

    names = [m.strip() for m in str(text).split(",") if m.strip()]
    bad = [m for m in names if m not in KNOWN]
    if bad or not names:
        raise argparse.ArgumentTypeError(
            f"expected comma-separated names from {', '.join(KNOWN)}, got {text!r}")
    return list(dict.fromkeys(names))


def add_parser(sub, common, positive_int, probability=float):
    """Register ``superr arm`` on the subparsers ``sub`` (``common`` adds the shared options;
    ``positive_int``, ``probability``: the command line's checked types)."""
    e = sub.add_parser("arm", help="beyond the paper: a Panda carrying an uncertain payload "
                                   "past an uncertain obstacle")
    common(e, None)
    e.add_argument("--payloads", type=positive_int, default=10,
                   help="payload sets (default 10)")
    e.add_argument("--seeds", type=positive_int, default=10,
                   help="noise seeds per payload set (default 10)")
    e.add_argument("--crossing", action="store_true",
                   help="the moving variant: the obstacle crosses the hand's line")
    e.add_argument("--record", action="store_true",
                   help="write each trial run's replay record to OUT/arm/METHOD/trial_NNNN.json "
                        "(for superr viz OUT --experiment arm --trial N)")
    e.add_argument("--scheduler", default=None,
                   help="Dask scheduler address tcp://HOST:PORT (superr[cluster])")
    e.add_argument("--methods", type=method_list, default=None,
                   help="comma-separated subset of the methods (default: D-MPC,PS-MPC,"
                        "SuperR-MPC,Adaptive-SuperR-MPC; also 'Joint filter (payload "
                        "fixed)', the ablation)")
    e.add_argument("--budget", type=probability, default=None,
                   help="also run SuperR-MPC with this joint risk budget per step over "
                        "the table and the obstacle (iterative allocation; torque and joint "
                        "limits keep the per-row delta) beside the per-row delta")
    e.set_defaults(fn=cmd_arm)
    return e


def run_arm(a, payloads, seeds, trials=None, crossing=False, methods=None, budget=None):
    """Run (or resume) the campaign; ``(rows, text)`` of :func:`~.report.mpc_rows`.
    ``budget``: also SuperR-MPC with that joint risk budget per step
    (:func:`~.closed_loop.budget_method`)."""
    from . import arm
    from .closed_loop import ALL_METHODS, budget_method
    from .files import check_results_path

    if budget is not None:
        methods = [*(methods or ALL_METHODS), budget_method(budget)]

    os.makedirs(a.out, exist_ok=True)
    tag = "_crossing" if crossing else ""
    path = os.path.join(a.out, f"arm_{a.seed}_{payloads}x{seeds}_{a.qp}{tag}.jsonl")
    check_results_path(path)
    kw = {"methods": methods} if methods else {}
    recs = arm.run(trials=trials, payloads=payloads, seeds=seeds, seed=a.seed,
                   workers=a.workers, qp=a.qp, progress=not a.quiet, results_path=path,
                   settings=arm.CROSSING if crossing else None,
                   scheduler=getattr(a, "scheduler", None),
                   record_dir=a.out if getattr(a, "record", False) else None, **kw)
    bad = [r for r in recs if "error" in r["result"]]
    a.errored = getattr(a, "errored", 0) + len(bad)
    if bad:
        import sys

        print(f"superr: error: {len(bad)} of {len(recs)} trials failed; first "
              f"({bad[0]['key']}): {bad[0]['result']['error']}", file=sys.stderr)
    names = list(dict.fromkeys(r["spec"]["method"] for r in recs))
    rows = mpc_rows(recs, {}, names)
    n = max((r["trials"] for r in rows), default=0)
    title = (f"\n{TITLE}{' — crossing' if crossing else ''} — {n} trials per method "
             f"({payloads} payloads x {seeds} seeds), seed {a.seed}, qp {a.qp}")
    from .closed_loop import FILTER_NOTE  # the quadrotor's note: not this experiment's

    text = format_mpc_rows(title, rows, {}, SUCCESS).replace(
        "position error to the reference", "hand position error to the reference").replace(
        "\n" + FILTER_NOTE, "")
    if any(r["method"].startswith("Adaptive") for r in rows):
        text += "\n" + NOTE
    return rows, text


def cmd_arm(a):
    """``superr arm``: the campaign, its table, ``--json``."""
    from .campaign import to_jsonable

    rows, text = run_arm(a, a.payloads, a.seeds, a.trials, a.crossing, a.methods, a.budget)
    print(text)
    if a.json_file:
        _write_json(a.json_file, to_jsonable({"experiment": "arm", "crossing": a.crossing,
                                              "payloads": a.payloads, "seeds": a.seeds,
                                              "trials": a.trials, "seed": a.seed,
                                              "qp": a.qp, "budget": a.budget,
                                              "results": rows}))
    return 1 if a.errored else 0


def _write_json(path, obj) -> None:
    """``obj`` as indented JSON at ``path`` (its folder made), as the other commands do."""
    import json

    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    with open(path, "w") as f:
        json.dump(obj, f, indent=1)
    print(f"wrote {path}")


def reproduce_rows(a, quick):
    """The arm's rows of the reproduce table ("beyond the paper") and its result dict."""
    n = QUICK if quick else {"payloads": 10, "seeds": 10}
    ns = argparse.Namespace(seed=a.seed, workers=a.workers, qp=a.qp, quiet=a.quiet,
                            out=a.out, scheduler=a.scheduler)
    rows, _ = run_arm(ns, n["payloads"], n["seeds"])
    a.errored = getattr(a, "errored", 0) + ns.errored
    table = [{"experiment": "arm", "method": row["method"], "ours": row["success_rate"],
              "ci": row["ci95"], "trials": row["trials"],
              "iter_ms": (row["iteration_ms"] or {}).get("median"),
              "iter_p90": (row["iteration_ms"] or {}).get("p90"),
              "backoff": row.get("mean_backoff"), "rmse": row.get("tracking_rmse")}
             for row in rows]
    return table, {"results": rows, "counts": n}


def format_beyond(table, counts) -> str:
    """The "beyond the paper" section of ``superr reproduce``: the arm's table."""
    from .report import format_table

    def pct(v):
        return "-" if v is None else f"{100 * v:.1f}%"

    def ms(v):
        return "-" if v is None else f"{v:.2f} ms"

    def metres(v):
        return "-" if v is None else f"{v:.4f} m"

    head = (f"\nbeyond the paper: superr arm (a Panda carrying an uncertain payload past an "
            f"uncertain obstacle; {counts['payloads']} payloads x {counts['seeds']} seeds)")
    body = format_table(table, ["method", "trials", "ours", "ci", "iter_ms", "iter_p90",
                                "backoff", "rmse"],
                        ["method", "trials", "success", "95% CI", "median iter", "p90 iter",
                         "mean backoff", "hand rmse"],
                        formats={"ours": pct, "iter_ms": ms, "iter_p90": ms,
                                 "backoff": metres, "rmse": metres,
                                 "ci": lambda v: "-" if v is None else
                                 f"[{100 * v[0]:.0f}, {100 * v[1]:.0f}]"})
    return "\n".join([head, body, NOTE])
