"""The three sources of the paper's Sec. IV: state estimate, parameters, process noise."""

from __future__ import annotations

import numpy as np

from ..exceptions import InputError
from ..sensitivity import accumulate_noise, propagate_noise, sandwich
from ..types import as_covariance
from .base import Contribution, PropagationContext, UncertaintySource, register_source


class _CovSource(UncertaintySource):
    _dim_attr = "ndx"
    _arg = "Sigma"

    def __init__(self, Sigma):
        self._raw = Sigma
        self.Sigma = None if np.isscalar(Sigma) else as_covariance(self._arg, Sigma,
                                                                   np.shape(Sigma)[0])

    def validate(self, problem):
        n = getattr(problem.model, self._dim_attr)
        self.Sigma = as_covariance(self._arg, self._raw if self.Sigma is None else self.Sigma, n)

    def _cov(self, ctx):
        if self.Sigma is None or self.Sigma.shape[0] != getattr(ctx.problem.model, self._dim_attr):
            self.validate(ctx.problem)
        return self.Sigma

    def __repr__(self):
        return f"{type(self).__name__}({self._arg} diag={np.round(np.diag(self.Sigma), 8).tolist() if self.Sigma is not None else self._raw})"


@register_source(name="state_estimate")
class StateEstimate(_CovSource):
    """Initial state-estimate error: Σ^x_k += Ψ_k Σ^x_0 Ψ_kᵀ (eq. 17, 21).

    ``Sx0`` is (ndx, ndx) in the tangent space (a scalar means ``s I``). In the MPC it is
    replaced each step by the estimator's covariance (``Estimate.Sx``).
    """

    _arg = "Sx0"

    def __init__(self, Sx0):
        super().__init__(Sx0)

    def contribute(self, ctx: PropagationContext) -> Contribution:
        return Contribution(Sx=sandwich(ctx.psi(), self._cov(ctx)))

    def update(self, estimate):
        if estimate.Sx is not None:
            self.Sigma = as_covariance("estimate.Sx", estimate.Sx, np.shape(estimate.Sx)[0])


@register_source(name="parameters")
class Parameters(_CovSource):
    """Parameter error through the closed loop: Σ^x_k += Π Σ^p Πᵀ, Σ^u_k += Θ Σ^p Θᵀ (eq. 20-22)."""

    _dim_attr = "npar"
    _arg = "Sp"

    def __init__(self, Sp):
        super().__init__(Sp)

    def contribute(self, ctx: PropagationContext) -> Contribution:
        S = self._cov(ctx)
        Pi, Theta = ctx.pi_theta()
        return Contribution(Sx=sandwich(Pi, S), Su=sandwich(Theta, S))

    def update(self, estimate):
        if estimate.Sp is not None:
            self.Sigma = as_covariance("estimate.Sp", estimate.Sp, np.shape(estimate.Sp)[0])


@register_source(name="process_noise")
class ProcessNoise(_CovSource):
    """Additive process noise ``w_k ~ N(0, Σ^Q)`` per step.

    ``propagate=True`` (default) carries earlier noise through the dynamics,
    Σ^Q_{k+1} = F_x Σ^Q_k F_xᵀ + Σ^Q (exact for linear systems); ``propagate=False`` is the
    paper's ``k Σ^Q`` (Sec. IV). On the toy (N 20) the two differ by at most 4 %.
    """

    _arg = "SQ"

    def __init__(self, SQ, propagate: bool = True):
        super().__init__(SQ)
        if not isinstance(propagate, bool):
            raise InputError("propagate", "True or False", repr(propagate))
        self.propagate = propagate

    def contribute(self, ctx: PropagationContext) -> Contribution:
        S = self._cov(ctx)
        Sx = propagate_noise(ctx.Fx, S) if self.propagate else accumulate_noise(ctx.N, S)
        return Contribution(Sx=Sx)
