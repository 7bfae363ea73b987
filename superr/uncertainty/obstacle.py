"""Obstacle-localisation uncertainty: the Σ_j of eq. 27 for an uncertain obstacle centre.

An :class:`ObstacleEstimate` is attached to one constraint with ``ne`` exogenous variables
(the centre of a :class:`~superr.constraints.SphereObstacle` or
:class:`~superr.constraints.CylinderWall`). Before each solve it sets that solve's predicted
centres along the horizon (in the problem's data of the constraint, never on the constraint
itself: the next solve starts without them) and, in :meth:`~ObstacleEstimate.contribute`,
hands the tightening the centre covariances ``Σ_j,k`` (N+1, ne, ne); the constraint's ``Ge``
turns them into ``âᵀ Σ_j,k â``, which adds to the robot's ``âᵀ Σ_i,k â`` from Σ^x (eq. 27).

Two modes:

- **tracked**: a tracker with ``predict_horizon(N, dt) -> (centres (N+1, d), covs (N+1, d, d))``
  (:class:`~superr.estimation.ObstacleTracker`, constant velocity). The tracker must be
  current at the MPC time (the experiments update it right before each step); its
  coordinates ``axes`` are projected onto the constraint's ``ne`` (default: all of them, or
  x-y of a 3-D tracker for a 2-D constraint such as a vertical cylinder).
- **fixed**: ``covs`` (ne, ne) or (N+1, ne, ne) and optionally ``centers`` (ne,) or
  (N+1, ne): a static obstacle known with a covariance. Without ``centers`` the constraint
  keeps its own centre (and velocity).

Several obstacles are several sources, one per constraint.
"""

from __future__ import annotations

import numpy as np

from ..constraints.base import ConstraintAbstract
from ..exceptions import CovarianceError, InputError, ShapeError
from ..validation import as_covariance
from .base import (
    Contribution,
    Factor,
    PropagationContext,
    UncertaintySource,
    covariance_root,
    register_source,
)


def _stacked_covariance(name: str, value, n: int, ne: int) -> np.ndarray:
    """``value`` as (n, ne, ne) symmetric PSD covariances (one (ne, ne) is broadcast)."""
    a = np.asarray(value, dtype=float)
    if a.ndim < 3:
        return np.broadcast_to(as_covariance(name, value, ne), (n, ne, ne))
    if a.shape != (n, ne, ne):
        raise ShapeError(name, f"shape ({ne}, {ne}) or ({n}, {ne}, {ne})", str(a.shape))
    if not np.all(np.isfinite(a)):
        raise InputError(name, "finite values", "NaN or inf")
    scale = max(1.0, float(np.max(np.abs(a))))
    if not np.allclose(a, a.transpose(0, 2, 1), rtol=1e-9, atol=1e-12 * scale):
        raise CovarianceError(name, "symmetric matrices", "an asymmetric one")
    a = 0.5 * (a + a.transpose(0, 2, 1))
    lam = np.linalg.eigvalsh(a)[:, 0]
    if np.any(lam < -1e-10 * scale):
        k = int(np.argmin(lam))
        raise CovarianceError(name, "positive semi-definite matrices",
                              f"smallest eigenvalue {lam[k]:.3g} at knot {k}")
    return a


@register_source(name="obstacle_estimate")
class ObstacleEstimate(UncertaintySource):
    """Uncertain centre of one obstacle constraint, tracked or fixed (eq. 27's Σ_j).

    Parameters
    ----------
    constraint : the :class:`~superr.constraints.SphereObstacle` /
        :class:`~superr.constraints.CylinderWall` (any constraint with ``ne > 0``) whose
        centre is uncertain; it must be one of the problem's constraints.
    tracker : object with ``predict_horizon(N, dt)`` returning predicted positions
        (N+1, d) [m] and covariances (N+1, d, d) [m²], e.g.
        :class:`~superr.estimation.ObstacleTracker`. None: fixed mode.
    centers : fixed mode only: (ne,) or (N+1, ne) centre(s) [m]; None keeps the
        constraint's own.
    covs : fixed mode only (required): (ne, ne) or (N+1, ne, ne) centre covariance(s) [m²];
        a scalar ``s`` means ``s I``.
    axes : tracker coordinates that map to the constraint's centre (``ne`` indices);
        default all of them when ``d == ne``, and ``(0, 1)`` (x-y) for a 2-D constraint and
        a 3-D tracker.
    """

    def __init__(self, constraint, tracker=None, *, centers=None, covs=None, axes=None):
        if not isinstance(constraint, ConstraintAbstract):
            raise InputError("constraint", "a superr constraint", type(constraint).__name__)
        ne = int(getattr(constraint, "ne", 0))
        if ne < 1:
            raise InputError("constraint", "a constraint with an uncertain centre (ne > 0)",
                             f"{constraint.name} with ne={ne}")
        self.constraint, self.ne, self.tracker = constraint, ne, tracker
        # instance label: per-source contributions of several obstacles stay apart
        self.name = f"obstacle_estimate[{constraint.name}]"
        can_move = hasattr(constraint, "centers")
        if tracker is not None:
            if centers is not None or covs is not None:
                raise InputError("centers/covs", "None when a tracker is given",
                                 "fixed values as well")
            if not callable(getattr(tracker, "predict_horizon", None)):
                raise InputError("tracker", "an object with predict_horizon(N, dt)",
                                 type(tracker).__name__)
            if not can_move:
                raise InputError("constraint", "a constraint with a moving centre (a sphere "
                                 "or cylinder)", type(constraint).__name__)
            d = getattr(tracker, "dim", None)
            self.axes = self._check_axes(axes, d)
        else:
            if covs is None:
                raise InputError("covs", f"({ne}, {ne}) or (N+1, {ne}, {ne}) covariance(s) "
                                 "when no tracker is given", "None")
            if axes is not None:
                raise InputError("axes", "None without a tracker", repr(axes))
            if centers is not None and not can_move:
                raise InputError("centers", "None for a constraint without a centre",
                                 type(constraint).__name__)
            self.axes = None
            self._check_fixed(centers, covs, None)
        self._raw = (centers, covs)
        self._memo = None  # cache of predict(): a pure function of the tracker's state

    # -- checks ------------------------------------------------------------------------------
    def _check_axes(self, axes, d):
        ne = self.ne
        if axes is None:
            if d is None or d == ne:
                return None
            if d == 3 and ne == 2:
                return np.array([0, 1])
            raise InputError("axes", f"{ne} tracker coordinates for a {d}-D tracker", "None")
        a = np.asarray(axes, dtype=int).ravel()
        if a.size != ne or np.any(a < 0) or (d is not None and np.any(a >= d)) or \
                len(np.unique(a)) != a.size:
            raise InputError("axes", f"{ne} distinct indices below the tracker's dim={d}",
                             repr(axes))
        return a

    def _check_fixed(self, centers, covs, n):
        """Validate fixed centres/covariances; ``n`` = N+1 once known (else any length)."""
        ne = self.ne
        if n is None:  # length unknown before validate(): take it from the arrays
            cv, c0 = np.asarray(covs, dtype=float), np.asarray(
                centers if centers is not None else np.zeros(ne), dtype=float)
            m = cv.shape[0] if cv.ndim == 3 else (c0.shape[0] if c0.ndim == 2 else 1)
        else:
            m = n
        S = _stacked_covariance("covs", covs, m, ne)
        C = None
        if centers is not None:
            c = np.asarray(centers, dtype=float)
            if c.ndim == 1 and c.shape == (ne,):
                C = np.broadcast_to(c, (m, ne))
            elif c.ndim == 2 and c.shape == (m, ne):
                C = c
            else:
                raise ShapeError("centers", f"shape ({ne},) or ({m}, {ne})", str(c.shape))
            if not np.all(np.isfinite(C)):
                raise InputError("centers", "finite values", "NaN or inf")
        return C, S

    def create_data(self, problem):
        """Checks that the constraint is the problem's; fixed centres/covariances for its N."""
        data = super().create_data(problem)
        data.cdata = problem.data_of(self.constraint)
        data.centers = data.covs = None
        if self.tracker is None:
            data.centers, data.covs = self._check_fixed(*self._raw, problem.N + 1)
        return data

    # -- per step ----------------------------------------------------------------------------
    def predict(self, N: int, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """Tracked mode: predicted centres (N+1, ne) [m] and covariances (N+1, ne, ne) [m²]
        at the knots of a horizon ``N`` with spacing ``dt`` [s] from the tracker's time.

        A pure function of the tracker's state: the last answer is memoised, since an
        experiment hook and the MPC may both ask at the same instant."""
        if self.tracker is None:
            raise InputError("tracker", "a tracker (predict is for tracked mode)", "None")
        tr = self.tracker
        key = (N, dt, getattr(tr, "t", None))
        state = (getattr(tr, "mean", None), getattr(tr, "cov", None))
        memo = self._memo
        if (memo is not None and memo[0] == key and state[0] is not None
                and np.array_equal(memo[1], state[0]) and np.array_equal(memo[2], state[1])):
            return memo[3], memo[4]
        centres, covs = tr.predict_horizon(N, dt)
        a = self.axes
        if a is not None:
            centres, covs = centres[:, a], covs[:, a[:, None], a[None, :]]
        if covs.shape != (N + 1, self.ne, self.ne):
            raise ShapeError("tracker.predict_horizon covariances",
                             f"shape ({N + 1}, {self.ne}, {self.ne})", str(covs.shape))
        self._memo = (key, np.copy(state[0]), np.copy(state[1]), centres, covs)
        return centres, covs

    def prepare(self, data, t: float) -> None:
        """Set this solve's predicted centres and covariances (tracked, or fixed centres)."""
        pb = data.problem
        if self.tracker is not None:
            centres, data.covs = self.predict(pb.N, pb.model.dt)
            data.cdata.solve_prediction = centres
        elif data.centers is not None:
            data.cdata.solve_prediction = data.centers

    def contribute(self, ctx: PropagationContext, data) -> Contribution:
        """Σ_j along the horizon for this source's constraint."""
        if data.covs is None or (data.centers is not None
                                 and data.cdata.solve_prediction is None):
            self.prepare(data, ctx.t0)  # used without a prepare: predict now
        return Contribution(Se={self.constraint: data.covs})

    def knot_factor(self, ctx, data):
        """Fixed mode with one covariance: the centre error is one draw,
        ``Le_k = Σ_j^{1/2}`` at every knot; None when tracked or the covariance varies
        (how the centre's errors at two knots relate is not known then)."""
        if (type(self).contribute is not ObstacleEstimate.contribute or self.tracker is not None
                or data.covs is None or not np.all(data.covs == data.covs[0])):
            return None
        R = covariance_root(data.covs[0])
        return Factor(Le={self.constraint: np.broadcast_to(R, (len(data.covs),) + R.shape)})

    def __repr__(self):
        mode = type(self.tracker).__name__ if self.tracker is not None else "fixed"
        return f"ObstacleEstimate({self.constraint.name}, {mode})"
