"""superr-wind: a wind-gust uncertainty source, shipped as an entry-point plugin.

:class:`WindGust` models a horizontal wind force ``d`` [N] of unknown Gaussian magnitude,
``d ~ N(0, Σ_d)`` with ``Σ_d = diag(σ²)`` (one entry per disturbed axis), constant over the
horizon. It enters the discrete dynamics on the velocity rows of the tangent space,

.. math::  x_{k+1} = f(x_k, u_k, p) \\oplus G d,\\qquad
           G_{r_i, i} = \\Delta t / m

(``r_i`` the tangent row of the velocity along axis ``i``, ``m`` the robot's mass), and is
propagated like a model parameter through the closed loop ``u_k = ū_k + K_k δx_k``:

.. math::  \\Gamma_0 = 0,\\quad \\Gamma_{k+1} = (F_{x,k} + F_{u,k} K_k)\\Gamma_k + G,\\qquad
           \\Sigma^x_k \\mathrel{+}= \\Gamma_k \\Sigma_d \\Gamma_k^T,\\quad
           \\Sigma^u_k \\mathrel{+}= (K_k\\Gamma_k) \\Sigma_d (K_k\\Gamma_k)^T

``K = None`` (an open-loop plan) drops the feedback term and adds nothing to Σ^u. Within
one step the force is held constant and its effect on position (order Δt²) is neglected.
The recursion is superr's own :func:`superr.sensitivity.propagate` with the constant
forcing ``G``; the plugin only supplies ``G`` and ``Σ_d``.

Assumptions: the model's tangent has the velocities (in the world frame) on the rows
``velocity_rows``; the mass is the model's first parameter when its ``parameter_names``
start with ``"m"``/``"mass"`` (the quadrotor), else the ``mass`` given here. superr finds
the class through the entry point ``superr.uncertainty: wind_gust``; this module imports
only numpy and superr's light uncertainty base (no solver, no Pinocchio).
"""

from __future__ import annotations

import numpy as np

from superr.exceptions import InputError
from superr.sensitivity import propagate, sandwich
from superr.uncertainty.base import Contribution, PropagationContext, UncertaintySource

__all__ = ["WindGust", "propagate_disturbance"]
__version__ = "0.1.0"

_MASS_NAMES = ("m", "mass")


def propagate_disturbance(Fx, Fu, G, K=None):
    """Sensitivities of the states and inputs to a disturbance held constant over the horizon.

    :func:`superr.sensitivity.propagate` with the constant forcing ``G``; kept for callers
    of superr-wind 0.1.

    Parameters
    ----------
    Fx : (N, ndx, ndx), Fu : (N, ndx, nu) — the plan's Jacobians.
    G : (ndx, nd) — how the disturbance enters one step.
    K : (N, nu, ndx) feedback gains, or None for the open-loop plan.

    Returns
    -------
    Gamma : (N+1, ndx, nd), ``Γ_k = ∂x_k/∂d`` with ``Γ_0 = 0``.
    KGamma : (N, nu, nd), ``K_k Γ_k = ∂u_k/∂d`` (zeros when ``K`` is None).
    """
    Gamma, KGamma = propagate(Fx, G, Fu=Fu, K=K)
    if KGamma is None:
        KGamma = np.zeros((Fx.shape[0], Fu.shape[2], G.shape[1]))
    return Gamma, KGamma


def _index_tuple(name, value):
    try:
        t = tuple(int(i) for i in np.atleast_1d(value))
    except (TypeError, ValueError):
        raise InputError(name, "a sequence of integer indices", repr(value)) from None
    if not t or min(t) < 0 or len(set(t)) != len(t):
        raise InputError(name, "distinct non-negative indices", repr(value))
    return t


class WindGust(UncertaintySource):
    """A constant horizontal wind force of Gaussian magnitude on the velocity dynamics.

    Parameters
    ----------
    sigma : standard deviation of the force [N], a scalar (every axis) or one per axis.
    axes : which entries of ``velocity_rows`` the wind acts on (default x and y).
    velocity_rows : tangent rows of the velocity components (default (3, 4, 5): the
        quadrotor's and any ``[position(3), velocity(3), ...]`` model's).
    mass : robot mass [kg], used when the model has no mass parameter (see the module).

    >>> from superr_wind import WindGust
    >>> src = WindGust(sigma=0.3)                 # 0.3 N std along x and y
    >>> plan = solver.solve(x0, sources=[src, ...], delta=0.05)   # doctest: +SKIP
    """

    name = "wind_gust"

    def __init__(self, sigma, axes=(0, 1), velocity_rows=(3, 4, 5), mass=None):
        self.axes = _index_tuple("axes", axes)
        self.velocity_rows = _index_tuple("velocity_rows", velocity_rows)
        if max(self.axes) >= len(self.velocity_rows):
            raise InputError("axes", f"indices into velocity_rows (< {len(self.velocity_rows)})",
                             repr(axes))
        s = np.asarray(sigma, dtype=float)
        if s.ndim == 0:
            s = np.full(len(self.axes), float(s))
        if s.shape != (len(self.axes),) or not np.all(np.isfinite(s)) or np.any(s < 0):
            raise InputError("sigma", f"a non-negative scalar or {len(self.axes)} values [N]",
                             repr(sigma))
        self.sigma = s
        self.Sd = np.diag(s**2)  # [N²]
        if mass is not None and not (np.isfinite(mass) and float(mass) > 0):
            raise InputError("mass", "a positive mass [kg] or None", repr(mass))
        self.mass = None if mass is None else float(mass)

    @property
    def rows(self) -> tuple[int, ...]:
        """Tangent rows the wind acts on, one per disturbed axis."""
        return tuple(self.velocity_rows[a] for a in self.axes)

    def mass_of(self, model, p=None) -> float:
        """The mass [kg] G uses: the model's first parameter if it is a mass, else ``mass``."""
        names = tuple(getattr(model, "parameter_names", ()) or ())
        if names and names[0] in _MASS_NAMES:
            m = float((model.p_nominal if p is None else p)[0])
            where = f"{type(model).__name__} parameter {names[0]!r}"
        elif self.mass is not None:
            m, where = self.mass, "WindGust(mass=...)"
        else:
            raise InputError("mass", f"WindGust(mass=...) since {type(model).__name__} has no "
                             "mass parameter (parameter_names do not start with 'm')", "None")
        if not (np.isfinite(m) and m > 0):
            raise InputError("mass", f"a positive mass [kg] from {where}", repr(m))
        return m

    def input_matrix(self, model, p=None) -> np.ndarray:
        """``G`` (ndx, nd): ``dt / m`` at (velocity row of axis i, i)."""
        G = np.zeros((model.ndx, len(self.axes)))
        G[list(self.rows), np.arange(len(self.axes))] = model.dt / self.mass_of(model, p)
        return G

    def create_data(self, problem):
        """Checks the velocity rows and the mass against the problem's model."""
        model = problem.model
        bad = [r for r in self.rows if r >= model.ndx]
        if bad:
            raise InputError("velocity_rows", f"tangent rows below ndx={model.ndx} of "
                             f"{type(model).__name__}", str(bad))
        self.mass_of(model)
        return super().create_data(problem)

    def contribute(self, ctx: PropagationContext, data) -> Contribution:
        G = self.input_matrix(ctx.problem.model, ctx.p)
        Gamma, Gamma_u = propagate(ctx.Fx, G, Fu=ctx.Fu, K=ctx.K)  # Γ_{k+1} = Fx Γ + Fu K Γ + G
        return Contribution(Sx=sandwich(Gamma, self.Sd),
                            Su=None if Gamma_u is None else sandwich(Gamma_u, self.Sd))

    def __repr__(self):
        return (f"WindGust(sigma={self.sigma.tolist()}, axes={self.axes}, "
                f"velocity_rows={self.velocity_rows}, mass={self.mass})")
