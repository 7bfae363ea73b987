"""Matplotlib figures of the paper's experiments, rendered headless (Agg).

Colours follow the paper: nominal plans purple (D), pink (PS), orange (SuperR); rollouts
green (success) and red (failure); the robot orange, obstacles black, targets blue.
``toy_figure`` draws Fig. 2 from the toy experiment; the quadrotor figures (Fig. 1, 4, 5)
take trial records as written by ``--out DIR`` (see :mod:`superr.viz.replay`), and
``timing_figure`` the rows of ``superr bench``.
"""

from __future__ import annotations

import os

from ..optional import require

matplotlib = require("matplotlib", "superr's figures")
matplotlib.use("Agg", force=False)
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.patches import Circle  # noqa: E402

NOMINAL = {"D": "#7b2cbf", "PS": "#e05780", "SuperR": "#f77f00", "Adaptive": "#1b9aaa"}
OK, FAIL = "#2a9d4a", "#d62828"


def _family(method: str) -> str:
    """The colour family of a method's name: D, PS, SuperR or Adaptive (-SuperR)."""
    for fam in ("Adaptive", "SuperR", "PS"):
        if method.startswith(fam):
            return fam
    return "D"


#: the order of the methods in every figure: the paper's (D, PS, SuperR), then Adaptive
FAMILY_ORDER = ("D", "PS", "SuperR", "Adaptive")


def ordered(records_by_method) -> dict:
    """``records_by_method`` with its methods in :data:`FAMILY_ORDER` (D-MPC, PS-MPC,
    SuperR-MPC, Adaptive-SuperR-MPC), not in the order (often alphabetical) they came in;
    methods of one family keep their order."""
    items = list(dict(records_by_method).items())
    return dict(sorted(items, key=lambda kv: FAMILY_ORDER.index(_family(kv[0]))))


def _save(fig, path):
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    fig.savefig(path, dpi=130, bbox_inches="tight")
    plt.close(fig)
    return path


def toy_figure(panels, settings, path):
    """Fig. 2: one panel per (method, plan, stats) with rollouts and the nominal plan.

    ``stats["paths"]`` (n, N+1, 2) and ``stats["success_flags"]`` (trials,) colour the
    rollouts; the corridor ``0 ≤ y ≤ y_max`` and the obstacle are drawn to scale.
    """
    fig, axes = plt.subplots(len(panels), 1, figsize=(7.5, 2.6 * len(panels)), squeeze=False)
    for ax, (method, plan, stats) in zip(axes[:, 0], panels, strict=True):
        paths, flags = stats.get("paths"), stats["success_flags"]
        if paths is not None:  # successes first, failures drawn on top
            fl = np.asarray(flags[: len(paths)], dtype=bool)
            for sel, col in ((fl, OK), (~fl, FAIL)):
                for path_ in paths[sel]:
                    ax.plot(path_[:, 0], path_[:, 1], color=col, lw=0.5, alpha=0.35)
        ax.plot(plan.xs[:, 0], plan.xs[:, 1], "-o", color=NOMINAL[_family(method)], lw=2.5,
                ms=3, label=f"{method} nominal")
        ax.add_patch(Circle(settings["obstacle"], settings["radius"], color="0.35", alpha=0.6))
        ax.axhline(0.0, color="k", lw=1.5)
        ax.axhline(settings["y_max"], color="k", lw=1.5)
        ax.plot(*settings["target"], "b*", ms=12, label="target")
        title = method if plan.delta >= 0.5 else f"{method}, δ = {plan.delta:.3g}"
        ax.set_title(f"{title}: {stats['success_rate'] * 100:.1f} % of "
                     f"{stats['trials']} rollouts succeed")
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.set_xlim(-0.05, 1.1)
        ax.set_ylim(-0.03, 0.23)
        ax.set_aspect("equal")
        ax.legend(loc="upper left", fontsize=7)
    fig.tight_layout()
    return _save(fig, path)


# -- quadrotor experiments (records of ``--out DIR``, see superr.viz.replay) -------------------
ROBOT, OBSTACLE, TARGET = NOMINAL["SuperR"], "0.15", "#1f5fd0"


def _xy(rec):
    return np.asarray(rec["x"], dtype=float)[:, :2]


def _nominal(records):
    """The record flagged ``"nominal": true``, else the first."""
    return next((r for r in records if r.get("nominal")), records[0])


def _success_pct(records):
    records = [r for r in records if not r.get("nominal")]  # the nominal run is no trial
    ok = sum(bool(r.get("success")) for r in records)
    return ok, len(records), (100.0 * ok / len(records) if records else 0.0)


def _rollouts(ax, records, lw=0.7, alpha=0.55, final=None):
    """Executed x-y paths, successes green then failures red on top; ``final`` marks ends."""
    records = [r for r in records if not r.get("nominal")]
    for want in (True, False):
        for r in records:
            if bool(r.get("success")) != want:
                continue
            xy = _xy(r)
            ax.plot(xy[:, 0], xy[:, 1], color=OK if want else FAIL, lw=lw, alpha=alpha)
            if final is not None:
                final(ax, r, xy[-1], want)


def _mark_crash(ax, rec, p, ok):
    if not ok:
        ax.plot(*p, "x", color=FAIL, ms=5)


def _walls(ax, scene):
    for w in scene.get("walls", []):
        c, r = np.asarray(w["center"], float)[:2], float(w["radius"])
        if w.get("side", "outside") == "outside":
            ax.add_patch(Circle(c, r, facecolor="0.55", edgecolor="0.25", lw=1.5, alpha=0.7))
        else:
            ax.add_patch(Circle(c, r, fill=False, edgecolor="0.25", lw=2.5))


def _waypoints(ax, scene, label="waypoints"):
    wp = np.asarray(scene.get("waypoints", []), dtype=float).reshape(-1, 3)
    if len(wp):
        ax.plot(wp[:, 0], wp[:, 1], "*", color=TARGET, ms=12, mec="k", mew=0.5, label=label,
                zorder=5)


def _ellipse(ax, center, cov, delta, **kw):
    """The δ chance-constraint ellipse of the horizontal part of ``cov`` around ``center``."""
    from matplotlib.patches import Ellipse

    from ..tightening import chance_factor

    if cov is None or delta >= 0.5:
        return
    lam, V = np.linalg.eigh(np.asarray(cov, dtype=float)[:2, :2])
    a = chance_factor(delta) * np.sqrt(np.maximum(lam, 0.0))
    ang = np.degrees(np.arctan2(V[1, 1], V[0, 1]))
    ax.add_patch(Ellipse(center[:2], 2 * a[1], 2 * a[0], angle=ang, fill=False, **kw))


def _legend_handles(method_color):
    from matplotlib.lines import Line2D

    return [Line2D([], [], color=OK, lw=1, label="success"),
            Line2D([], [], color=FAIL, lw=1, label="failure"),
            Line2D([], [], color=method_color, lw=2.8, label="nominal")]


def _panels(n, w=4.3, h=4.3):
    fig, axes = plt.subplots(1, n, figsize=(w * n, h), squeeze=False)
    return fig, list(axes[0])


def racetrack_figure(records_by_method, path):
    """Fig. 4: one top view per method (D, PS, SuperR, Adaptive), walls, waypoints, green
    successes / red failures and the nominal run (``"nominal": true``, else the first
    record) bold in the method's colour."""
    records_by_method = ordered(records_by_method)
    fig, axes = _panels(len(records_by_method))
    for ax, (method, recs) in zip(axes, records_by_method.items(), strict=True):
        col = NOMINAL[_family(method)]
        sc = recs[0]["scene"]
        _walls(ax, sc)
        _rollouts(ax, recs, final=_mark_crash)
        nom = _xy(_nominal(recs))
        ax.plot(nom[:, 0], nom[:, 1], color=col, lw=2.8)
        _waypoints(ax, sc)
        ok, n, pct = _success_pct(recs)
        ax.set_title(f"{method}: {pct:.0f} % success ({ok}/{n})")
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.set_aspect("equal")
        ax.autoscale_view()
        ax.legend(handles=_legend_handles(col) + ax.get_legend_handles_labels()[0],
                  loc="upper right", fontsize=7, framealpha=0.85)
    fig.tight_layout()
    return _save(fig, path)


def obstacle_figure(records_by_method, path):
    """Fig. 5: top view around the obstacle per method (D, PS, SuperR, Adaptive); green/red
    trajectories, successful final positions in the method's colour and failures' last
    states in grey; the legend below each panel."""
    records_by_method = ordered(records_by_method)
    fig, axes = _panels(len(records_by_method), w=4.6, h=3.6)
    for ax, (method, recs) in zip(axes, records_by_method.items(), strict=True):
        col = NOMINAL[_family(method)]
        sc = recs[0]["scene"]
        rr = float(sc.get("robot_radius", 0.0))
        for ob in sc.get("obstacles", []):
            c = np.asarray(ob["centers"], dtype=float)[0]
            ax.add_patch(Circle(c[:2], ob["radius"], color=OBSTACLE, alpha=0.75,
                                label="obstacle"))
            if rr > 0:
                ax.add_patch(Circle(c[:2], ob["radius"] + rr, fill=False, ls="--", lw=1,
                                    edgecolor=OBSTACLE, label="obstacle + robot radius"))

        def final(a, r, p, ok, col=col):
            a.plot(*p, "o" if ok else "X", color=col if ok else "0.5", mec="k", mew=0.4,
                   ms=6, zorder=4)

        _rollouts(ax, recs, final=final)
        _waypoints(ax, sc, label="target")
        ok, n, pct = _success_pct(recs)
        ax.set_title(f"{method}: {ok}/{n} succeed ({pct:.0f} %)")
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.set_aspect("equal")
        ax.autoscale_view()
        from matplotlib.lines import Line2D

        extra = [Line2D([], [], color=OK, lw=1, label="success"),
                 Line2D([], [], color=FAIL, lw=1, label="failure"),
                 Line2D([], [], ls="", marker="o", color=col, mec="k", label="final (success)"),
                 Line2D([], [], ls="", marker="X", color="0.5", mec="k", label="at failure")]
        h, _ = ax.get_legend_handles_labels()
        # below the panel: inside it the legend would cover the obstacle or the paths
        ax.legend(handles=extra + h, fontsize=6.5, loc="upper center", ncol=2,
                  bbox_to_anchor=(0.5, -0.2), framealpha=0.85)
    fig.tight_layout()
    return _save(fig, path)


def crossing_figure(records, path, n_snapshots=4):
    """Fig. 1 style: snapshots in time of the robot (orange), the moving obstacle (black) with
    its δ uncertainty ellipse, the plan stored at that time and the target (blue)."""
    rec = _nominal(records)
    x, t = np.asarray(rec["x"], float), np.asarray(rec["t"], float)
    sc, delta = rec["scene"], float(rec.get("delta") or 0.5)
    rr = float(sc.get("robot_radius", 0.35))
    plans = rec.get("plans") or {}
    pk = np.asarray(plans.get("k", []), dtype=int)
    idx = np.linspace(0, len(t) - 1, n_snapshots + 2).astype(int)[1:-1]
    fig, axes = _panels(n_snapshots, w=3.4, h=3.6)
    allxy = np.concatenate([_xy(r) for r in records])
    obs = sc.get("obstacles", [])
    for ob in obs:
        allxy = np.concatenate([allxy, np.asarray(ob["centers"], float)[:, :2]])
    pad = rr + max([ob["radius"] for ob in obs], default=0.0)
    lo, hi = allxy.min(0) - pad, allxy.max(0) + pad
    for ax, i in zip(axes, idx, strict=True):
        for r in records:
            if r is not rec:
                xy = _xy(r)
                ax.plot(xy[:, 0], xy[:, 1], color=OK if r.get("success") else FAIL, lw=0.5,
                        alpha=0.3)
        ax.plot(x[: i + 1, 0], x[: i + 1, 1], color=ROBOT, lw=1.5, label="executed")
        if len(pk):
            p = max(int(np.searchsorted(pk, i, side="right")) - 1, 0)
            xs = np.asarray(plans["xs"][p], float)
            ax.plot(xs[:, 0], xs[:, 1], "--.", color=ROBOT, lw=1, ms=3, alpha=0.8, label="plan")
        ax.add_patch(Circle(x[i, :2], rr, facecolor=ROBOT, alpha=0.45, edgecolor=ROBOT,
                            label="robot"))
        for ob in obs:
            cs = np.asarray(ob["centers"], float)
            c = cs[min(i, len(cs) - 1)]
            ax.plot(cs[: i + 1, 0], cs[: i + 1, 1], ":", color=OBSTACLE, lw=1)
            ax.add_patch(Circle(c[:2], ob["radius"], color=OBSTACLE, alpha=0.8,
                                label="obstacle"))
            cov = ob.get("cov")
            if cov is not None and len(cov):
                _ellipse(ax, c, np.asarray(cov, float)[min(i, len(cov) - 1)], delta,
                         edgecolor="k", ls="--", lw=1)
        wp = np.asarray(sc.get("waypoints", []), float).reshape(-1, 3)
        if len(wp):
            ax.plot(wp[-1, 0], wp[-1, 1], "*", color=TARGET, ms=12, mec="k", mew=0.5,
                    label="target")
        ax.set_title(f"t = {t[i] - t[0]:.2f} s")
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
        ax.set_aspect("equal")
        ax.set_xlabel("x [m]")
    axes[0].set_ylabel("y [m]")
    axes[0].legend(fontsize=6.5, loc="best", framealpha=0.85)
    ok, n, _ = _success_pct(records)
    fig.suptitle(f"{rec.get('method', '')} crossing: {ok}/{n} trials succeed", fontsize=10)
    fig.tight_layout()
    return _save(fig, path)


def timing_figure(rows, path):
    """Median time per solve, stacked by phase, for each (method, N) row of ``superr bench``
    (``rows`` is the list of rows or the whole bench result with its ``"rows"``)."""
    import textwrap

    rows = list(rows["rows"] if isinstance(rows, dict) else rows)
    phases = []
    for r in rows:
        phases += [k for k in r.get("phases_ms", {}) if k not in phases]
    labels = ["\n".join(textwrap.wrap(str(r["method"]), 18))
              + (f"\nN = {r['N']}" if r.get("N") is not None else "") for r in rows]
    fig, ax = plt.subplots(figsize=(max(4.0, 1.3 * len(rows) + 2.0), 3.8))
    pos = np.arange(len(rows))
    bottom = np.zeros(len(rows))
    cmap = plt.get_cmap("tab10")
    for j, ph in enumerate(phases):
        h = np.array([float(r.get("phases_ms", {}).get(ph, 0.0)) for r in rows])
        ax.bar(pos, h, 0.6, bottom=bottom, color=cmap(j % 10), label=ph, edgecolor="k", lw=0.4)
        bottom += h
    med = np.array([float(r["median_ms"]) for r in rows])
    ax.plot(pos, med, "_", color="k", ms=28, mew=2, label="median total")
    ax.set_xticks(pos, labels, fontsize=8)
    ax.set_ylabel("time per solve [ms]")
    ax.set_title("Solve time by phase (medians)")
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.0, 1.0), markerscale=0.4)
    fig.tight_layout()
    return _save(fig, path)


def parameter_figure(records_by_method, path, method="Adaptive-SuperR-MPC", n_trials=3):
    """Online parameter estimates: ``p̂ ± 2σ`` over time against the true parameters, one
    panel per parameter (mass, CoM offset x, y, z), for ``n_trials`` records of ``method``
    spread evenly over its trials (so over the racetrack's parameter sets; records with
    ``p_est``, ``Sp_diag``, ``p_true``, ``dt``, as
    :func:`superr.experiments.closed_loop.run_trial` writes them). Returns the path, or None
    when no such record exists."""
    recs = sorted((r for r in records_by_method.get(method, [])
                   if r.get("p_est") and r.get("Sp_diag") and not r.get("nominal")),
                  key=lambda r: r.get("trial", 0))
    recs = recs[::max(1, len(recs) // n_trials)][:n_trials]
    if not recs:
        return None
    names = ["mass m [kg]", "CoM offset x [m]", "CoM offset y [m]", "CoM offset z [m]"]
    fig, axes = plt.subplots(2, 2, figsize=(9.5, 6.2), sharex=True)
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for i, rec in enumerate(recs):
        p = np.asarray(rec["p_est"], float)
        sd = np.sqrt(np.maximum(np.asarray(rec["Sp_diag"], float), 0.0))
        t = np.arange(len(p)) * float(rec.get("dt", 0.01))
        col = colours[i % len(colours)]
        for j, ax in enumerate(axes.flat):
            ax.plot(t, p[:, j], color=col, lw=1.2, label=f"trial {rec.get('trial', i)}")
            ax.fill_between(t, p[:, j] - 2 * sd[:, j], p[:, j] + 2 * sd[:, j], color=col,
                            alpha=0.18, lw=0)
            ax.axhline(rec["p_true"][j], color=col, ls="--", lw=1.0)
    for j, ax in enumerate(axes.flat):
        ax.set_ylabel(names[j])
        if j >= 2:
            ax.set_xlabel("t [s]")
    axes.flat[0].legend(fontsize=7, loc="upper right")
    fig.suptitle(f"{method}: p̂ ± 2σ (bands) and true parameters (dashed)")
    fig.tight_layout()
    return _save(fig, path)
