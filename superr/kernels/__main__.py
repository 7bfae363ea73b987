"""``python -m superr.kernels``: compile superr's kernels now, once for this machine.

Runs the paths that compile them — a toy D-TO and SuperR-TO solve (the README's snippet), an
MPC step of the toy, a few quadrotor SuperR-MPC steps between the racetrack's walls and past
the obstacle experiment's cylinder — printing one line per stage with its time. Later
processes load the machine code from the cache (:func:`superr.kernels._jit.cache_root`) in
about a second. ``make install`` runs it; with the cache already warm it takes a few seconds.
At its end it writes the cache's ready marker: processes with the default kernels start
compiled once it is there (before, they run the NumPy reference while one background run of
this command compiles: :mod:`superr.kernels._background`).
"""

from __future__ import annotations

import os
import sys
import time

import numpy as np


def _toy():
    from ..experiments import toy

    problem, solver, sources, x0 = toy.build()
    det = solver.solve(x0)
    solver.solve(x0, sources=sources, delta=0.1, xs=det.xs, us=det.us)


def _toy_mpc():
    import superr
    from superr.uncertainty import Parameters, StateEstimate

    from ..experiments import toy

    problem = toy.build()[0]
    mpc = superr.MPC(problem, [StateEstimate(2e-5), Parameters(2e-3)], delta=0.02,
                     control_dt=0.01)
    mpc.reset(np.array([0.0, 0.1]))
    for _ in range(2):
        mpc.step(superr.Estimate(x=np.array([0.0, 0.1]), Sx=2e-5 * np.eye(2)))


def _quadrotor(obstacle: bool):
    from ..bench.quadrotor import nominal_loop
    from ..constraints import CylinderWall
    from ..experiments import obstacle as ob
    from ..experiments import racetrack as rt
    from ..experiments.closed_loop import build_mpc, hover_state
    from ..uncertainty import ObstacleEstimate

    if obstacle:
        s = ob.SETTINGS
        wall = CylinderWall(s["obstacle"][:2], s["radius"], robot_radius=s["robot_radius"])
        mpc = build_mpc("SuperR-MPC", [wall], N=s["N"], dt=s["dt"], control_dt=s["control_dt"],
                        delta=s["delta"], Sp=s["Sp"] * np.eye(4), hardware=True,
                        extra_sources=[ObstacleEstimate(wall, covs=s["obstacle_meas_cov"])])
        start, ref = s["start"], ob.make_reference(s["N"], s["dt"])
        control_dt = s["control_dt"]
    else:
        mpc = build_mpc("SuperR-MPC", rt.walls(), N=20, dt=0.025, control_dt=0.01, delta=0.02,
                        Sp=5e-4 * np.eye(4))
        start, ref, control_dt = [0, 0, 1], rt.make_reference(20, 0.025), 0.01
    nominal_loop(mpc, hover_state(start), ref, control_dt).run(3)


STAGES = (("the toy's solves (the README's snippet)", _toy),
          ("an MPC step of the toy", _toy_mpc),
          ("quadrotor SuperR-MPC steps, racetrack walls", lambda: _quadrotor(False)),
          ("quadrotor SuperR-MPC steps, obstacle", lambda: _quadrotor(True)))


def warm(out=sys.stderr) -> float:
    """Compile (or load) every kernel of :data:`STAGES`, one progress line per stage on
    ``out``, then mark the cache ready (:func:`superr.kernels._background.mark`: later
    processes with the default kernels start compiled); returns the total wall time [s].
    A background compile that runs is waited for first."""
    from . import _background, _notice, numba_available, set_kernels
    from ._jit import cache_root

    if os.environ.get("SUPERR_KERNELS", "").strip().lower() == "numpy" or \
            not numba_available():
        print("superr: the NumPy kernels are active (SUPERR_KERNELS or no numba): nothing to "
              "compile", file=out)
        return 0.0
    set_kernels("numba")
    _notice.mute()
    print(f"superr: compiling its kernels once for this machine into {cache_root()} "
          f"(a few minutes the first time, seconds after)", file=out, flush=True)
    t0 = time.perf_counter()
    try:
        for i, (what, fn) in enumerate(STAGES, 1):
            t = time.perf_counter()
            fn()
            print(f"  [{i}/{len(STAGES)}] {what}: {time.perf_counter() - t:.1f} s", file=out,
                  flush=True)
    except BaseException:
        _background.mark(ok=False)
        raise
    _background.mark(ok=True)
    total = time.perf_counter() - t0
    print(f"superr: kernels ready ({total:.0f} s)", file=out, flush=True)
    return total


def main(argv=None) -> None:
    """``python -m superr.kernels [--background]``: :func:`warm`; ``--background`` (the
    tiered start's detached compile) lowers this process's priority first and stamps the
    log."""
    argv = sys.argv[1:] if argv is None else argv
    if "--background" in argv:
        from ._background import NICE

        os.nice(NICE)
        print(f"--- {time.strftime('%Y-%m-%d %H:%M:%S')} pid {os.getpid()}: background "
              "compile", file=sys.stderr, flush=True)
    warm()


if __name__ == "__main__":
    main()
