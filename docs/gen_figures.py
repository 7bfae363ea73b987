"""Draw the figures of the documentation site by running the experiments (``make docs``).

Short runs of the four experiments write their figures into ``docs/figures/`` (git-ignored),
which the experiment pages embed, plus a static meshcat replay of one racetrack trial; a
short arm campaign (2 payloads, 1 seed) draws the arm's paths figure and the meshcat replay
of its SuperR-MPC trial (the Panda's meshes, payload, obstacle, δ-ellipsoids). A
figure newer than every file of ``superr/`` is kept; ``--force`` redraws all. Runs the
installed ``superr`` through this interpreter (``python -m superr.cli``).

    python docs/gen_figures.py [--force]
"""

from __future__ import annotations

import argparse
import os
import shutil
import signal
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
ARM, ARM_REPLAY, ARM_SHOT = "arm.png", "arm_replay.html", "arm_replay.png"
CHROMIUM = "/usr/bin/chromium"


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
    arm_figures(stale_before)
    return 0


def arm_figures(stale_before: float) -> None:
    """``arm.png`` (python -m superr.experiments.arm_figure) and ``arm_replay.html`` (superr
    viz) from a short recorded ``superr arm`` run, unless both are newer than ``superr/``."""
    fig, page, shot = FIGURES / ARM, FIGURES / ARM_REPLAY, FIGURES / ARM_SHOT
    if all(p.is_file() and p.stat().st_mtime > stale_before for p in (fig, page, shot)):
        print(f"up to date: {fig.relative_to(ROOT)}, {page.relative_to(ROOT)}")
        return
    with tempfile.TemporaryDirectory(prefix="superr-docs-") as out:
        superr("arm", "--payloads", "2", "--seeds", "1", "--record", "--quiet", "--seed", "0",
               "--out", out)
        jsonl = next(Path(out).glob("arm_0_2x1_*.jsonl"))
        cmd = [sys.executable, "-m", "superr.experiments.arm_figure", str(jsonl), str(fig)]
        print("+ python -m superr.experiments.arm_figure", jsonl.name, fig.name, flush=True)
        subprocess.run(cmd, check=True, cwd=ROOT, env={**os.environ, "MPLBACKEND": "Agg"})
        superr("viz", out, "--trial", "0", "--method", "SuperR-MPC", "--experiment", "arm",
               "--html", str(page))
    screenshot(page, shot)
    print(f"wrote {fig.relative_to(ROOT)}, {page.relative_to(ROOT)}, {shot.relative_to(ROOT)}")


def placeholder(png: Path, why: str) -> None:
    """A one-line image saying why there is no screenshot (the page links the replay anyway)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    f = plt.figure(figsize=(8, 1))
    f.text(0.5, 0.5, f"(no screenshot: {why}; open the replay page)", ha="center", va="center")
    f.savefig(png)
    plt.close(f)


def screenshot(page: Path, png: Path, tries: int = 3, timeout: float = 90.0) -> None:
    """A headless-Chromium screenshot of the replay ``page`` (the replay's last frame; about
    5 s). Headless Chromium now and then hangs on a WebGL page: a run past ``timeout`` is
    killed and tried again, and after ``tries`` a placeholder image says so, so that a
    browser's hang does not fail the documentation build. Without Chromium, a placeholder."""
    if not os.access(CHROMIUM, os.X_OK):
        placeholder(png, f"{CHROMIUM} missing")
        return
    for attempt in range(1, tries + 1):
        with tempfile.TemporaryDirectory(prefix="superr-chromium-",
                                         ignore_cleanup_errors=True) as prof:
            cmd = [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--use-gl=angle",
                   "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
                   "--disable-background-networking", "--disable-component-update",
                   "--disable-sync", "--no-first-run", "--host-resolver-rules=MAP * ~NOTFOUND",
                   f"--user-data-dir={prof}", "--window-size=800,600",
                   "--virtual-time-budget=10000", f"--screenshot={png}", f"file://{page}"]
            # its own process group: a hung browser is killed with every child it started
            proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                    start_new_session=True)
            try:
                code = proc.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()
                code = None
            if code == 0:
                return
            what = "timed out" if code is None else f"exit {code}"
            print(f"chromium screenshot of {page.name}: {what} (try {attempt}/{tries})",
                  flush=True)
    placeholder(png, f"headless Chromium failed {tries} times")


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--force", action="store_true", help="redraw every figure")
    sys.exit(main(ap.parse_args().force))
