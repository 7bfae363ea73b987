"""Uncertainty sources: each turns an estimate's covariance into per-knot covariances.

A source receives a :class:`PropagationContext` (the linearisation of the plan, the feedback
gains, and memoised sensitivities Ψ, Π, Θ) and returns a :class:`Contribution`: its share of
Σ^x_k, Σ^u_k and, for obstacle-like sources, of the covariance of a constraint's exogenous
variables (an obstacle centre). Sources are independent, so contributions add. A source
never touches the solver.

Register a source class by name with :func:`register_source`; the registry also reads the
entry-point group ``superr.uncertainty`` on first lookup.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from ..registry import Registry
from ..sensitivity import compute_pi_theta, compute_psi

SOURCES = Registry("uncertainty source", group="superr.uncertainty")


def register_source(cls=None, *, name: str | None = None, replace: bool = False):
    """Register an :class:`UncertaintySource` subclass, as a decorator or a call.

    >>> @register_source(name="my_source")
    ... class MySource(UncertaintySource): ...
    """

    def deco(c):
        if not (isinstance(c, type) and issubclass(c, UncertaintySource)):
            from ..exceptions import RegistryError

            raise RegistryError(f"{c!r} is not an UncertaintySource subclass")
        nm = name or c.name
        if not nm:
            from ..exceptions import RegistryError

            raise RegistryError(f"{c.__name__} has no name: set `name` or pass name=")
        SOURCES.register(nm, c, origin=f"{c.__module__}.{c.__qualname__}", replace=replace)
        if not c.name:
            c.name = nm
        return c

    return deco if cls is None else deco(cls)


def get_source(name: str):
    """The source class registered as ``name`` (reads entry points on first call)."""
    return SOURCES.get(name, argument="source")


def available_sources() -> list[str]:
    return SOURCES.names()


@dataclass
class PropagationContext:
    """The linearised plan handed to each source, with memoised sensitivities.

    Attributes
    ----------
    problem : the :class:`superr.ShootingProblem`.
    xs : (N+1, nx) reference states; ``us`` (N, nu) feed-forward inputs; ``p`` (npar,).
    Fx, Fu, Fp : stacked Jacobians (N, ndx, ·). ``K`` : (N, nu, ndx) gains or None (open loop).
    """

    problem: object
    xs: np.ndarray
    us: np.ndarray
    p: np.ndarray
    Fx: np.ndarray
    Fu: np.ndarray
    Fp: np.ndarray
    K: np.ndarray | None = None
    t0: float = 0.0
    _cache: dict = field(default_factory=dict, repr=False)

    @property
    def N(self) -> int:
        return self.Fx.shape[0]

    @property
    def dt(self) -> float:
        return self.problem.model.dt

    def psi(self) -> np.ndarray:
        """Ψ_k, (N+1, ndx, ndx)."""
        if "psi" not in self._cache:
            self._cache["psi"] = compute_psi(self.Fx)
        return self._cache["psi"]

    def pi_theta(self) -> tuple[np.ndarray, np.ndarray]:
        """(Π_k (N+1, ndx, npar), Θ_k (N, nu, npar))."""
        if "pi" not in self._cache:
            self._cache["pi"] = compute_pi_theta(self.Fx, self.Fu, self.Fp, self.K)
        return self._cache["pi"]


@dataclass
class Contribution:
    """One source's share of the plan's covariances (None where it adds nothing)."""

    Sx: np.ndarray | None = None          # (N+1, ndx, ndx)
    Su: np.ndarray | None = None          # (N, nu, nu)
    Se: dict = field(default_factory=dict)  # constraint -> (N+1, ne, ne)


class UncertaintySource(ABC):
    """Base class of uncertainty sources. Subclasses set ``name`` and implement ``contribute``."""

    name: ClassVar[str] = ""

    @abstractmethod
    def contribute(self, ctx: PropagationContext) -> Contribution:
        """Return this source's covariance contributions along the plan."""

    def validate(self, problem) -> None:
        """Check the source against the problem's dimensions (raise a superr error)."""

    def update(self, estimate) -> None:
        """Take fresh covariances from an :class:`superr.Estimate` (MPC); default: keep."""

    def prepare(self, problem, t: float) -> None:
        """Called by the MPC before each solve (e.g. to move predicted obstacles)."""

    def __repr__(self):
        return f"{type(self).__name__}()"
