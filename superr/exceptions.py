"""The superr exception hierarchy: catch :class:`SuperrError` to catch them all.

Errors about user input are also :class:`ValueError` (or :class:`KeyError` for unknown
names is *not* used: an unknown name is a ``ValueError`` too), so code written against
plain Python conventions keeps working.
"""

from __future__ import annotations


class SuperrError(Exception):
    """Base class of every error raised by superr."""


class InputError(SuperrError, ValueError):
    """An argument has the wrong shape, type or value.

    The message names the argument, what was expected and what was given.
    """

    def __init__(self, argument: str, expected: str, got: str | None = None):
        self.argument = argument
        self.expected = expected
        self.got = got
        msg = f"{argument}: expected {expected}"
        if got is not None:
            msg += f", got {got}"
        super().__init__(msg)


class ShapeError(InputError):
    """An array argument has the wrong shape."""


class CovarianceError(InputError):
    """A covariance is not symmetric positive semi-definite."""


class UnknownNameError(InputError):
    """A backend, source or experiment name that superr does not know."""

    def __init__(self, argument: str, name: str, available):
        avail = ", ".join(sorted(available)) or "(none)"
        super().__init__(argument, f"one of {avail}", repr(name))
        self.name = name
        self.available = sorted(available)


class RegistryError(SuperrError):
    """Two plugins registered under the same name, or a registration is malformed."""


class MissingExtraError(SuperrError, ImportError):
    """A feature needs an optional dependency that is not installed (an extra)."""

    def __init__(self, feature: str, module: str, extra: str):
        self.feature, self.module, self.extra = feature, module, extra
        super().__init__(f"{feature} needs {module!r}, which is not installed: "
                         f"pip install 'superr[{extra}]'")


class QPError(SuperrError):
    """A QP subproblem could not be solved. Carries the backend's answer."""

    def __init__(self, message: str, status: str = "failed", problem=None, result=None):
        super().__init__(message)
        self.status = status
        self.problem = problem
        self.result = result


class InfeasibleError(QPError):
    """The chance-constrained problem has no solution at the requested risk level."""
