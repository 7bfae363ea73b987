"""State manifolds: ``integrate`` (x ⊕ dx), ``difference`` (x1 ⊖ x0) and their Jacobians.

Covariances and sensitivities live in the tangent space of dimension ``ndx``; a state vector
has ``nx`` entries (``nx > ndx`` for quaternions). :class:`StateVector` is Euclidean space;
robots with rotations subclass :class:`StateAbstract` (see ``quadrotor.py``).
"""

from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np


class StateAbstract(ABC):
    """A state manifold with ``nx`` coordinates and an ``ndx``-dimensional tangent space."""

    def __init__(self, nx: int, ndx: int):
        self.nx = int(nx)
        self.ndx = int(ndx)

    @abstractmethod
    def integrate(self, x: np.ndarray, dx: np.ndarray) -> np.ndarray:
        """Return ``x ⊕ dx``."""

    @abstractmethod
    def difference(self, x0: np.ndarray, x1: np.ndarray) -> np.ndarray:
        """Return ``x1 ⊖ x0``, the tangent vector at ``x0`` that reaches ``x1``."""

    @abstractmethod
    def Jintegrate(self, x: np.ndarray, dx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Jacobians ``(∂(x⊕dx)/∂x, ∂(x⊕dx)/∂dx)``, both ``ndx x ndx``."""

    @abstractmethod
    def Jdifference(self, x0: np.ndarray, x1: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Jacobians ``(∂(x1⊖x0)/∂x0, ∂(x1⊖x0)/∂x1)``, both ``ndx x ndx``."""

    def zero(self) -> np.ndarray:
        """The origin of the manifold (identity rotation etc.)."""
        return np.zeros(self.nx)

    def integrate_batch(self, xs: np.ndarray, dxs: np.ndarray) -> np.ndarray:
        """``integrate`` row by row; subclasses may vectorise."""
        return np.stack([self.integrate(x, d) for x, d in zip(xs, dxs, strict=False)])

    def difference_batch(self, x0s: np.ndarray, x1s: np.ndarray) -> np.ndarray:
        """``difference`` row by row; subclasses may vectorise."""
        return np.stack([self.difference(a, b) for a, b in zip(x0s, x1s, strict=False)])

    def interpolate_batch(self, xs: np.ndarray, j: np.ndarray, j1: np.ndarray,
                          a: np.ndarray) -> np.ndarray:
        """``x_j ⊕ a (x_{j1} ⊖ x_j)`` row-wise: points a fraction ``a`` (K, 1) along the
        geodesics between the states ``xs[j]`` and ``xs[j1]`` (knot indices (K,); the
        MPC's shift). Subclasses may fuse it (the reference is this composition)."""
        e = xs[j]
        return self.integrate_batch(e, a * self.difference_batch(e, xs[j1]))

    def Jintegrate_batch(self, xs: np.ndarray, dxs: np.ndarray):
        """``Jintegrate`` row by row, stacked (n, ndx, ndx) each (what the integrators'
        batch derivatives chain through); subclasses may vectorise."""
        J = [self.Jintegrate(x, d) for x, d in zip(xs, dxs, strict=False)]
        return np.stack([j[0] for j in J]), np.stack([j[1] for j in J])

    def Jdifference_batch(self, x0s: np.ndarray, x1s: np.ndarray):
        """``Jdifference`` row by row, stacked (n, ndx, ndx) each; subclasses may vectorise."""
        J = [self.Jdifference(a, b) for a, b in zip(x0s, x1s, strict=False)]
        return np.stack([j[0] for j in J]), np.stack([j[1] for j in J])

    def sample(self, x: np.ndarray, cov: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Draw ``x ⊕ e`` with ``e ~ N(0, cov)`` in the tangent space."""
        e = rng.multivariate_normal(np.zeros(self.ndx), cov, method="cholesky")
        return self.integrate(x, e)


class StateVector(StateAbstract):
    """Euclidean state space R^n: ⊕ is +, ⊖ is −, all Jacobians are ±I."""

    def __init__(self, n: int):
        super().__init__(n, n)
        self._eye = np.eye(n)

    def integrate(self, x, dx):
        """``x ⊕ dx`` (Euclidean: ``x + dx``)."""
        return x + dx

    def difference(self, x0, x1):
        """``x1 ⊖ x0`` (Euclidean: ``x1 - x0``)."""
        return x1 - x0

    def Jintegrate(self, x, dx):
        """Jacobians ``(I, I)`` of ``x + dx``, fresh ``n x n`` copies."""
        return self._eye.copy(), self._eye.copy()

    def Jdifference(self, x0, x1):
        """Jacobians ``(-I, I)`` of ``x1 - x0``, ``n x n``."""
        return -self._eye, self._eye.copy()

    def integrate_batch(self, xs, dxs):
        """``xs + dxs`` (broadcasting), e.g. (n, nx) rows."""
        return xs + dxs

    def Jintegrate_batch(self, xs, dxs):
        """``(I, I)`` broadcast to (len(xs), n, n) each (read-only views)."""
        shape = (len(xs),) + self._eye.shape
        return np.broadcast_to(self._eye, shape), np.broadcast_to(self._eye, shape)

    def Jdifference_batch(self, x0s, x1s):
        """``(-I, I)`` broadcast to (len(x0s), n, n) each (read-only views)."""
        n = len(x0s)
        return np.broadcast_to(-self._eye, (n,) + self._eye.shape), \
            np.broadcast_to(self._eye, (n,) + self._eye.shape)

    def difference_batch(self, x0s, x1s):
        """``x1s - x0s`` (broadcasting), e.g. (n, nx) rows."""
        return x1s - x0s
