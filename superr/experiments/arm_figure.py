"""The arm's figure in the style of the paper's Fig. 4: per method, the hand's paths of the
recorded trials seen from above (successes green, failures red with an ✕ where they stopped),
the obstacle and its keep-out circle for the payload's sphere, start and goal; below, the
same paths from the side (the obstacle drawn at the hand's height above the payload; both
views are projections, the keep-out is tested in 3-D).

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
    n = max(len(by), 1)
    fig, axes = plt.subplots(2, n, figsize=(3.6 * n, 5.4), squeeze=False)
    c = np.asarray(s["obstacle"], float)
    for col, (method, rs) in enumerate(by.items()):
        for row, (k, lab) in enumerate(((0, "x [m] (top view)"), (2, "hand z [m] (side)"))):
            ax = axes[row, col]
            cz = c[k] + (0.1034 if k == 2 else 0.0)  # side: the hand above the payload
            ax.add_patch(Circle((c[1], cz), s["radius"], color="tab:orange", alpha=0.7,
                                label="obstacle"))
            ax.add_patch(Circle((c[1], cz), s["radius"] + s["r_payload"], fill=False,
                                ls="--", edgecolor="tab:orange", label="+ payload sphere"))
            for r in rs:
                P = np.asarray(r["hand_path"], float)
                ax.plot(P[:, 1], P[:, k], color="tab:green" if r["success"] else "tab:red",
                        lw=0.7, alpha=0.6)
                if not r["success"]:
                    ax.plot(P[-1, 1], P[-1, k], "x", color="k", ms=5)
            for name, p in (("start", s["start"]), ("goal", s["goal"])):
                ax.plot(p[1], p[k], "s", color="k", ms=4)
                ax.annotate(name, (p[1], p[k]), textcoords="offset points", xytext=(3, 4),
                            fontsize=7)
            ok = sum(bool(r["success"]) for r in rs)
            if row == 0:
                ax.set_title(f"{method}: {ok}/{len(rs)}", fontsize=9)
                ax.legend(fontsize=6, loc="upper left")
            ax.set_xlabel("y [m]")
            ax.set_ylabel(lab)
            ax.set_aspect("equal")
            ax.set_xlim(-0.35, 0.35)
            ax.set_ylim(c[k] - 0.15 + (0.1034 if k == 2 else 0), c[k] + 0.2
                        + (0.1034 if k == 2 else 0))
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return path


if __name__ == "__main__":  # pragma: no cover - a figure from the command line
    print(arm_figure(sys.argv[1], sys.argv[2]))
