"""Draw the figures of the documentation site by running the experiments (``make docs``).

Short runs of the four experiments write their figures into ``docs/figures/`` (git-ignored),
which the experiment pages embed, plus a static meshcat replay of one racetrack trial. A
figure newer than every file of ``superr/`` is kept; ``--force`` redraws all. Runs the
installed ``superr`` through this interpreter (``python -m superr.cli``).

    python docs/gen_figures.py [--force]
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
FIGURES = ROOT / "docs" / "figures"

#: figure file -> the experiment command that draws it (short runs: a few trials)
RUNS = {
    "toy_fig2.png": ["toy", "--trials", "200"],
    "racetrack.png": ["racetrack", "--trials", "2"],
    "obstacle.png": ["obstacle", "--trials", "3"],
    "crossing.png": ["crossing", "--trials", "2"],
}
REPLAY = "racetrack_replay.html"


def superr(*args: str) -> None:
    cmd = [sys.executable, "-m", "superr.cli", *args]
    print("+ superr", " ".join(args), flush=True)
    subprocess.run(cmd, check=True, cwd=ROOT, env={**os.environ, "MPLBACKEND": "Agg"})


def newest_source() -> float:
    return max(p.stat().st_mtime for p in (ROOT / "superr").rglob("*.py"))


def main(force: bool = False) -> int:
    FIGURES.mkdir(parents=True, exist_ok=True)
    stale_before = 0.0 if force else newest_source()
    for name, args in RUNS.items():
        target = FIGURES / name
        if target.is_file() and target.stat().st_mtime > stale_before and (
                name != "racetrack.png" or (FIGURES / REPLAY).is_file()):
            print(f"up to date: {target.relative_to(ROOT)}")
            continue
        with tempfile.TemporaryDirectory(prefix="superr-docs-") as out:
            superr(*args, "--quiet", "--seed", "0", "--out", out)
            shutil.copyfile(Path(out) / name, target)
            if name == "racetrack.png":
                superr("viz", out, "--trial", "0", "--method", "SuperR-MPC",
                       "--experiment", "racetrack", "--html", str(FIGURES / REPLAY))
        print(f"wrote {target.relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--force", action="store_true", help="redraw every figure")
    sys.exit(main(ap.parse_args().force))
