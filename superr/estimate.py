"""The estimate an estimator hands to the planner at one instant (:class:`Estimate`)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class Estimate:
    """What an estimator hands to the planner at one instant.

    Attributes
    ----------
    x : (nx,) state mean.
    Sx : (ndx, ndx) state covariance in the tangent space.
    p : (npar,) parameter mean.
    Sp : (npar, npar) parameter covariance.
    t : time stamp [s].
    obstacles : optional per-obstacle estimates (used by obstacle sources).
    Sxp : (ndx, npar) cross-covariance of the state and parameter errors (a joint filter's;
        read by :class:`~superr.uncertainty.JointEstimate`), or None.
    """

    x: np.ndarray
    Sx: np.ndarray | None = None
    p: np.ndarray | None = None
    Sp: np.ndarray | None = None
    t: float = 0.0
    obstacles: dict = field(default_factory=dict)
    Sxp: np.ndarray | None = None
