"""The estimate an estimator hands to the planner at one instant (:class:`Estimate`)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class Estimate:
    """What an estimator hands to the planner at one instant (:meth:`superr.MPC.step`).

    Every field but ``x`` may be left out; :meth:`~superr.MPC.step` then keeps what it had:

    Attributes
    ----------
    x
        (nx,) state mean (the MPC plans from it: ``x̂_0``).
    Sx
        (ndx, ndx) state covariance in the tangent space (12 × 12 for the quadrotor), or
        None: the :class:`~superr.uncertainty.StateEstimate` source keeps its last
        covariance (the one it was made with, or the previous estimate's).
    p
        (npar,) parameter mean, or None: the MPC keeps its current parameters (those of the
        last estimate that had them, else those given to :meth:`~superr.MPC.reset`, else the
        model's ``p_nominal``).
    Sp
        (npar, npar) parameter covariance, or None: the
        :class:`~superr.uncertainty.Parameters` source keeps its last covariance.
    t
        The estimate's own time stamp [s], kept for the caller (logs, replays). It is *not*
        the MPC's clock: that is the ``t`` argument of :meth:`~superr.MPC.step` (or one
        ``control_dt`` per step), and nothing in the step reads this field.
    Sxp
        (ndx, npar) cross-covariance of the state and parameter errors (a joint filter's;
        read by :class:`~superr.uncertainty.JointEstimate`), or None.
    obstacles
        Free-form per-obstacle estimates for a source of your own to read in its ``update``
        (see :class:`~superr.uncertainty.UncertaintySource`). No source shipped with superr
        reads it: an :class:`~superr.uncertainty.ObstacleEstimate` takes its centre and
        covariance from its tracker or its fixed values instead.

    A bad field (a wrong shape, a NaN, a covariance that is not positive semi-definite) makes
    that step raise a :class:`~superr.SuperrError` and is not kept.
    """

    x: np.ndarray
    Sx: np.ndarray | None = None
    p: np.ndarray | None = None
    Sp: np.ndarray | None = None
    t: float = 0.0
    obstacles: dict = field(default_factory=dict)
    Sxp: np.ndarray | None = None
