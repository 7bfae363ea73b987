"""Action models: one discrete step ``x⁺ = f(x, u, p)`` with its Jacobians (Crocoddyl's shape).

A *model* holds constants and is never changed by ``calc``; it creates a *data* object whose
preallocated buffers ``calc`` / ``calc_diff`` fill in place:

- ``data.xnext`` (nx,): the next state,
- ``data.Fx`` (ndx, ndx), ``data.Fu`` (ndx, nu), ``data.Fp`` (ndx, npar): Jacobians of
  ``f`` in the tangent space, ``δx⁺ = Fx δx + Fu δu + Fp δp``.

``calc_diff`` also fills ``xnext``, so one call gives everything a QP needs. A horizon of
knots shares stacked buffers (:class:`ActionBatchData`): each knot's data holds views into
them, so a subclass may override ``calc_diff_batch`` with a vectorised version.

Continuous dynamics are written as a :class:`DifferentialActionModelAbstract`
(``xdot = f_c(x, u, p)`` as a tangent vector, batch-first: one call for all knots; see
:mod:`superr.actions.differential`) and wrapped by :class:`IntegratedActionModelEuler` or
:class:`IntegratedActionModelRK4` (:mod:`superr.actions.integrated`), which chain the
Jacobians through the manifold's ``Jintegrate``, for every knot at once over a horizon.
"""

from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np

from ..exceptions import InputError
from ..validation import as_vector
from .state import StateAbstract, StateVector
from .visual import PoseNotImplementedError, Visual, stack_poses


class ActionDataAbstract:
    """Buffers of one knot. Built by :meth:`ActionModelAbstract.create_data`."""

    def __init__(self, model: ActionModelAbstract, xnext=None, Fx=None, Fu=None, Fp=None):
        self.xnext = np.zeros(model.nx) if xnext is None else xnext
        self.Fx = np.zeros((model.ndx, model.ndx)) if Fx is None else Fx
        self.Fu = np.zeros((model.ndx, model.nu)) if Fu is None else Fu
        self.Fp = np.zeros((model.ndx, model.npar)) if Fp is None else Fp


class ActionBatchData:
    """Stacked buffers of ``n`` knots; ``knots[k]`` is a data object of views into them."""

    def __init__(self, model: ActionModelAbstract, n: int):
        self.n = n
        self.xnext = np.zeros((n, model.nx))
        self.Fx = np.zeros((n, model.ndx, model.ndx))
        self.Fu = np.zeros((n, model.ndx, model.nu))
        self.Fp = np.zeros((n, model.ndx, model.npar))
        self.knots = [
            model.create_data(xnext=self.xnext[k], Fx=self.Fx[k], Fu=self.Fu[k], Fp=self.Fp[k])
            for k in range(n)
        ]


class ActionModelAbstract(ABC):
    """A discrete-time action model ``x⁺ = f(x, u, p)``.

    Parameters
    ----------
    state : the state manifold (``nx``, ``ndx``, ⊕, ⊖).
    nu : number of inputs.
    npar : number of uncertain model parameters ``p``.
    dt : time step [s].
    p_nominal : nominal parameter vector (npar,), used when ``p`` is not given.
    """

    #: names of the parameters, for reports (subclasses override)
    parameter_names: tuple[str, ...] = ()

    def __init__(self, state: StateAbstract | int, nu: int, npar: int, dt: float,
                 p_nominal=None):
        self.state = StateVector(state) if isinstance(state, int) else state
        self.nx = self.state.nx
        self.ndx = self.state.ndx
        self.nu = int(nu)
        self.npar = int(npar)
        try:
            dt = float(dt)
        except (TypeError, ValueError):
            raise InputError("dt", "a positive time step [s]", repr(dt)) from None
        if not (dt > 0 and np.isfinite(dt)):
            raise InputError("dt", "a positive time step [s]", repr(dt))
        self.dt = dt
        self.p_nominal = (np.zeros(self.npar) if p_nominal is None
                          else as_vector("p_nominal", p_nominal, self.npar))

    # -- the two methods every model implements ------------------------------------------
    @abstractmethod
    def calc(self, data: ActionDataAbstract, x: np.ndarray, u: np.ndarray, p: np.ndarray):
        """Fill ``data.xnext`` with ``f(x, u, p)``."""

    @abstractmethod
    def calc_diff(self, data: ActionDataAbstract, x: np.ndarray, u: np.ndarray, p: np.ndarray):
        """Fill ``data.xnext``, ``data.Fx``, ``data.Fu`` and ``data.Fp``."""

    # -- data ------------------------------------------------------------------------------
    def create_data(self, **buffers) -> ActionDataAbstract:
        """A data object; keyword buffers (views) replace the freshly allocated ones."""
        return ActionDataAbstract(self, **buffers)

    def create_batch_data(self, n: int) -> ActionBatchData:
        """Stacked buffers of ``n`` knots (:class:`ActionBatchData`)."""
        return ActionBatchData(self, n)

    def calc_batch(self, bdata: ActionBatchData, xs, us, p) -> None:
        """``calc`` at every knot: rows of ``xs`` (n, nx), ``us`` (n, nu)."""
        for d, x, u in zip(bdata.knots, xs, us, strict=False):
            self.calc(d, x, u, p)

    def calc_diff_batch(self, bdata: ActionBatchData, xs, us, p) -> None:
        """``calc_diff`` at every knot. Override with a vectorised version for speed."""
        for d, x, u in zip(bdata.knots, xs, us, strict=False):
            self.calc_diff(d, x, u, p)

    # -- manifold shortcuts ------------------------------------------------------------------
    def integrate(self, x, dx):
        """``x ⊕ dx`` (nx,) on the model's state manifold."""
        return self.state.integrate(x, dx)

    def difference(self, x0, x1):
        """``x1 ⊖ x0`` (ndx,), the tangent vector at ``x0`` that reaches ``x1``."""
        return self.state.difference(x0, x1)

    # -- public, checked evaluation ------------------------------------------------------------
    def check_args(self, x, u, p=None):
        """Validate ``(x, u, p)`` at the public boundary; ``p=None`` means ``p_nominal``."""
        x = as_vector("x", x, self.nx)
        u = as_vector("u", u, self.nu)
        p = self.p_nominal if p is None else as_vector("p", p, self.npar)
        return x, u, p

    def step(self, x, u, p=None) -> np.ndarray:
        """Checked convenience: return ``f(x, u, p)`` as a new array."""
        x, u, p = self.check_args(x, u, p)
        d = self.create_data()
        self.calc(d, x, u, p)
        return d.xnext.copy()

    def rollout(self, x0, us, p=None) -> np.ndarray:
        """States (len(us)+1, nx) from applying ``us`` open loop from ``x0``."""
        x0 = as_vector("x0", x0, self.nx)
        us = np.asarray(us, dtype=float)
        p = self.p_nominal if p is None else as_vector("p", p, self.npar)
        xs = np.empty((len(us) + 1, self.nx))
        xs[0] = x0
        d = self.create_data()
        for k, u in enumerate(us):
            self.calc(d, xs[k], u, p)
            xs[k + 1] = d.xnext
        return xs

    # -- what a viewer draws (superr.viz reads these; no viewer is imported here) ----------
    def pose(self, x) -> tuple[np.ndarray, np.ndarray]:
        """Where the robot is at state ``x`` (nx,): ``position`` (3,) [m] (world) and
        ``quaternion`` (4,) (w, x, y, z), body → world.

        There is no default (see :mod:`superr.actions.visual`): a model that a viewer shows
        implements it; without it this raises :class:`PoseNotImplementedError`.
        """
        raise PoseNotImplementedError(type(self).__name__)

    def poses(self, xs) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`pose` of every row of ``xs`` (K, nx): positions (K, 3) [m] and quaternions
        (K, 4) (w, x, y, z). Loops over :meth:`pose`; override with a vectorised version."""
        return stack_poses(self, xs)

    def visual(self) -> Visual:
        """How the robot looks (body frame); default a 5 cm sphere."""
        return Visual()

    def __repr__(self):
        return (f"{type(self).__name__}(nx={self.nx}, ndx={self.ndx}, nu={self.nu}, "
                f"npar={self.npar}, dt={self.dt})")


# continuous dynamics and the integrators (their own modules; importable from here too)
from .differential import (  # noqa: E402
    DifferentialActionBatchData,
    DifferentialActionDataAbstract,
    DifferentialActionModelAbstract,
)
from .integrated import (  # noqa: E402
    IntegratedActionModelEuler,
    IntegratedActionModelRK4,
    IntegratedBatchData,
)

__all__ = ["ActionBatchData", "ActionDataAbstract", "ActionModelAbstract",
           "DifferentialActionBatchData", "DifferentialActionDataAbstract",
           "DifferentialActionModelAbstract", "IntegratedActionModelEuler",
           "IntegratedActionModelRK4", "IntegratedBatchData"]
