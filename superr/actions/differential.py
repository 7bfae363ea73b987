"""Continuous dynamics ``ẋ = f_c(x, u, p)``: the differential model, batch-first.

A differential model is written for a whole horizon at once: ``calc_batch(bdata, xs, us, p)``
gets the states ``xs`` (n, nx) and inputs ``us`` (n, nu) of ``n`` knots (one parameter
vector ``p`` (npar,) for all) and fills ``bdata.xdot`` (n, ndx); ``calc_diff_batch`` also
fills ``bdata.fx`` (n, ndx, ndx), ``bdata.fu`` (n, ndx, nu) and ``bdata.fp`` (n, ndx, npar)
(:class:`DifferentialActionBatchData`). An integrator (:mod:`superr.actions.integrated`)
calls them for every knot at once (RK4: ``calc_batch`` once per stage, then
``calc_diff_batch`` once on the four stages' states stacked) and chains the Jacobians with
batched products, so a model written with NumPy array operations costs little more for 20
knots than for one.

The per-knot form — ``calc(data, x, u, p)`` / ``calc_diff`` on one knot's
:class:`DifferentialActionDataAbstract` — is still accepted. A class implements either form
of each pair and gets the other from it: batch methods that loop over the knots for a
per-knot class, per-knot methods that run the batch ones on one row for a batch-first class.
The form a class defines itself wins over the one it inherits (a subclass that overrides
``calc_diff`` of a batch-first model gets a ``calc_diff_batch`` that loops over it).

Buffers start at zero and are reused: fill every entry that can be non-zero at each call.
"""

from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np

from ..validation import as_vector
from .base import ActionModelAbstract
from .state import StateAbstract, StateVector


class DifferentialActionDataAbstract:
    """Buffers of one knot: ``xdot`` (ndx,) and its Jacobians ``fx``, ``fu``, ``fp``;
    keyword buffers (views) replace the freshly allocated ones."""

    def __init__(self, model: DifferentialActionModelAbstract, xdot=None, fx=None, fu=None,
                 fp=None):
        self.xdot = np.zeros(model.ndx) if xdot is None else xdot
        self.fx = np.zeros((model.ndx, model.ndx)) if fx is None else fx
        self.fu = np.zeros((model.ndx, model.nu)) if fu is None else fu
        self.fp = np.zeros((model.ndx, model.npar)) if fp is None else fp


class DifferentialActionBatchData:
    """Stacked buffers of ``n`` knots of a differential model.

    ``xdot`` (n, ndx); ``fx`` (n, ndx, ndx), ``fu`` (n, ndx, nu), ``fp`` (n, ndx, npar) are
    the column blocks of one array ``J = [fx fu fp]`` (n, ndx, ndx + nu + npar), which the
    integrators chain in one product per stage. Write ``fx``, ``fu``, ``fp`` in place
    (``bdata.fx[:, 0, 2] = ...``); assigning one (``bdata.fu = B``) also copies into ``J``.
    """

    def __init__(self, model: DifferentialActionModelAbstract, n: int):
        nd, nu = model.ndx, model.nu
        self.n, self._model, self._knots = int(n), model, None
        self.xdot = np.zeros((self.n, nd))
        self.J = np.zeros((self.n, nd, nd + nu + model.npar))
        self._fx, self._fu, self._fp = (self.J[:, :, :nd], self.J[:, :, nd:nd + nu],
                                        self.J[:, :, nd + nu:])

    @property
    def fx(self) -> np.ndarray:
        """``∂ẋ/∂x`` (n, ndx, ndx), a view of ``J``."""
        return self._fx

    @fx.setter
    def fx(self, value):
        self._fx[...] = value

    @property
    def fu(self) -> np.ndarray:
        """``∂ẋ/∂u`` (n, ndx, nu), a view of ``J``."""
        return self._fu

    @fu.setter
    def fu(self, value):
        self._fu[...] = value

    @property
    def fp(self) -> np.ndarray:
        """``∂ẋ/∂p`` (n, ndx, npar), a view of ``J``."""
        return self._fp

    @fp.setter
    def fp(self, value):
        self._fp[...] = value

    @property
    def knots(self) -> list:
        """One per-knot data object per row (made on first use): the loop over a per-knot
        model's ``calc`` / ``calc_diff`` works in them, and copies into the stacks."""
        if self._knots is None:
            self._knots = [self._model.create_data() for _ in range(self.n)]
        return self._knots


def _rows(a) -> np.ndarray:
    """One knot's vector (k,) as a one-row stack (1, k)."""
    return np.asarray(a, dtype=float)[None]


def _one_row(model, data) -> DifferentialActionBatchData:
    """The one-row batch data a per-knot call of a batch-first model runs in (kept in the
    per-knot ``data``, made on first use)."""
    b = getattr(data, "_row", None)
    if b is None:
        b = model.create_batch_data(1)
        try:
            data._row = b
        except AttributeError:  # a data class with __slots__: a new row every call
            pass
    return b


def _calc_from(batch):
    """A per-knot ``calc`` that runs ``batch`` (a ``calc_batch``) on one row."""
    def calc(self, data, x, u, p):
        """Fill ``data.xdot``: :meth:`calc_batch` on one row."""
        b = _one_row(self, data)
        batch(self, b, _rows(x), _rows(u), p)
        data.xdot[:] = b.xdot[0]
    return calc


def _calc_diff_from(batch):
    """A per-knot ``calc_diff`` that runs ``batch`` (a ``calc_diff_batch``) on one row."""
    def calc_diff(self, data, x, u, p):
        """Fill ``data.xdot``, ``fx``, ``fu``, ``fp``: :meth:`calc_diff_batch` on one row."""
        b = _one_row(self, data)
        batch(self, b, _rows(x), _rows(u), p)
        data.xdot[:], data.fx[:], data.fu[:], data.fp[:] = b.xdot[0], b.fx[0], b.fu[0], b.fp[0]
    return calc_diff


class DifferentialActionModelAbstract(ABC):
    """Continuous dynamics ``ẋ = f_c(x, u, p)``, ``ẋ`` a tangent vector at ``x``.

    Implement ``calc_batch`` and ``calc_diff_batch`` (batch-first, the fast form) or ``calc``
    and ``calc_diff`` (one knot); see the module docstring.

    Parameters
    ----------
    state : the state manifold, or its dimension for Euclidean space.
    nu : number of inputs.
    npar : number of uncertain model parameters ``p``.
    p_nominal : nominal parameter vector (npar,), zeros if None.
    """

    parameter_names: tuple[str, ...] = ()

    def __init__(self, state: StateAbstract | int, nu: int, npar: int, p_nominal=None):
        self.state = StateVector(state) if isinstance(state, int) else state
        self.nx, self.ndx = self.state.nx, self.state.ndx
        self.nu, self.npar = int(nu), int(npar)
        self.p_nominal = (np.zeros(self.npar) if p_nominal is None
                          else as_vector("p_nominal", p_nominal, self.npar))

    def __init_subclass__(cls, **kwargs):
        """Give a class the form of each pair it does not define from the one it does."""
        super().__init_subclass__(**kwargs)
        own, base = vars(cls), DifferentialActionModelAbstract
        for one, many, make in (("calc", "calc_batch", _calc_from),
                                ("calc_diff", "calc_diff_batch", _calc_diff_from)):
            if many in own and one not in own:
                setattr(cls, one, make(own[many]))
            elif one in own and many not in own:
                setattr(cls, many, getattr(base, many))

    # -- one knot ------------------------------------------------------------------------------
    @abstractmethod
    def calc(self, data, x, u, p):
        """Fill ``data.xdot`` (ndx,) with ``f_c(x, u, p)`` at one knot."""

    @abstractmethod
    def calc_diff(self, data, x, u, p):
        """Fill ``data.xdot``, ``data.fx``, ``data.fu``, ``data.fp`` at one knot."""

    def create_data(self, **buffers) -> DifferentialActionDataAbstract:
        """One knot's buffers ``xdot``, ``fx``, ``fu``, ``fp`` (keyword views replace them)."""
        return DifferentialActionDataAbstract(self, **buffers)

    # -- every knot at once --------------------------------------------------------------------
    def create_batch_data(self, n: int) -> DifferentialActionBatchData:
        """Stacked buffers of ``n`` knots (:class:`DifferentialActionBatchData`)."""
        return DifferentialActionBatchData(self, n)

    def calc_batch(self, bdata: DifferentialActionBatchData, xs, us, p) -> None:
        """Fill ``bdata.xdot`` (n, ndx) at the rows of ``xs`` (n, nx), ``us`` (n, nu).

        The default loops over :meth:`calc`; a batch-first model implements this instead.
        """
        for k, d in enumerate(bdata.knots[:len(xs)]):
            self.calc(d, xs[k], us[k], p)
            bdata.xdot[k] = d.xdot

    def calc_diff_batch(self, bdata: DifferentialActionBatchData, xs, us, p) -> None:
        """Fill ``bdata.xdot`` and ``bdata.fx``, ``fu``, ``fp`` at every row.

        The default loops over :meth:`calc_diff`; a batch-first model implements this
        instead (the integrators call it once per stage for all knots).
        """
        J, nd, nu = bdata.J, self.ndx, self.nu
        for k, d in enumerate(bdata.knots[:len(xs)]):
            self.calc_diff(d, xs[k], us[k], p)
            bdata.xdot[k] = d.xdot
            J[k, :, :nd], J[k, :, nd:nd + nu], J[k, :, nd + nu:] = d.fx, d.fu, d.fp

    # the integrated model asks its differential model for these (same state, same pose)
    pose = ActionModelAbstract.pose
    poses = ActionModelAbstract.poses
    visual = ActionModelAbstract.visual
