"""The three sources of the paper's Sec. IV: state estimate, parameters, process noise."""

from __future__ import annotations

import weakref

import numpy as np

from ..exceptions import InputError
from ..sensitivity import (
    accumulate_noise,
    cross_covariance,
    paper_covariances,
    propagate,
    propagate_noise,
    sandwich,
)
from ..validation import as_covariance, as_matrix
from .base import (
    BatchKernel,
    Contribution,
    Factor,
    PropagationContext,
    SourceData,
    UncertaintySource,
    covariance_root,
    register_source,
)

_all = np.logical_and.reduce

#: source -> (size, the covariance it had, that covariance checked and sized)
_SIZED: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


class _PaperKernel(BatchKernel):
    """The paper's three sources (open-loop state estimate, parameters, open-loop
    propagated process noise; at most one of each, a second takes its own ``contribute``)
    in one compiled call, :func:`superr.sensitivity.paper_covariances`: the kernels their
    ``contribute`` runs, the same bits. None when the kernels are off or a shape does not
    fit."""

    def contribute_batch(self, ctx, members, whole):
        """The members' contributions in one call (see :class:`BatchKernel`)."""
        which, last, slots, sigma = 0, 0, [], [None] * 5
        for b in members:
            kind = b.source._paper_kind
            if kind & which:
                kind = 0  # a second one: its own contribute
            else:
                which |= kind
                last = kind  # (each of them has a state term)
                sigma[kind] = b.data.Sigma
            slots.append(kind)
        complete = whole and 0 not in slots
        out = paper_covariances(ctx.Fx, ctx.Fu, ctx.Fp, ctx.K, sigma[1], sigma[2], sigma[4],
                                last if complete else 0)
        if out is None:
            return None
        est, (Sxp, Sup), noise, Sx, ok = out[0], out[1] or (None, None), out[2], out[3], out[4]
        cs = [None if not k else Contribution(est) if k == 1 else  # (positional: cheaper)
              Contribution(Sxp, Sup) if k == 2 else Contribution(noise) for k in slots]
        return cs, ((Sx, Sup, ok) if complete else None)


#: the one batched kernel of the three paper sources
PAPER_KERNEL = _PaperKernel()


class _CovSource(UncertaintySource):
    """A source given by one covariance of the model's ``_dim_attr`` dimension."""

    _dim_attr = "ndx"
    _arg = "Sigma"
    _estimate_field = None  # Estimate attribute that replaces the covariance in the MPC

    def __init__(self, Sigma):
        if Sigma is None:
            raise InputError(self._arg, "a covariance (matrix, diagonal or scalar)", "None")
        try:
            raw = np.asarray(Sigma, dtype=float)
        except (TypeError, ValueError):
            raise InputError(self._arg, "a covariance (matrix, diagonal or scalar)",
                             type(Sigma).__name__) from None
        if raw.ndim > 2 or (raw.ndim == 2 and raw.shape[0] != raw.shape[1]):
            raise InputError(self._arg, "a square matrix, a diagonal or a scalar", str(raw.shape))
        # a matrix or diagonal is checked now; a scalar (s·I) once the dimension is known
        self.Sigma = (raw.item() if raw.ndim == 0 else as_covariance(self._arg, raw, raw.shape[0]))
        if raw.ndim == 0:
            as_covariance(self._arg, self.Sigma, 1)

    def create_data(self, problem) -> SourceData:
        """The covariance sized for the problem's model (``data.Sigma``)."""
        data = super().create_data(problem)
        data.n = n = int(getattr(problem.model, self._dim_attr))
        # checked once per value and size (every solve binds its sources again); the cache
        # compares values, so a covariance changed in place is checked again
        # (kept beside the description, which stays untouched: a weak-keyed table)
        kept = _SIZED.get(self)
        S = self.Sigma
        if (kept is None or kept[0] != n or type(S) is not type(kept[1])
                or not (S == kept[1] if type(S) is float
                        else S.shape == kept[1].shape and bool(_all(S == kept[1], axis=None)))):
            kept = (n, S if type(S) is float else np.copy(S), as_covariance(self._arg, S, n))
            _SIZED[self] = kept
        data.Sigma = kept[2].copy()
        return data

    def update(self, data, estimate):
        """The estimate's covariance replaces the prior, if it has one and it is valid."""
        name = self._estimate_field
        S = None if name is None else getattr(estimate, name, None)
        if S is None:
            return
        if getattr(estimate, "checked", False) and getattr(S, "shape", None) == (data.n, data.n):
            data.Sigma = S  # the MPC checked it already
        else:
            data.Sigma = as_covariance(f"estimate.{name}", S, data.n)  # raises before storing

    def __repr__(self):
        S = self.Sigma
        shown = S if np.isscalar(S) else np.round(np.diag(S), 8).tolist()
        return f"{type(self).__name__}({self._arg} diag={shown})"


@register_source(name="state_estimate")
class StateEstimate(_CovSource):
    """Initial state-estimate error: Σ^x_k += Ψ_k Σ^x_0 Ψ_kᵀ (eq. 17, 21).

    ``Sx0`` is (ndx, ndx) in the tangent space (a scalar means ``s I``). In the MPC it is
    replaced each step by the estimator's covariance (``Estimate.Sx``).

    ``closed_loop=False`` (default) is the paper's model: the error propagates open loop,
    through ``F_x`` only (eq. 17). ``closed_loop=True`` propagates it through the feedback
    the controller applies, ``Ψ^{cl}_{k+1} = (F_{x,k} + F_{u,k} K_k) Ψ^{cl}_k`` (the solver's
    gains; :func:`superr.sensitivity.propagate` with ``K``), and adds the inputs' share
    ``Σ^u_k += K_k Ψ^{cl}_k Σ^x_0 Ψ^{cl T}_k K_k^T`` (``K_0 Σ^x_0 K_0^T`` at knot 0).
    Without gains (``K`` None) the two are the same.
    """

    _arg = "Sx0"
    _estimate_field = "Sx"
    _paper_kind = 1  # its bit in PAPER_KERNEL

    def __init__(self, Sx0, closed_loop: bool = False):
        super().__init__(Sx0)
        if not isinstance(closed_loop, bool):
            raise InputError("closed_loop", "True or False", repr(closed_loop))
        self.closed_loop = closed_loop

    def contribute(self, ctx: PropagationContext, data) -> Contribution:
        """Σ^x_k = Ψ_k Σ^x_0 Ψ_kᵀ (closed loop: also Σ^u_k = K_k Ψ_k Σ^x_0 Ψ_kᵀ K_kᵀ)."""
        if self.closed_loop and ctx.K is not None:
            G, Gu = propagate(ctx.Fx, None, Fu=ctx.Fu, K=ctx.K, initial=np.eye(ctx.Fx.shape[1]))
            return Contribution(Sx=sandwich(G, data.Sigma), Su=sandwich(Gu, data.Sigma))
        return Contribution(Sx=ctx.psi_covariance(data.Sigma))

    def knot_factor(self, ctx, data):
        """``Lx_k = Ψ_k Σ_0^{1/2}`` (closed loop: the closed-loop Ψ, ``Lu_k = K_k Lx_k``)."""
        if type(self).contribute is not StateEstimate.contribute:
            return None
        R = covariance_root(data.Sigma)
        if self.closed_loop and ctx.K is not None:
            G, Gu = propagate(ctx.Fx, None, Fu=ctx.Fu, K=ctx.K, initial=np.eye(ctx.Fx.shape[1]))
            return Factor(Lx=G @ R, Lu=Gu @ R)
        return Factor(Lx=ctx.psi() @ R)

    def batch_kernel(self):
        """:data:`PAPER_KERNEL` for the open-loop estimate (its ``contribute`` not
        overridden), else None."""
        return (PAPER_KERNEL if not self.closed_loop
                and type(self).contribute is StateEstimate.contribute else None)


@register_source(name="parameters")
class Parameters(_CovSource):
    """Parameter error through the closed loop: Σ^x_k += Π Σ^p Πᵀ, Σ^u_k += Θ Σ^p Θᵀ (eq. 20-22).

    In the MPC ``Sp`` is replaced each step by the estimate's ``Sp`` when it has one.
    """

    _dim_attr = "npar"
    _arg = "Sp"
    _estimate_field = "Sp"
    _paper_kind = 2  # its bit in PAPER_KERNEL

    def __init__(self, Sp):
        super().__init__(Sp)

    def contribute(self, ctx: PropagationContext, data) -> Contribution:
        """Σ^x_k = Π_k Σ^p Π_kᵀ and Σ^u_k = Θ_k Σ^p Θ_kᵀ."""
        return Contribution(*ctx.pi_theta_covariance(data.Sigma))

    def knot_factor(self, ctx, data):
        """``Lx_k = Π_k Σ_p^{1/2}``, ``Lu_k = Θ_k Σ_p^{1/2}``: one parameter draw."""
        if type(self).contribute is not Parameters.contribute:
            return None
        R = covariance_root(data.Sigma)
        Pi, Theta = ctx.pi_theta()
        return Factor(Lx=Pi @ R, Lu=Theta @ R)

    def batch_kernel(self):
        """:data:`PAPER_KERNEL` (its ``contribute`` not overridden), else None."""
        return PAPER_KERNEL if type(self).contribute is Parameters.contribute else None


@register_source(name="process_noise")
class ProcessNoise(_CovSource):
    """Additive process noise ``w_k ~ N(0, Σ^Q)`` per step.

    ``propagate=True`` (default) carries earlier noise through the dynamics,
    Σ^Q_{k+1} = F_x Σ^Q_k F_xᵀ + Σ^Q (exact for linear systems); ``propagate=False`` is the
    paper's ``k Σ^Q`` (Sec. IV). On the toy (N 20) the two differ by at most 4 %.

    ``closed_loop=True`` carries it through the feedback instead,
    Σ^Q_{k+1} = A_k Σ^Q_k A_kᵀ + Σ^Q with ``A_k = F_{x,k} + F_{u,k} K_k``, and adds
    ``Σ^u_k += K_k Σ^Q_k K_kᵀ`` (exact for the linearised closed loop; needs
    ``propagate=True``; without gains it is the open-loop recursion). Default False.
    """

    _arg = "SQ"
    _paper_kind = 4  # its bit in PAPER_KERNEL

    def __init__(self, SQ, propagate: bool = True, closed_loop: bool = False):
        super().__init__(SQ)
        if not isinstance(propagate, bool):
            raise InputError("propagate", "True or False", repr(propagate))
        if not isinstance(closed_loop, bool):
            raise InputError("closed_loop", "True or False", repr(closed_loop))
        if closed_loop and not propagate:
            raise InputError("closed_loop", "False with propagate=False (k Σ^Q has no "
                             "feedback)", "True")
        self.propagate = propagate
        self.closed_loop = closed_loop

    def contribute(self, ctx: PropagationContext, data) -> Contribution:
        """Σ^x_k from the accumulated noise (closed loop: and its Σ^u_k)."""
        S = data.Sigma
        if self.closed_loop and ctx.K is not None:
            A = ctx.Fx + np.matmul(ctx.Fu, ctx.K)
            Sx = propagate_noise(A, S)
            Su = np.matmul(np.matmul(ctx.K, Sx[:-1]), np.swapaxes(ctx.K, 1, 2))
            return Contribution(Sx=Sx, Su=Su)
        Sx = propagate_noise(ctx.Fx, S) if self.propagate else accumulate_noise(ctx.N, S)
        return Contribution(Sx=Sx)

    def knot_factor(self, ctx, data):
        """``ξ = (w_0, …, w_{N−1})``: ``Lx_{k+1} = A_k Lx_k + E_k`` (``A_k = F_{x,k}``, or
        ``F_{x,k} + F_{u,k} K_k`` closed loop with ``Lu_k = K_k Lx_k``; ``E_k`` is
        ``Σ_Q^{1/2}`` in block k), so ``δx_l = Φ(l, k) δx_k +`` later noise; the paper's
        ``k Σ^Q`` is ``δx_k = w_0 + … + w_{k−1}``."""
        if type(self).contribute is not ProcessNoise.contribute:
            return None
        R = covariance_root(data.Sigma)
        N, n, r = ctx.N, ctx.Fx.shape[1], R.shape[1]
        B = np.zeros((N, n, N * r))
        for k in range(N):
            B[k, :, k * r:(k + 1) * r] = R
        if not self.propagate:
            return Factor(Lx=np.concatenate([np.zeros((1, n, N * r)), np.cumsum(B, axis=0)]))
        if self.closed_loop and ctx.K is not None:
            G, Gu = propagate(ctx.Fx, B, Fu=ctx.Fu, K=ctx.K)
            return Factor(Lx=G, Lu=Gu)
        return Factor(Lx=propagate(ctx.Fx, B)[0])

    def batch_kernel(self):
        """:data:`PAPER_KERNEL` for the open-loop propagated noise (its ``contribute`` not
        overridden), else None."""
        return (PAPER_KERNEL if self.propagate and not self.closed_loop
                and type(self).contribute is ProcessNoise.contribute else None)


@register_source(name="joint_estimate")
class JointEstimate(UncertaintySource):
    """Correlated state and parameter errors, as a joint state-parameter filter reports them.

    The state error ``δx_0`` and parameter error ``δp`` have the joint covariance
    ``[[Σ^x_0, Σ^{xp}], [Σ^{px}, Σ^p]]``; then ``δx_k = Ψ_k δx_0 + Π_k δp`` gives

    .. math::  \\Sigma^x_k = \\Psi_k \\Sigma^x_0 \\Psi_k^T + \\Pi_k \\Sigma^p \\Pi_k^T
               + \\Psi_k \\Sigma^{xp} \\Pi_k^T + \\Pi_k \\Sigma^{px} \\Psi_k^T,\\quad
               \\Sigma^u_k = \\Theta_k \\Sigma^p \\Theta_k^T

    (:func:`superr.sensitivity.cross_covariance`). It replaces :class:`StateEstimate` and
    :class:`Parameters` (use it instead of both, not beside them); with ``Sxp`` None (zero)
    it is exactly their sum. In the MPC each step's ``Estimate.Sx``, ``Sp`` and ``Sxp``
    replace the priors when given (:class:`~superr.estimation.JointUKF` hands all three).

    Parameters
    ----------
    Sx0 : (ndx, ndx) state covariance (tangent space; a diagonal or scalar too).
    Sp : (npar, npar) parameter covariance (a diagonal or scalar too).
    Sxp : (ndx, npar) cross-covariance Cov(δx_0, δp), or None (zero).
    """

    def __init__(self, Sx0, Sp, Sxp=None):
        for name, S in (("Sx0", Sx0), ("Sp", Sp)):
            if S is None:
                raise InputError(name, "a covariance (matrix, diagonal or scalar)", "None")
            if np.ndim(S) in (1, 2):  # (a scalar is checked once the dimension is known)
                as_covariance(name, S, np.shape(S)[0])
        self.Sx0, self.Sp = Sx0, Sp
        self.Sxp = None if Sxp is None else np.array(Sxp, dtype=float)

    @staticmethod
    def _joint(Sx, Sp, Sxp, prefix=""):
        """The three blocks, checked: one PSD joint covariance (else an error naming it)."""
        n, m = Sx.shape[0], Sp.shape[0]
        Sxp = np.zeros((n, m)) if Sxp is None else as_matrix(prefix + "Sxp", Sxp, (n, m))
        J = np.block([[Sx, Sxp], [Sxp.T, Sp]])
        as_covariance(f"[[{prefix}Sx, {prefix}Sxp], [{prefix}Sxpᵀ, {prefix}Sp]]", J, n + m)
        return Sxp

    def create_data(self, problem) -> SourceData:
        """The three blocks sized for the problem's model (``data.Sx0``, ``Sp``, ``Sxp``)."""
        data = super().create_data(problem)
        m = problem.model
        data.Sx0 = as_covariance("Sx0", self.Sx0, m.ndx)
        data.Sp = as_covariance("Sp", self.Sp, m.npar)
        data.Sxp = self._joint(data.Sx0, data.Sp, self.Sxp)
        return data

    def update(self, data, estimate):
        """The estimate's ``Sx``, ``Sp`` and ``Sxp`` replace the priors (checked together
        before any is stored)."""
        Sx = getattr(estimate, "Sx", None)
        Sp = getattr(estimate, "Sp", None)
        Sxp = getattr(estimate, "Sxp", None)
        if Sx is None and Sp is None and Sxp is None:
            return
        Sx = data.Sx0 if Sx is None else as_covariance("estimate.Sx", Sx, data.Sx0.shape[0])
        Sp = data.Sp if Sp is None else as_covariance("estimate.Sp", Sp, data.Sp.shape[0])
        Sxp = self._joint(Sx, Sp, data.Sxp if Sxp is None else Sxp, "estimate.")
        data.Sx0, data.Sp, data.Sxp = Sx, Sp, Sxp

    def contribute(self, ctx: PropagationContext, data) -> Contribution:
        """Σ^x_k with the cross term, Σ^u_k = Θ_k Σ^p Θ_kᵀ."""
        Sx, Su = ctx.pi_theta_covariance(data.Sp)
        Sx = Sx + ctx.psi_covariance(data.Sx0)
        if np.any(data.Sxp):
            Sx = Sx + cross_covariance(ctx.psi(), ctx.pi_theta()[0], data.Sxp)
        return Contribution(Sx=Sx, Su=Su)

    def knot_factor(self, ctx, data):
        """``Lx_k = [Ψ_k, Π_k] J^{1/2}``, ``Lu_k = [0, Θ_k] J^{1/2}`` with ``J`` the joint
        covariance (the cross term included)."""
        if type(self).contribute is not JointEstimate.contribute:
            return None
        n = data.Sx0.shape[0]
        R = covariance_root(np.block([[data.Sx0, data.Sxp], [data.Sxp.T, data.Sp]]))
        Pi, Theta = ctx.pi_theta()
        return Factor(Lx=ctx.psi() @ R[:n] + Pi @ R[n:], Lu=Theta @ R[n:])

    def __repr__(self):
        return f"JointEstimate(cross={'none' if self.Sxp is None else np.shape(self.Sxp)})"
