"""Uncertainty sources: each turns an estimate's covariance into per-knot covariances.

A source receives a :class:`PropagationContext` (the linearisation of the plan, the feedback
gains, and memoised sensitivities Ψ, Π, Θ) and returns a :class:`Contribution`: its share of
Σ^x_k, Σ^u_k and, for obstacle-like sources, of the covariance of a constraint's exogenous
variables (an obstacle centre). Sources are independent, so contributions add. A source
never touches the solver.

A source object is a *description* (the covariance a user gave, a tracker to ask): solves
never change it. Binding a source to a problem is an explicit step,
:meth:`UncertaintySource.create_data`, which checks its dimensions and returns the
:class:`SourceData` that one solve (or one MPC) owns: the covariance an estimate handed in,
predicted obstacle covariances, caches. Every hook takes that data:
``update(data, estimate)``, ``prepare(data, t)``, ``contribute(ctx, data)``.

Register a source class by name with :func:`register_source`; the registry also reads the
entry-point group ``superr.uncertainty`` on first lookup, where an entry point that is not a
concrete :class:`UncertaintySource` subclass (or fails to import) warns once and is skipped.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from ..registry import Registry
from ..sensitivity import (
    compute_pi_theta,
    compute_psi,
    pi_theta_covariance,
    propagate_covariance,
    sandwich,
)


def _not_a_source(obj) -> str | None:
    """Why an entry point's object cannot be a source (None if it can): the registry's check."""
    import inspect

    if not isinstance(obj, type):
        what = getattr(obj, "__qualname__", None) or f"{obj!r:.60}"
        return (f"it is {type(obj).__name__} {what}, not a class (point the entry point at an "
                "UncertaintySource subclass)")
    if not issubclass(obj, UncertaintySource):
        return f"class {obj.__qualname__} is not an UncertaintySource subclass"
    if inspect.isabstract(obj):
        missing = ", ".join(sorted(obj.__abstractmethods__))
        return f"class {obj.__qualname__} is abstract (it does not implement {missing})"
    return None


SOURCES = Registry("uncertainty source", group="superr.uncertainty", check=_not_a_source)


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
    """Names of the registered sources, sorted (reads entry points on first call)."""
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
        """Horizon length: the number of steps of the plan."""
        return self.Fx.shape[0]

    @property
    def dt(self) -> float:
        """The model's time step [s]."""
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

    def psi_covariance(self, S0: np.ndarray) -> np.ndarray:
        """``Ψ_k S0 Ψ_kᵀ`` (N+1, ndx, ndx), eq. 21: a sandwich of the memoised Ψ if a source
        made it, else the recursion ``Σ_{k+1} = F_x Σ_k F_xᵀ`` (the same to rounding,
        without forming Ψ)."""
        if "psi" in self._cache:
            return sandwich(self._cache["psi"], S0)
        return propagate_covariance(self.Fx, S0)

    def pi_theta_covariance(self, Sp: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(Π_k Σ^p Π_kᵀ, Θ_k Σ^p Θ_kᵀ)``, eq. 21-22; Π, Θ are memoised on the way (one
        compiled call with them when the kernels are active)."""
        if "pi" in self._cache:
            Pi, Theta = self._cache["pi"]
            return sandwich(Pi, Sp), sandwich(Theta, Sp)
        Pi, Theta, Sx, Su = pi_theta_covariance(self.Fx, self.Fu, self.Fp, self.K, Sp)
        self._cache["pi"] = (Pi, Theta)
        return Sx, Su


class SourceData:
    """What one binding of a source to a problem holds (attributes set by the source).

    Attributes
    ----------
    source : the description it belongs to.
    problem : the :class:`superr.ShootingProblem` it was bound to.
    """

    def __init__(self, source: UncertaintySource, problem):
        self.source = source
        self.problem = problem

    def __repr__(self):
        keys = [k for k in vars(self) if k not in ("source", "problem")]
        return f"SourceData({type(self.source).__name__}, {keys})"


@dataclass
class Contribution:
    """One source's share of the plan's covariances (None where it adds nothing)."""

    Sx: np.ndarray | None = None          # (N+1, ndx, ndx)
    Su: np.ndarray | None = None          # (N, nu, nu)
    Se: dict = field(default_factory=dict)  # constraint -> (N+1, ne, ne)


@dataclass
class Factor:
    """A source's error as one linear map of one random vector ``ξ ~ N(0, I_r)`` over the
    whole horizon: ``δx_k = Lx[k] ξ``, ``δu_k = Lu[k] ξ``, ``δc_k = Le[c][k] ξ`` (so
    ``L Lᵀ`` is the source's own :class:`Contribution`, and ``Lx[k] Lx[l]ᵀ`` the covariance
    of its errors at knots k and l): what :meth:`UncertaintySource.knot_factor` returns
    for joint risk bounds (:mod:`superr.risk.structure`)."""

    Lx: np.ndarray | None = None            # (N+1, ndx, r)
    Lu: np.ndarray | None = None            # (N, nu, r)
    Le: dict = field(default_factory=dict)  # constraint -> (N+1, ne, r)


def covariance_root(S) -> np.ndarray:
    """``R`` (n, r) with ``R Rᵀ = S`` for a PSD ``S`` (its positive eigen-directions)."""
    S = np.atleast_2d(np.asarray(S, dtype=float))
    lam, U = np.linalg.eigh(0.5 * (S + S.T))
    keep = lam > 1e-14 * max(float(lam.max(initial=0.0)), 1e-300)
    return U[:, keep] * np.sqrt(lam[keep])


class BatchKernel(ABC):
    """Several bound sources' contributions in one call (a compiled kernel, say): what a
    source offers through :meth:`UncertaintySource.batch_kernel`.

    :func:`superr.uncertainty.total.total` groups the bound sources by the kernel they
    offer and calls :meth:`contribute_batch` once per group."""

    @abstractmethod
    def contribute_batch(self, ctx: PropagationContext, members: list, whole: bool):
        """The contributions of ``members`` (the :class:`~superr.uncertainty.total.BoundSource`
        es that offered this kernel, in bound order) at ``ctx``.

        Returns None (then every member's own ``contribute`` runs) or ``(contributions,
        totals)``: one :class:`Contribution` per member, each what its ``contribute`` gives,
        or None for a member left to its own ``contribute``; ``totals`` is None, or, when
        ``whole`` (the members are every bound source) and the kernel computed them all,
        ``(Σ^x, Σ^u, ok)``: the sums ``total`` would form (state terms added in bound
        order; a term alone is its own sum) and whether every term is finite with a
        non-negative diagonal."""


class UncertaintySource(ABC):
    """Base class of uncertainty sources. Subclasses set ``name`` and implement ``contribute``.

    A subclass that needs per-problem values (a covariance sized for the model) computes them
    in :meth:`create_data` and reads them from ``data`` in :meth:`contribute`; it never
    stores them on ``self``.
    """

    name: ClassVar[str] = ""

    @abstractmethod
    def contribute(self, ctx: PropagationContext, data: SourceData) -> Contribution:
        """Return this source's covariance contributions along the plan."""

    def create_data(self, problem) -> SourceData:
        """Check the source against ``problem`` (raise a superr error naming the argument)
        and return its data for one solve or one MPC."""
        return SourceData(self, problem)

    def update(self, data: SourceData, estimate) -> None:  # noqa: B027 (optional hook, no-op)
        """Take fresh covariances from an :class:`superr.Estimate` (MPC, once per step).

        Check first, then store into ``data``: a rejected estimate must leave ``data`` as it
        was. Default: keep what ``data`` has."""

    def prepare(self, data: SourceData, t: float) -> None:  # noqa: B027 (optional hook, no-op)
        """Called before each solve of the horizon starting at ``t`` [s] (e.g. to set
        predicted obstacle centres for that solve through ``data.problem``)."""

    def knot_factor(self, ctx: PropagationContext, data: SourceData) -> Factor | None:
        """This source's error across knots as a :class:`Factor` at ``ctx``, or None
        (default): its cross-knot structure is not known, and joint risk bounds take the
        least favourable correlation for the rows it affects. A subclass that overrides
        :meth:`contribute` must not inherit its parent's factor."""
        return None

    def batch_kernel(self) -> BatchKernel | None:
        """The batched kernel that computes this source together with others (one object
        shared by the sources it serves), or None (default): its own :meth:`contribute`.
        Asked once, when the source is bound to a problem.

        A kernel must give what :meth:`contribute` gives, to the bit; a subclass that
        overrides :meth:`contribute` must not offer its parent's kernel."""
        return None

    def __repr__(self):
        return f"{type(self).__name__}()"
