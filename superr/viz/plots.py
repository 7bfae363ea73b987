"""Matplotlib figures of the paper's experiments, rendered headless (Agg).

Colours follow the paper: nominal plans purple (D), pink (PS), orange (SuperR); rollouts
green (success) and red (failure).
"""

from __future__ import annotations

import os

import matplotlib

matplotlib.use("Agg", force=False)
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.patches import Circle  # noqa: E402

NOMINAL = {"D": "#7b2cbf", "PS": "#e05780", "SuperR": "#f77f00"}
OK, FAIL = "#2a9d4a", "#d62828"


def _family(method: str) -> str:
    return "SuperR" if method.startswith("SuperR") else ("PS" if method.startswith("PS") else "D")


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
    for ax, (method, plan, stats) in zip(axes[:, 0], panels):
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
