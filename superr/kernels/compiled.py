"""The compiled kernels' namespace (imports numba): what :func:`superr.kernels.fast` returns.

Every name here is a kernel listed in the table of ``superr/kernels/README.md`` (its NumPy
reference, its test and why it exists); ``tests/test_kernels.py`` checks the table against
this list.
"""

from __future__ import annotations

from .constraints import box_rows, command, halfspace, radial
from .costs import cost_value, euclid_quadratic, input_gradient
from .gains import compute_gains, dual_peaks
from .qp_fill import fill_stages, scatter1, scatter2, scatter_flat, scatter_rhs
from .quadrotor import quad_rk4
from .rigid import (
    so3_difference,
    so3_gauss_newton,
    so3_integrate,
    so3_interpolate,
    so3_jdifference,
    so3_shift,
)
from .sensitivity import (
    paper_covariances,
    pi_theta_covariance,
    propagate,
    propagate_covariance,
    sandwich,
)
from .solver import hinge_sum, step_size
from .tightening import constraint_back_offs
from .total import diagonal_range, first_failing
from .toy import toy_euler

__all__ = ["box_rows", "command", "compute_gains", "constraint_back_offs", "cost_value",
           "diagonal_range", "dual_peaks", "euclid_quadratic", "fill_stages", "first_failing",
           "halfspace", "hinge_sum", "input_gradient", "paper_covariances",
           "pi_theta_covariance", "propagate", "propagate_covariance", "quad_rk4", "radial",
           "sandwich", "scatter1", "scatter2", "scatter_flat", "scatter_rhs", "so3_difference",
           "so3_gauss_newton", "so3_integrate", "so3_interpolate", "so3_jdifference",
           "so3_shift", "step_size", "toy_euler"]
