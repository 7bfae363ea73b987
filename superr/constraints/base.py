"""Constraints ``g(x_k, u_k, e_k) ≤ 0`` evaluated for a whole horizon at once.

A constraint has ``nrows`` rows per knot and may depend on the state (through the tangent
Jacobian ``Gx``), the input (``Gu``, then it only applies at knots 0..N-1) and on ``ne``
*exogenous* uncertain variables ``e`` (an obstacle centre, ``Ge``), whose covariance an
uncertainty source supplies. Chance tightening (eq. 25, 27) subtracts the back-off

.. math::  \\beta = \\mathrm{erf}^{-1}(1 - 2\\delta) \\sqrt{2\\,(G_x \\Sigma^x G_x^T
           + G_u \\Sigma^u G_u^T + G_e \\Sigma^e G_e^T)}

from every row, with this constraint's ``delta`` (or the solve's default).

A constraint object is a *description*: it is never changed by a problem or a solve, so
one object may serve any number of problems. Everything that depends on one problem
(dimensions sized for its model, knots for its ``N``, constant Jacobians, the horizon's
start time, predicted obstacle centres) lives in a :class:`ConstraintData` that
:meth:`ConstraintAbstract.create_data` makes and the problem owns (Crocoddyl's habit).
Position-type constraints read a position from state indices ``position`` and assume the
same indices in the tangent space (true for every model shipped: position comes first).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np

from ..exceptions import InputError
from ..validation import check_delta


@dataclass
class ConstraintValues:
    """Stacked values at ``K`` knots: ``g`` (K, m), ``Gx`` (K, m, ndx), ``Gu`` (K, m, nu) or
    None, ``Ge`` (K, m, ne) or None."""

    g: np.ndarray
    Gx: np.ndarray
    Gu: np.ndarray | None = None
    Ge: np.ndarray | None = None


class ConstraintData:
    """One problem's data of one constraint.

    Attributes
    ----------
    constraint : the description it belongs to.
    nrows : rows per knot for this problem's model.
    knots : (K,) knot indices where it applies for this problem's ``N``.
    support : tangent coordinates ``Gx`` can be non-zero on (the QP's sparsity pattern).
    ndx, nu, dt : the model's tangent and input dimensions and knot spacing [s].
    t0 : start time of the horizon [s] (moving constraints).
    prediction : (N+1, ne) centres set for this problem (:meth:`ShootingProblem.set_prediction`)
        or None.
    solve_prediction : (N+1, ne) centres set by a source for the current solve only, or None;
        it takes precedence over ``prediction`` and is cleared when a solve starts.
    cache : constant arrays a subclass keeps (broadcast Jacobians, ...).
    """

    def __init__(self, constraint: ConstraintAbstract, model, N: int):
        self.constraint = constraint
        self.nrows = int(constraint.rows(model))
        self.knots = constraint.knots(N)
        self.ndx, self.nu, self.dt = model.ndx, model.nu, float(model.dt)
        self.support = np.arange(model.ndx)
        self.t0 = 0.0
        self.prediction = None
        self.solve_prediction = None
        self.cache: dict = {}

    def broadcast(self, key: str, M: np.ndarray) -> np.ndarray:
        """A constant per-knot array ``M`` broadcast to (K,) + M.shape, made once; ``M`` is
        made read-only (a constant: the kernels may keep what they learnt of it)."""
        out = self.cache.get(key)
        if out is None:
            M.flags.writeable = False
            out = self.cache[key] = np.broadcast_to(M, (len(self.knots),) + M.shape)
        return out

    def constant(self, key: str, M: np.ndarray) -> np.ndarray:
        """A constant per-knot array ``M`` tiled to a C-contiguous, read-only (K,) + M.shape,
        made once: the same values as :meth:`broadcast`, but the compiled kernels read it
        without a copy per call."""
        out = self.cache.get(key)
        if out is None:
            out = np.ascontiguousarray(np.broadcast_to(M, (len(self.knots),) + M.shape))
            out.flags.writeable = False
            self.cache[key] = out
        return out


class ConstraintAbstract(ABC):
    """Base class of constraints.

    Subclasses implement :meth:`evaluate` and, when they need per-problem arrays, extend
    :meth:`create_data` (call ``super().create_data(model, N)`` and add attributes).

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
        if not (isinstance(nrows, (int, np.integer)) and nrows >= 1):
            raise InputError("nrows", "a positive integer", repr(nrows))
        self.nrows = int(nrows)
        self.uses_input = bool(uses_input)
        self._knots = None if knots is None else np.unique(np.asarray(knots, dtype=int))
        self.delta = None if delta is None else check_delta("delta", delta)
        if name is not None and not isinstance(name, str):
            raise InputError("name", "a string", type(name).__name__)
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

    def rows(self, model) -> int:
        """Rows per knot for ``model`` (default: ``nrows`` given at construction)."""
        return self.nrows

    def create_data(self, model, N: int) -> ConstraintData:
        """Check the constraint against ``model`` and make its data for a horizon ``N``."""
        return ConstraintData(self, model, N)

    @abstractmethod
    def evaluate(self, data: ConstraintData, xs: np.ndarray,
                 us: np.ndarray | None) -> ConstraintValues:
        """``g`` and its Jacobians at states ``xs`` (K, nx) and inputs ``us`` (K, nu) or None,
        taken at the knots ``data.knots``."""

    def __repr__(self):
        return f"{self.name}(rows={self.nrows})"


def check_position_indices(name: str, position, model) -> np.ndarray:
    """State indices of a position (also its tangent indices), checked against ``model``."""
    idx = np.asarray(position, dtype=int)
    if idx.ndim != 1 or idx.size == 0:
        raise InputError(name, "a non-empty list of state indices", repr(position))
    if idx.max() >= model.ndx or idx.min() < 0:
        raise InputError(name, f"indices below ndx={model.ndx}", str(idx.tolist()))
    return idx
