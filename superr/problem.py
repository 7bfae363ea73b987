"""ShootingProblem: an action model over ``N`` knots, a cost and constraints.

It owns the data of the horizon — the cost's :class:`~superr.costs.CostData` (weights,
references), one :class:`~superr.constraints.ConstraintData` per constraint (dimensions,
knots, start time, predicted centres) and the model's batch buffers — and evaluates, at a
trajectory ``(xs, us)``: dynamics and their Jacobians (``calc_diff``), gaps
``f(x_k, u_k) ⊖ x_{k+1}``, the cost's quadratic model and every constraint's values and
Jacobians. It can ``rollout`` an input sequence and ``shift`` a solution for the next MPC
step (Algorithm 1, SHIFTSOLUTION). The cost, constraint and model objects it is built from
are never changed, so they can be shared by any number of problems.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .actions.base import ActionModelAbstract
from .constraints.base import ConstraintAbstract, ConstraintValues
from .costs import QuadraticCost
from .exceptions import InputError, ShapeError
from .validation import as_vector

_all = np.logical_and.reduce  # ndarray.all without its Python frame

_max = np.maximum.reduce  # np.max without its Python wrapper


@dataclass
class ProblemLinearization:
    """Everything one QP needs, evaluated at a trajectory; every array belongs to the caller
    (nothing aliases the problem's buffers)."""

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
    merit_base: tuple | None = None  # (J, Σ|gap|) once a merit asked (Solver.merit)


class _Fresh:
    """New stacked buffers for a model whose ``calc_diff_batch`` writes every entry of
    ``xnext``, ``Fx``, ``Fu`` and ``Fp`` (it marks the method ``writes_all``): the
    linearisation takes them as they are, without copies. ``shapes`` are
    :meth:`shapes_of` a model (made once per problem)."""

    __slots__ = ("n", "xnext", "Fx", "Fu", "Fp")

    def __init__(self, shapes):
        xnext, Fx, Fu, Fp = shapes
        self.n = xnext[0]
        self.xnext, self.Fx, self.Fu, self.Fp = (np.empty(xnext), np.empty(Fx), np.empty(Fu),
                                                 np.empty(Fp))

    @staticmethod
    def shapes_of(model, n) -> tuple:
        """The shapes of ``n`` rows of ``xnext``, ``Fx``, ``Fu`` and ``Fp`` of ``model``."""
        return ((n, model.nx), (n, model.ndx, model.ndx), (n, model.ndx, model.nu),
                (n, model.ndx, model.npar))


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
        if isinstance(N, bool) or not (isinstance(N, (int, np.integer)) and N >= 1):
            raise InputError("N", "a positive integer", repr(N))
        self.model, self.N = model, int(N)
        self.cost = cost if cost is not None else QuadraticCost()
        if not isinstance(self.cost, QuadraticCost):
            raise InputError("cost", "a QuadraticCost", type(cost).__name__)
        if isinstance(constraints, ConstraintAbstract) or not hasattr(constraints, "__iter__"):
            raise InputError("constraints", "a list of constraints", type(constraints).__name__)
        self.constraints = list(constraints)
        for i, c in enumerate(self.constraints):
            if not isinstance(c, ConstraintAbstract):
                raise InputError(f"constraints[{i}]", "a ConstraintAbstract", type(c).__name__)
        self.cost_data = self.cost.create_data(model, self.N)
        self.constraint_data = [c.create_data(model, self.N) for c in self.constraints]
        # N+1 rows: the last one is x_N under the repeated last input, for the shift
        self.bdata = model.create_batch_data(self.N + 1)
        self._b1 = model.create_batch_data(1)  # the shift's step past the horizon
        self._bN = model.create_batch_data(self.N)  # defects of a whole trajectory
        self._ext_rows = np.r_[:self.N, self.N - 1]  # inputs' rows of the N + 1 knots
        # a batch derivative that writes every entry (marked so) fills new arrays, not copies:
        # their shapes, else None
        self._fresh = (_Fresh.shapes_of(model, self.N + 1)
                       if getattr(type(model).calc_diff_batch, "writes_all", False) else None)
        self._shift_index: dict = {}  # fraction -> the shift's knot indices and weights
        self._evaluation_plan = None  # see _evaluations
        self.t0 = 0.0

    @property
    def knots(self) -> list[np.ndarray]:
        """Knot indices of each constraint, in order."""
        return [d.knots for d in self.constraint_data]

    # -- checked inputs --------------------------------------------------------------------
    def check_trajectory(self, xs, us):
        """``(xs (N+1, nx), us (N, nu))`` as finite float arrays, or a ShapeError naming them."""
        m, N = self.model, self.N
        xs = self._array("xs", xs)
        us = self._array("us", us)
        if xs.shape != (N + 1, m.nx):
            raise ShapeError("xs", f"shape ({N + 1}, {m.nx})", str(xs.shape))
        if us.shape != (N, m.nu):
            raise ShapeError("us", f"shape ({N}, {m.nu})", str(us.shape))
        if not (_all(np.isfinite(xs), axis=None) and _all(np.isfinite(us), axis=None)):
            raise InputError("xs/us", "finite values", "NaN or inf")
        return xs, us

    @staticmethod
    def _array(name, a):
        try:
            return np.asarray(a, dtype=float)
        except (TypeError, ValueError):
            raise InputError(name, "a numeric array", type(a).__name__) from None

    def check_p(self, p):
        """Parameters ``p`` (npar,) checked, or the model's nominal ones for None."""
        return self.model.p_nominal.copy() if p is None else as_vector("p", p, self.model.npar)

    # -- the problem's data ------------------------------------------------------------------
    def set_time(self, t0: float) -> None:
        """Start time of the horizon [s] (for moving obstacles and time-varying references)."""
        t0 = float(t0)
        if not math.isfinite(t0):
            raise InputError("t", "a finite time [s]", repr(t0))
        self.t0 = t0
        for d in self.constraint_data:
            d.t0 = t0

    def set_reference(self, x_ref=None, u_ref=None) -> None:
        """Replace this problem's references (MPC tracking); None keeps one. The cost object
        is not changed."""
        self.cost_data.set_reference(x_ref, u_ref)

    @property
    def x_ref(self) -> np.ndarray:
        """State references (N+1, nx) of this problem (a copy)."""
        return self.cost_data.x_ref.copy()

    @property
    def u_ref(self) -> np.ndarray:
        """Input references (N, nu) of this problem (a copy)."""
        return self.cost_data.u_ref.copy()

    def data_of(self, constraint):
        """The :class:`~superr.constraints.ConstraintData` of one of this problem's constraints."""
        for c, d in zip(self.constraints, self.constraint_data, strict=True):
            if c is constraint:
                return d
        names = [c.name for c in self.constraints]
        raise InputError("constraint", f"one of the problem's constraints {names}",
                         f"{getattr(constraint, 'name', type(constraint).__name__)} "
                         "(not in the problem)")

    def set_prediction(self, constraint, centers) -> None:
        """Predicted centres (N+1, dim) [m] of a moving constraint of this problem (an
        obstacle) for the solves that follow; None goes back to the constraint's own."""
        d = self.data_of(constraint)
        if not hasattr(constraint, "centers"):
            raise InputError("constraint", "a constraint with a centre (sphere or cylinder)",
                             type(constraint).__name__)
        if centers is None:
            d.prediction = None
            return
        c = self._array("centers", centers)
        if c.shape != (self.N + 1, constraint.ne) or not np.all(np.isfinite(c)):
            raise ShapeError("centers", f"finite, shape ({self.N + 1}, {constraint.ne})",
                             str(c.shape))
        d.prediction = c.copy()

    def predicted_centers(self, constraint) -> np.ndarray:
        """Centres (N+1, dim) [m] the last solve planned around, knot by knot (a copy)."""
        return np.array(constraint.centers(self.data_of(constraint), np.arange(self.N + 1)))

    def begin_solve(self) -> None:
        """Forget what sources set for the previous solve (per-solve predictions)."""
        for d in self.constraint_data:
            d.solve_prediction = None

    # -- evaluation --------------------------------------------------------------------------
    def rollout(self, x0, us, p=None) -> np.ndarray:
        """States (N+1, nx) from ``x0`` under ``us`` (open loop)."""
        m = self.model
        p = self.check_p(p)
        x0 = as_vector("x0", x0, m.nx)
        us = self._array("us", us)
        if us.shape != (self.N, m.nu):
            raise ShapeError("us", f"shape ({self.N}, {m.nu})", str(us.shape))
        xs = np.empty((self.N + 1, m.nx))
        xs[0] = x0
        d = self.bdata.knots[0]
        for k in range(self.N):
            m.calc(d, xs[k], us[k], p)
            xs[k + 1] = d.xnext
        return xs

    def evaluate_constraints(self, xs, us) -> list[ConstraintValues]:
        """Every constraint's :class:`~superr.constraints.ConstraintValues` at its knots."""
        return [evaluate(d, xs[ks], None if ku is None else us[ku])
                for evaluate, d, ks, ku in self._evaluations()]

    def _evaluations(self) -> list:
        """Per constraint ``(evaluate, data, state knots, input knots or None)``: the knots
        as a slice when they are consecutive (a view of the trajectory instead of a gather:
        the same values), else the index array; made once (a constraint's knots are fixed
        when the problem is built)."""
        out = self._evaluation_plan
        if out is None:
            out = self._evaluation_plan = []
            for c, d in zip(self.constraints, self.constraint_data, strict=True):
                k = d.knots
                ks = (slice(int(k[0]), int(k[-1]) + 1) if k.size and np.array_equal(
                    k, np.arange(k[0], k[-1] + 1)) else k)
                out.append((c.evaluate, d, ks, ks if c.uses_input else None))
        return out

    def linearize(self, xs, us, p) -> ProblemLinearization:
        """Dynamics, cost and constraints linearised at ``(xs, us, p)``; arrays the caller owns."""
        m, N, fresh = self.model, self.N, self._fresh
        ue = us.take(self._ext_rows, axis=0)  # the last input repeated; rows :N are lin.us
        # a model that writes every entry fills new arrays, the linearisation's; any other
        # fills the problem's buffers, copied (rows 0..N-1 for the QP, row N for the tail)
        b = self.bdata if fresh is None else _Fresh(fresh)
        m.calc_diff_batch(b, xs, ue, p)  # one call, vectorised models pay ~nothing for row N
        xn, Fx, Fu, Fp = ((b.xnext.copy(), b.Fx.copy(), b.Fu.copy(), b.Fp.copy())
                          if fresh is None else (b.xnext, b.Fx, b.Fu, b.Fp))
        gaps = m.state.difference_batch(xs[1:], xn[:N])
        gx, gu, Hxx, Huu = self.cost.quadratic(self.cost_data, xs, us)
        # the fields in order (positional: a third of the keywords' cost)
        return ProblemLinearization(xs.copy(), ue[:N], p.copy(), Fx[:N], Fu[:N], Fp[:N], gaps,
                                    gx, gu, Hxx, Huu, self.evaluate_constraints(xs, us),
                                    (xn[N], Fx[N], Fu[N]))

    def cost_value(self, xs, us) -> float:
        """The cost ``J`` of a trajectory (eq. 29) with this problem's references."""
        return self.cost.value(self.cost_data, xs, us)

    def defects(self, xs, us, p) -> np.ndarray:
        """Dynamics gaps ``f(x_k, u_k, p) ⊖ x_{k+1}`` (N, ndx) of a trajectory."""
        b = self._bN
        self.model.calc_batch(b, xs[:-1], us, p)
        return self.model.state.difference_batch(xs[1:], b.xnext)

    def violation(self, xs, us, p) -> float:
        """Largest deterministic constraint violation or dynamics gap of a trajectory."""
        return max(self.max_violation(xs, us),
                   float(np.max(np.abs(self.defects(xs, us, p)), initial=0.0)))

    def violation_at(self, lin: ProblemLinearization) -> float:
        """:meth:`violation` of the trajectory a linearisation was made at, from its gaps and
        constraint values (nothing evaluated again)."""
        v = [float(_max(cv.g, axis=None, initial=0.0)) for cv in lin.cons]
        return max(max(v, default=0.0), float(_max(np.abs(lin.gaps), axis=None, initial=0.0)))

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
        m, S = self.model, self.model.state
        j, j1, a, ju = self._shift_indices(float(fraction))
        if lin is not None and lin.tail is not None:
            fused = getattr(S, "shift_batch", None)  # the composition below in one call
            out = (None if fused is None else
                   fused(xs, lin.tail, lin.xs[-1], us[-1] - lin.us[-1], j, j1, a))
            if out is not None:
                return out, (us.copy() if ju is None else us[ju])
            f, Fx, Fu = lin.tail  # one-row stacks: the batch kernels' hot path
            dx = Fx @ S.difference_batch(lin.xs[-1:], xs[-1:])[0] + Fu @ (us[-1] - lin.us[-1])
            last = S.integrate_batch(f[None], dx[None])
        else:
            m.calc_batch(self._b1, xs[-1:], us[-1:], p)
            last = self._b1.xnext
        ext = np.concatenate((xs, last))
        return S.interpolate_batch(ext, j, j1, a), (us.copy() if ju is None else us[ju])

    def _shift_indices(self, fraction: float):
        """``(j, j + 1, weights (N+1, 1), input indices)`` of a shift by ``fraction``, made
        once per fraction (the MPC shifts by the same one every step)."""
        out = self._shift_index.get(fraction)
        if out is None:
            N = self.N
            i = np.arange(N + 1) + fraction
            j = np.minimum(np.floor(i + 1e-12).astype(int), N)
            ju = np.minimum(np.floor(np.arange(N) + fraction + 1e-12).astype(int), N - 1)
            if len(self._shift_index) > 16:
                self._shift_index.clear()
            if np.array_equal(ju, np.arange(N)):  # inputs held in place: a plain copy
                ju = None
            out = self._shift_index[fraction] = (j, j + 1, (i - j)[:, None], ju)
        return out

    def __repr__(self):
        return (f"ShootingProblem({self.model!r}, N={self.N}, "
                f"constraints={[c.name for c in self.constraints]})")
