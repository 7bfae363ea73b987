"""``superr bench``: wall-time medians and p90 of solves, split by phase (never a test).

Trajectory optimisation (``toy``) is timed with ``time.perf_counter`` around whole solves;
MPC steps (``quadrotor``, ``obstacle``, ``diffdrive``) run in a
:class:`superr.sim.ClosedLoop`, those of ``arm`` (the Panda reach) in its own loop; all are
timed by the step's own ``timings["total"]``. The phase split comes from the solver's own
accounting (derivatives, gains, sensitivities, QP build, QP solve) plus ``other``, the rest
of each step or solve, so that the phases add up to the total (each phase's column is the
median of its per-step values).

Trajectory-optimisation rows also have ``sqp_iteration_ms``: the median time of one SQP
iteration (the solver's iterations alone, per iteration: the phases and their bookkeeping,
without the solve's set-up and the covariances it reports at the final trajectory).

Every row also has ``first_call_ms``: the wall time of the row's first call, what a user
waits for before the first answer — the first solve (``toy``), or the MPC's warm start plus
its first step (``quadrotor``, ``obstacle``: one step of the closed loop, after which the
plant starts over). In the first row of a process it includes loading the compiled kernels
of :mod:`superr.kernels` from numba's on-disk cache (or compiling them, the first time on a
machine); the result's ``kernels`` says which kernels ran.
"""

from __future__ import annotations

from .arm import bench_arm
from .common import format_rows
from .diffdrive import bench_diffdrive
from .qp import bench_qp
from .quadrotor import bench_obstacle, bench_quadrotor
from .toy import bench_toy

#: ``superr bench TARGET``: each target's function (keyword arguments ``repeats``, ``qp``)
TARGETS = {"toy": bench_toy, "quadrotor": bench_quadrotor, "obstacle": bench_obstacle,
           "qp": bench_qp, "diffdrive": bench_diffdrive, "arm": bench_arm}

__all__ = ["TARGETS", "bench_arm", "bench_diffdrive", "bench_obstacle", "bench_qp",
           "bench_quadrotor", "bench_toy", "format_rows"]
