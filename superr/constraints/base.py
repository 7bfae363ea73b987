"""Constraints ``g(x_k, u_k, e_k) ≤ 0`` evaluated for a whole horizon at once.

A constraint has ``nrows`` rows per knot and may depend on the state (through the tangent
Jacobian ``Gx``), the input (``Gu``, then it only applies at knots 0..N-1) and on ``ne``
*exogenous* uncertain variables ``e`` (an obstacle centre, ``Ge``), whose covariance an
uncertainty source supplies. Chance tightening (eq. 25, 27) subtracts the back-off

.. math::  \\beta = \\mathrm{erf}^{-1}(1 - 2\\delta) \\sqrt{2\\,(G_x \\Sigma^x G_x^T
           + G_u \\Sigma^u G_u^T + G_e \\Sigma^e G_e^T)}

from every row, with this constraint's ``delta`` (or the solve's default).
Position-type constraints read a position from state indices ``position`` and assume the
same indices in the tangent space (true for every model shipped: position comes first).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np

from ..exceptions import InputError
from ..types import check_delta


@dataclass
class ConstraintValues:
    """Stacked values at ``K`` knots: ``g`` (K, m), ``Gx`` (K, m, ndx), ``Gu`` (K, m, nu) or
    None, ``Ge`` (K, m, ne) or None."""

    g: np.ndarray
    Gx: np.ndarray
    Gu: np.ndarray | None = None
    Ge: np.ndarray | None = None


class ConstraintAbstract(ABC):
    """Base class of constraints.

    Parameters
    ----------
    nrows : rows per knot.
    uses_input : whether ``g`` depends on ``u`` (input constraints use Σ^u).
    knots : knot indices where it applies; default: 1..N for state constraints (x_0 is given)
        and 0..N-1 for input constraints.
    delta : risk level of this constraint in (0, 0.5]; None takes the solve's ``delta``.
    name : label used in reports.
    """

    ne: int = 0

    def __init__(self, nrows: int, *, uses_input: bool = False, knots=None, delta=None,
                 name: str | None = None):
        self.nrows = int(nrows)
        self.uses_input = bool(uses_input)
        self._knots = None if knots is None else np.unique(np.asarray(knots, dtype=int))
        self.delta = None if delta is None else check_delta("delta", delta)
        self.name = name or type(self).__name__

    def knots(self, N: int) -> np.ndarray:
        """Knots where the constraint applies for a horizon ``N``."""
        if self._knots is None:
            return np.arange(0, N) if self.uses_input else np.arange(1, N + 1)
        k = self._knots
        last = N - 1 if self.uses_input else N
        if k.size and (k.min() < 0 or k.max() > last):
            raise InputError(f"{self.name}.knots", f"indices in [0, {last}]", str(k.tolist()))
        return k

    def bind(self, model) -> None:
        """Check the constraint against the model's dimensions (called by the problem)."""

    def x_support(self, ndx: int) -> np.ndarray:
        """Tangent coordinates ``Gx`` can be non-zero on (the QP's sparsity pattern)."""
        idx = getattr(self, "indices", None)
        return np.arange(ndx) if idx is None else np.asarray(idx, dtype=int)

    def set_time(self, t0: float, dt: float) -> None:
        """Moving constraints: the horizon starts at time ``t0`` [s] with step ``dt``."""

    @abstractmethod
    def evaluate(self, xs: np.ndarray, us: np.ndarray | None, ks: np.ndarray, ndx: int,
                 nu: int) -> ConstraintValues:
        """``g`` and its Jacobians at states ``xs`` (K, nx), inputs ``us`` (K, nu) or None, knots ``ks``."""

    def __repr__(self):
        return f"{self.name}(rows={self.nrows})"


def check_position_indices(name: str, position, model) -> np.ndarray:
    idx = np.asarray(position, dtype=int)
    if idx.ndim != 1 or idx.size == 0:
        raise InputError(name, "a non-empty list of state indices", repr(position))
    if idx.max() >= model.ndx or idx.min() < 0:
        raise InputError(name, f"indices below ndx={model.ndx}", str(idx.tolist()))
    return idx
