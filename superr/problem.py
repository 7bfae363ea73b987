"""ShootingProblem: an action model over ``N`` knots, a cost and constraints.

It owns the stacked buffers of the horizon and evaluates, at a trajectory ``(xs, us)``:
dynamics and their Jacobians (``calc_diff``), gaps ``f(x_k, u_k) ⊖ x_{k+1}``, the cost's
quadratic model and every constraint's values and Jacobians. It can ``rollout`` an input
sequence and ``shift`` a solution for the next MPC step (Algorithm 1, SHIFTSOLUTION).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .actions.base import ActionModelAbstract
from .constraints.base import ConstraintAbstract, ConstraintValues
from .costs import QuadraticCost
from .exceptions import InputError, ShapeError
from .types import as_vector


@dataclass
class ProblemLinearization:
    """Everything one QP needs, evaluated at a trajectory."""

    xs: np.ndarray
    us: np.ndarray
    p: np.ndarray
    Fx: np.ndarray
    Fu: np.ndarray
    Fp: np.ndarray
    gaps: np.ndarray            # (N, ndx): f(x_k, u_k) ⊖ x_{k+1}
    gx: np.ndarray
    gu: np.ndarray
    Hxx: np.ndarray
    Huu: np.ndarray
    cons: list                  # ConstraintValues per constraint, at that constraint's knots
    tail: tuple | None = None   # (f(x_N, u_{N-1}), its Fx, Fu): the knot past the horizon


class ShootingProblem:
    """``N`` knots of ``model`` with a :class:`~superr.costs.QuadraticCost` and constraints.

    Parameters
    ----------
    model : an :class:`~superr.actions.ActionModelAbstract` (it owns its time step).
    N : horizon length (number of inputs).
    cost : the cost; default: no cost.
    constraints : list of :class:`~superr.constraints.ConstraintAbstract`.
    """

    def __init__(self, model: ActionModelAbstract, N: int, cost: QuadraticCost | None = None,
                 constraints=()):
        if not isinstance(model, ActionModelAbstract):
            raise InputError("model", "an ActionModelAbstract", type(model).__name__)
        if not (isinstance(N, (int, np.integer)) and N >= 1):
            raise InputError("N", "a positive integer", repr(N))
        self.model, self.N = model, int(N)
        self.cost = cost if cost is not None else QuadraticCost()
        if not isinstance(self.cost, QuadraticCost):
            raise InputError("cost", "a QuadraticCost", type(cost).__name__)
        self.cost.bind(model, self.N)
        self.constraints = list(constraints)
        for i, c in enumerate(self.constraints):
            if not isinstance(c, ConstraintAbstract):
                raise InputError(f"constraints[{i}]", "a ConstraintAbstract", type(c).__name__)
            c.bind(model)
        self.knots = [c.knots(self.N) for c in self.constraints]
        # N+1 rows: the last one is x_N under the repeated last input, for the shift
        self.bdata = model.create_batch_data(self.N + 1)
        self._us_ext = np.zeros((self.N + 1, model.nu))
        self.t0 = 0.0

    # -- checked inputs --------------------------------------------------------------------
    def check_trajectory(self, xs, us):
        m, N = self.model, self.N
        xs = np.asarray(xs, dtype=float)
        us = np.asarray(us, dtype=float)
        if xs.shape != (N + 1, m.nx):
            raise ShapeError("xs", f"shape ({N + 1}, {m.nx})", str(xs.shape))
        if us.shape != (N, m.nu):
            raise ShapeError("us", f"shape ({N}, {m.nu})", str(us.shape))
        if not (np.all(np.isfinite(xs)) and np.all(np.isfinite(us))):
            raise InputError("xs/us", "finite values", "NaN or inf")
        return xs, us

    def check_p(self, p):
        return self.model.p_nominal.copy() if p is None else as_vector("p", p, self.model.npar)

    def set_time(self, t0: float) -> None:
        """Start time of the horizon [s] (for moving obstacles and time-varying references)."""
        self.t0 = float(t0)
        for c in self.constraints:
            c.set_time(self.t0, self.model.dt)

    def set_reference(self, x_ref=None, u_ref=None) -> None:
        """Replace the cost's references for this problem (MPC tracking); None keeps one."""
        self.cost.set_reference(x_ref, u_ref)

    def set_prediction(self, constraint, centers) -> None:
        """Predicted centres (N+1, dim) [m] of a moving constraint of this problem (an
        obstacle) for the solves that follow; None goes back to the constraint's own."""
        constraint.set_prediction(centers)

    def predicted_centers(self, constraint) -> np.ndarray:
        """Centres (N+1, dim) [m] the last solve planned around, knot by knot."""
        return np.array(constraint.centers(np.arange(self.N + 1)))

    # -- evaluation --------------------------------------------------------------------------
    def rollout(self, x0, us, p=None) -> np.ndarray:
        """States (N+1, nx) from ``x0`` under ``us`` (open loop)."""
        m = self.model
        p = self.check_p(p)
        xs = np.empty((self.N + 1, m.nx))
        xs[0] = x0
        d = self.bdata.knots[0]
        for k in range(self.N):
            m.calc(d, xs[k], us[k], p)
            xs[k + 1] = d.xnext
        return xs

    def evaluate_constraints(self, xs, us) -> list[ConstraintValues]:
        m = self.model
        out = []
        for c, ks in zip(self.constraints, self.knots):
            out.append(c.evaluate(xs[ks], us[ks] if c.uses_input else None, ks, m.ndx, m.nu))
        return out

    def linearize(self, xs, us, p) -> ProblemLinearization:
        """Dynamics, cost and constraints linearised at ``(xs, us, p)``."""
        m, b, N = self.model, self.bdata, self.N
        ue = self._us_ext
        ue[:N] = us
        ue[N] = us[-1]
        m.calc_diff_batch(b, xs, ue, p)  # one call, vectorised models pay ~nothing for row N
        gaps = m.state.difference_batch(xs[1:], b.xnext[:N])
        gx, gu, Hxx, Huu = self.cost.quadratic(xs, us)
        return ProblemLinearization(xs=xs, us=us, p=p, Fx=b.Fx[:N], Fu=b.Fu[:N], Fp=b.Fp[:N],
                                    gaps=gaps, gx=gx, gu=gu, Hxx=Hxx, Huu=Huu,
                                    cons=self.evaluate_constraints(xs, us),
                                    tail=(b.xnext[N].copy(), b.Fx[N].copy(), b.Fu[N].copy()))

    def cost_value(self, xs, us) -> float:
        return self.cost.value(xs, us)

    def max_violation(self, xs, us) -> float:
        """Largest deterministic constraint violation ``max(g, 0)`` along a trajectory."""
        v = [float(np.max(cv.g, initial=0.0)) for cv in self.evaluate_constraints(xs, us)]
        return max(v, default=0.0)

    def shift(self, xs, us, p, fraction: float = 1.0, lin: ProblemLinearization | None = None):
        """Shift a solution forward in time (Algorithm 1, SHIFTSOLUTION); new arrays.

        ``fraction = 1`` moves every knot one step: the last input is repeated and the last
        state simulated one step further. A control period shorter than the knot spacing
        (100 Hz control, Δt 0.025 s) shifts by ``fraction = period / Δt``: states are
        interpolated on the manifold, inputs held (zero-order hold).

        With ``lin``, the linearisation the step was computed at, the state past the horizon
        is its first-order prediction ``f̄ ⊕ (F_x δx_N + F_u δu_{N-1})`` instead of a fresh
        simulation (the same to first order, and free).
        """
        m, S, N = self.model, self.model.state, self.N
        if lin is not None and lin.tail is not None:
            f, Fx, Fu = lin.tail
            last = S.integrate(f, Fx @ S.difference(lin.xs[-1], xs[-1])
                               + Fu @ (us[-1] - lin.us[-1]))[None]
        else:
            if not hasattr(self, "_b1"):
                self._b1 = m.create_batch_data(1)
            m.calc_batch(self._b1, xs[-1:], us[-1:], p)
            last = self._b1.xnext
        ext = np.vstack([xs, last])
        i = np.arange(N + 1) + float(fraction)
        j = np.minimum(np.floor(i + 1e-12).astype(int), N)
        a = (i - j)[:, None]
        xs2 = S.integrate_batch(ext[j], a * S.difference_batch(ext[j], ext[j + 1]))
        us2 = us[np.minimum(np.floor(np.arange(N) + fraction + 1e-12).astype(int), N - 1)]
        return xs2, us2.copy()

    def __repr__(self):
        return (f"ShootingProblem({self.model!r}, N={self.N}, "
                f"constraints={[c.name for c in self.constraints]})")
