"""The compiled kernels' namespace (imports numba): what :func:`superr.kernels.fast` returns."""

from __future__ import annotations

from .constraints import box_rows, command, dual_peaks, halfspace, radial
from .linalg import (
    back_off,
    cost_value,
    diagonal_range,
    euclid_quadratic,
    fill_stages,
    first_failing,
    gamma,
    hinge_sum,
    input_gradient,
    lyapunov,
    paper_sources,
    pi_theta_covariance,
    riccati,
    row_variance_add,
    sandwich,
    scatter1,
    scatter2,
    scatter_flat,
    scatter_rhs,
    step_size,
    toy_euler,
)
from .quadrotor import (
    quad_rk4,
    so3_difference,
    so3_gauss_newton,
    so3_integrate,
    so3_interpolate,
    so3_jdifference,
    so3_shift,
)

__all__ = ["back_off", "box_rows", "command", "cost_value", "diagonal_range", "dual_peaks",
           "euclid_quadratic", "fill_stages", "first_failing", "gamma", "halfspace", "hinge_sum",
           "input_gradient", "lyapunov", "paper_sources", "pi_theta_covariance", "quad_rk4",
           "radial", "riccati", "row_variance_add", "sandwich", "scatter1", "scatter2",
           "scatter_flat", "scatter_rhs", "so3_difference", "so3_gauss_newton", "so3_integrate",
           "so3_interpolate", "so3_jdifference", "so3_shift", "step_size", "toy_euler"]
