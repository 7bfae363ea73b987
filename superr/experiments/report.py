"""Summaries of campaign results: success rates with Wilson intervals, timings, tables.

These work on the records returned by :func:`superr.experiments.campaign.run_campaign`
(``{"key", "spec", "result"}``) or on plain result dicts; a field is looked up in the
result first, then in the spec.
"""

from __future__ import annotations

import math
from statistics import NormalDist

import numpy as np

from ..exceptions import InputError

__all__ = ["format_ci", "format_table", "percentiles_ms", "summarise", "wilson_interval"]


def wilson_interval(successes: int, trials: int, confidence: float = 0.95) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion.

    Parameters
    ----------
    successes, trials : int
        Counts, ``0 <= successes <= trials``. ``trials == 0`` gives ``(0.0, 1.0)``.
    confidence : float
        Two-sided level in (0, 1).

    Returns
    -------
    (lo, hi) : tuple of float
        E.g. ``wilson_interval(50, 100)`` is about ``(0.404, 0.596)``.
    """
    if not 0.0 < confidence < 1.0:
        raise InputError("confidence", "a float in (0, 1)", repr(confidence))
    if int(trials) != trials or trials < 0:
        raise InputError("trials", "a non-negative int", repr(trials))
    if int(successes) != successes or not 0 <= successes <= trials:
        raise InputError("successes", f"an int in [0, {trials}]", repr(successes))
    n = int(trials)
    if n == 0:
        return 0.0, 1.0
    z = NormalDist().inv_cdf(0.5 + confidence / 2.0)
    p = successes / n
    denom = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z / denom * math.sqrt(p * (1.0 - p) / n + z * z / (4 * n * n))
    lo = 0.0 if successes == 0 else max(0.0, centre - half)
    return lo, 1.0 if successes == n else min(1.0, centre + half)


def _field(row: dict, name: str):
    if isinstance(row.get("result"), dict):
        for part in (row["result"], row.get("spec") or {}):
            if name in part:
                return part[name]
        return row.get(name)
    return row.get(name)


def summarise(results, by=("method",), confidence: float = 0.95) -> list[dict]:
    """Success counts per group.

    Parameters
    ----------
    results : iterable of dict
        Campaign records or result dicts, each with a boolean ``success`` (or an
        ``error`` entry: such trials are counted under ``errors``, not in ``trials``).
    by : str or sequence of str
        Fields to group on (looked up in the result, then the spec); missing -> ``None``.
    confidence : float
        Level of the Wilson interval stored under ``ci95``.

    Returns
    -------
    list of dict
        Per group, in order of first appearance: the ``by`` fields, ``trials``,
        ``successes``, ``success_rate`` (NaN without trials), ``ci95`` = (lo, hi), ``errors``.
    """
    by = (by,) if isinstance(by, str) else tuple(by)
    groups: dict[tuple, dict] = {}
    for i, row in enumerate(results):
        gkey = tuple(_field(row, f) for f in by)
        g = groups.setdefault(gkey, {"trials": 0, "successes": 0, "errors": 0})
        if _field(row, "error") is not None and _field(row, "success") is None:
            g["errors"] += 1
            continue
        ok = _field(row, "success")
        if not isinstance(ok, (bool, np.bool_)):
            raise InputError(f"results[{i}]", "a boolean 'success' (or an 'error')", repr(ok))
        g["trials"] += 1
        g["successes"] += int(bool(ok))
    rows = []
    for gkey, g in groups.items():
        n, s = g["trials"], g["successes"]
        rows.append({**dict(zip(by, gkey, strict=True)), "trials": n, "successes": s,
                     "success_rate": s / n if n else float("nan"),
                     "ci95": wilson_interval(s, n, confidence), "errors": g["errors"]})
    return rows


def percentiles_ms(samples_seconds) -> dict[str, float]:
    """``{"mean", "median", "p90"}`` of timing samples given in seconds, in milliseconds."""
    a = np.asarray(samples_seconds, dtype=float).ravel()
    if a.size == 0 or not np.all(np.isfinite(a)):
        raise InputError("samples_seconds", "a non-empty array of finite times",
                         "no samples" if a.size == 0 else "NaN or inf")
    ms = 1e3 * a
    return {"mean": float(ms.mean()), "median": float(np.median(ms)),
            "p90": float(np.percentile(ms, 90))}


def format_ci(rate: float, ci, digits: int = 3) -> str:
    """``"0.950 [0.931, 0.966]"``: a rate with its interval (``"-"`` for NaN/None)."""
    if rate is None or (isinstance(rate, float) and math.isnan(rate)):
        return "-"
    return f"{rate:.{digits}f} [{ci[0]:.{digits}f}, {ci[1]:.{digits}f}]"


def _cell(value, fmt) -> str:
    if fmt is not None:
        return fmt(value) if callable(fmt) else format(value, fmt)
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "-"
    if isinstance(value, (bool, np.bool_)):
        return "yes" if value else "no"
    if isinstance(value, (float, np.floating)):
        return f"{value:.4g}"
    if isinstance(value, tuple) and len(value) == 2 and all(
            isinstance(v, (int, float, np.number)) for v in value):
        return f"[{value[0]:.3g}, {value[1]:.3g}]"
    return str(value)


def format_table(rows, columns, headers=None, *, formats=None) -> str:
    """A plain, aligned text table for the terminal.

    Parameters
    ----------
    rows : iterable of dict
        One dict per row; a missing column prints ``-``.
    columns : sequence of str
        Keys to print, in order.
    headers : sequence of str, optional
        Column titles (default: the keys).
    formats : dict, optional
        Per column, a format spec (``".1f"``) or a callable ``value -> str``. Otherwise
        floats print with 4 significant digits, ``(lo, hi)`` pairs as ``[lo, hi]``,
        ``None``/NaN as ``-``.

    Returns
    -------
    str
        Header, a dashed rule and the rows; numbers right-aligned, text left-aligned;
        no trailing newline.
    """
    columns = list(columns)
    headers = list(columns if headers is None else headers)
    if len(headers) != len(columns):
        raise InputError("headers", f"{len(columns)} titles (one per column)", str(len(headers)))
    formats = formats or {}
    rows = list(rows)
    cells = [[_cell(r.get(c), formats.get(c)) if c in r else "-" for c in columns]
             for r in rows]
    def num(v):
        return isinstance(v, (int, float, np.number)) and not isinstance(v, (bool, np.bool_))

    present = [[r[c] for r in rows if r.get(c) is not None] for c in columns]
    numeric = [bool(vals) and all(num(v) for v in vals) for vals in present]
    widths = [max([len(h)] + [len(row[j]) for row in cells]) for j, h in enumerate(headers)]

    def line(items):
        return "  ".join(s.rjust(w) if num else s.ljust(w)
                         for s, w, num in zip(items, widths, numeric, strict=True)).rstrip()

    out = [line(headers), "  ".join("-" * w for w in widths)]
    out += [line(row) for row in cells]
    return "\n".join(out)


def _pooled(res, key, squared=False):
    """Step-weighted mean of the per-trial ``key`` (RMS of it if ``squared``), or None."""
    pairs = [(r[key], r.get("steps", 1)) for r in res if r.get(key) is not None]
    if not pairs:
        return None
    v, w = np.array(pairs, float).T
    m = float(np.sum(w * (v * v if squared else v)) / np.sum(w))
    return float(np.sqrt(m)) if squared else m


def mpc_rows(records, paper: dict, methods) -> list[dict]:
    """Rows of a closed-loop experiment (``--json`` contract): per method, success with its
    Wilson 95 % interval, iteration and sensitivity times over every MPC step, outcomes,
    and conservatism beside robustness:

    - ``mean_backoff`` [m]: the mean, over every MPC step of every trial of the method, of
      the mean back-off of the state-constraint rows at knot 1 (walls, obstacle; input
      bounds excluded), i.e. the trials' ``mean_backoff`` weighted by their steps;
    - ``tracking_rmse`` [m]: the RMS over those steps of the distance from the true position
      to the reference (the trials' ``tracking_rmse`` pooled by steps).

    Failed trials count with the steps they ran. Both are None when no trial reports them.
    """
    rows = []
    for m in methods:
        recs = [r for r in records if r["spec"]["method"] == m and not r["spec"].get("nominal")]
        res = [r["result"] for r in recs if "error" not in r["result"]]
        n, s = len(res), sum(bool(r["success"]) for r in res)
        it = np.concatenate([r["iteration_samples_ms"] for r in res]) if res else np.zeros(0)
        sens = [r["sensitivity_ms"] for r in res]
        outcomes: dict[str, int] = {}
        for r in res:
            outcomes[r["outcome"]] = outcomes.get(r["outcome"], 0) + 1
        rows.append({
            "method": m, "trials": n, "successes": s,
            "success_rate": s / n if n else None,
            "ci95": list(wilson_interval(s, n)) if n else None,
            "paper_success_rate": paper.get(m),
            "iteration_ms": ({"mean": float(it.mean()), "median": float(np.median(it)),
                              "p90": float(np.percentile(it, 90))} if it.size else None),
            "sensitivity_ms": float(np.mean(sens)) if sens else None,
            "mean_backoff": _pooled(res, "mean_backoff"),
            "tracking_rmse": _pooled(res, "tracking_rmse", squared=True),
            "outcomes": outcomes,
            "errors": len(recs) - n,
            "trials_detail": [{"key": r["key"], "param_set": r["spec"].get("param_set"),
                               "success": r["result"].get("success"),
                               "outcome": r["result"].get("outcome", "error")} for r in recs],
        })
    return rows


#: what a closed-loop trial's success means (printed under the tables)
SUCCESS_NOTE = ("that fly the whole run without a collision (the true robot inside a wall or "
                "obstacle), a loss of control (tilt over 60° or altitude off the reference by "
                "0.75 m) or more than 10 fallback steps in a row; reaching the "
                "goal is not required (obstacle, crossing: the unmodelled hanging mass leaves "
                "the robot 0.6-0.7 m from it, the MPC having no integral action)")


def format_mpc_rows(title: str, rows, paper: dict, success_note: str = SUCCESS_NOTE) -> str:
    """The terminal table of a closed-loop experiment, ours beside the paper's, with what its
    success means (``success_note``, after "success: trials ")."""
    def num(v, fmt):
        return "-" if v is None else format(v, fmt)

    w = max([11] + [len(r["method"]) for r in rows])
    lines = [title,
             f"{'method':{w}s} {'success (95% CI)':>24s} {'paper':>6s} {'iter mean':>9s} "
             f"{'median':>7s} {'p90':>7s} {'sens.':>6s} {'backoff':>8s} {'rmse':>6s}  outcomes"]
    for r in rows:
        sr = (f"{r['successes']}/{r['trials']} = {100 * r['success_rate']:5.1f}% "
              f"[{100 * r['ci95'][0]:.0f}, {100 * r['ci95'][1]:.0f}]") if r["trials"] else "-"
        pp = "-" if r["paper_success_rate"] is None else f"{100 * r['paper_success_rate']:.0f}%"
        nan = float("nan")
        it = r["iteration_ms"] or {"mean": nan, "median": nan, "p90": nan}
        oc = ", ".join(f"{k} {v}" for k, v in sorted(r["outcomes"].items()))
        bo = num(r.get("mean_backoff"), ".4f")
        rm = num(r.get("tracking_rmse"), ".3f")
        lines.append(f"{r['method']:{w}s} {sr:>24s} {pp:>6s} {it['mean']:7.2f}ms "
                     f"{it['median']:5.2f}ms {it['p90']:5.2f}ms "
                     f"{r['sensitivity_ms'] or 0:4.2f}ms {bo:>7s}m {rm:>5s}m  {oc}")
    if "iteration_ms" in paper:
        lines.append(f"paper: {paper['iteration_ms']} ms per iteration"
                     + (f", {paper['sensitivity_ms']} ms of it sensitivities"
                        if "sensitivity_ms" in paper else "")
                     + f" ({paper.get('platform', 'C++')}); ours: Python, one core per worker")
    lines.append("backoff: mean first-knot back-off of the state constraints [m]; rmse: "
                 "position error to the reference [m]")
    if any(r["method"].startswith("Adaptive") or "joint-filter" in r["method"] for r in rows):
        from .closed_loop import FILTER_NOTE

        lines.append(FILTER_NOTE)
    lines.append("success: trials " + success_note)
    return "\n".join(lines)
