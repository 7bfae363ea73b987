"""The arm's figure in the style of the paper's Fig. 4: per method, the hand's paths of the
recorded trials seen from above (successes green, failures red with an ✕ where they stopped),
the obstacle and its keep-out circle for the payload's sphere, start and goal.

Drawn from a campaign's JSON lines (``superr arm`` keeps ``hand_path`` in every trial's
result), e.g. ``python -m superr.experiments.arm_figure results/arm_0_10x10_auto.jsonl
arm.png``.
"""

from __future__ import annotations

import sys

import numpy as np

from .arm import SETTINGS
from .files import load_results


def arm_figure(results_path, path, settings=SETTINGS):
    """Write the figure of the campaign in ``results_path`` to ``path``; returns ``path``."""
    from ..optional import require

    matplotlib = require("matplotlib", "superr's figures")
    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt
    from matplotlib.patches import Circle

    by: dict = {}
    for rec in load_results(results_path):
        res = rec["result"]
        if "hand_path" in res:
            by.setdefault(rec["spec"]["method"], []).append(res)
    s = settings
    fig, axes = plt.subplots(1, max(len(by), 1), figsize=(3.6 * max(len(by), 1), 3.8),
                             squeeze=False)
    for ax, (method, rs) in zip(axes[0], by.items(), strict=False):
        c = np.asarray(s["obstacle"], float)
        ax.add_patch(Circle(c[:2], s["radius"], color="tab:orange", alpha=0.7,
                            label="obstacle"))
        ax.add_patch(Circle(c[:2], s["radius"] + s["r_payload"], fill=False, ls="--",
                            edgecolor="tab:orange", label="+ payload sphere"))
        for r in rs:
            P = np.asarray(r["hand_path"], float)
            ax.plot(P[:, 1], P[:, 0], color="tab:green" if r["success"] else "tab:red",
                    lw=0.7, alpha=0.6)
            if not r["success"]:
                ax.plot(P[-1, 1], P[-1, 0], "x", color="k", ms=5)
        for name, p in (("start", s["start"]), ("goal", s["goal"])):
            ax.plot(p[1], p[0], "s", color="k", ms=4)
            ax.annotate(name, (p[1], p[0]), textcoords="offset points", xytext=(3, 4),
                        fontsize=7)
        ok = sum(bool(r["success"]) for r in rs)
        ax.set_title(f"{method}: {ok}/{len(rs)}", fontsize=9)
        ax.set_xlabel("y [m]")
        ax.set_ylabel("x [m]")
        ax.set_aspect("equal")
        ax.set_ylim(c[0] - 0.25, c[0] + 0.15)
        ax.legend(fontsize=6, loc="lower left")
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return path


if __name__ == "__main__":  # pragma: no cover - a figure from the command line
    print(arm_figure(sys.argv[1], sys.argv[2]))
