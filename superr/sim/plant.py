"""The simulated "true" system: sampled true parameters, process noise, input saturation.

The plant integrates the same action-model class as the planner but with the *true*
parameters (drawn per trial) at the control period, clips commands to the actuator limits
and adds process noise ``w ~ N(0, Q)`` in the tangent space after every step.
"""

from __future__ import annotations

import numpy as np

from ..actions.base import ActionModelAbstract
from ..exceptions import InputError
from ..validation import as_covariance, as_vector


class Plant:
    """``x⁺ = f(x, sat(u), p_true) ⊕ w``.

    Parameters
    ----------
    model : action model whose ``dt`` is the control period.
    x0 : initial true state; ``p_true`` : true parameters.
    Q : process-noise covariance per step (ndx, ndx) or None.
    u_min, u_max : actuator limits (None: no saturation).
    rng : ``np.random.Generator`` for the noise.
    """

    def __init__(self, model: ActionModelAbstract, x0, p_true, *, Q=None, u_min=None,
                 u_max=None, rng: np.random.Generator | None = None):
        if not isinstance(model, ActionModelAbstract):
            raise InputError("model", "an ActionModelAbstract", type(model).__name__)
        self.model = model
        self.x = as_vector("x0", x0, model.nx).copy()
        self.p = as_vector("p_true", p_true, model.npar)
        self.Q = None if Q is None else as_covariance("Q", Q, model.ndx)
        self._L = None if self.Q is None else np.linalg.cholesky(self.Q + 1e-18 * np.eye(model.ndx))
        self.u_min = None if u_min is None else as_vector("u_min", u_min, model.nu)
        self.u_max = None if u_max is None else as_vector("u_max", u_max, model.nu)
        if self.Q is not None and rng is None:
            raise InputError("rng", "an np.random.Generator when Q is given", "None")
        self.rng = rng
        self._b = model.create_batch_data(1)
        self.t = 0.0
        self.saturated = False

    def step(self, u) -> np.ndarray:
        """Apply ``u`` for one period; returns the new true state (a copy)."""
        u = np.asarray(u, dtype=float)
        if not np.isfinite(u).all():
            raise InputError("u", "finite inputs", "NaN or inf")
        ua = u
        if self.u_min is not None:
            ua = np.clip(u, self.u_min, self.u_max)
        self.saturated = bool(np.any(ua != u))
        self.model.calc_batch(self._b, self.x[None], ua[None], self.p)
        x = self._b.xnext[0]
        if self._L is not None:
            x = self.model.state.integrate(x, self._L @ self.rng.standard_normal(self.model.ndx))
        self.x = np.array(x, dtype=float)
        self.t += self.model.dt
        return self.x.copy()
