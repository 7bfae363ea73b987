"""superr: sensitivity-aware, chance-constrained trajectory optimisation and MPC (SupeR-MPC).

>>> import superr
>>> from superr.actions import LinearToyModel
"""

from .checks import DerivativeCheckError, DerivativeReport, check_derivatives
from .estimate import Estimate
from .exceptions import (
    CovarianceError,
    InfeasibleError,
    InputError,
    MissingExtraError,
    QPError,
    RegistryError,
    ShapeError,
    SuperrError,
    UnknownNameError,
)
from .kernels import get_kernels, set_kernels, use_kernels

try:  # the installed distribution's version (pyproject.toml): one source of truth
    from importlib.metadata import version as _dist_version

    __version__ = _dist_version("superr")
except ImportError:  # PackageNotFoundError: a source tree that was never installed
    __version__ = "0+unknown"

__all__ = [
    "CovarianceError",
    "DerivativeCheckError",
    "DerivativeReport",
    "Estimate",
    "InfeasibleError",
    "InputError",
    "MissingExtraError",
    "MPC",
    "Plan",
    "QPError",
    "RegistryError",
    "RiskBudget",
    "ShapeError",
    "ShootingProblem",
    "Solver",
    "SuperrError",
    "UnknownNameError",
    "check_derivatives",
    "get_kernels",
    "set_kernels",
    "use_kernels",
]


def __getattr__(name):
    if name == "ShootingProblem":
        from .problem import ShootingProblem

        return ShootingProblem
    if name in ("Solver", "Plan"):
        from . import solver

        return getattr(solver, name)
    if name == "RiskBudget":
        from .risk import RiskBudget

        return RiskBudget
    if name == "MPC":
        from .mpc import MPC

        return MPC
    raise AttributeError(f"module 'superr' has no attribute {name!r}")
