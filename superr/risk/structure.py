"""The rows' joint Gaussian across knots: every source as a linear map of one random vector.

Per-knot covariances ``Σ^x_k``, ``Σ^u_k`` give each row's σ but not how the rows at two
knots move together, which Hunter's bound needs (:mod:`superr.risk.bounds`). Each source of
the paper is linear in one random vector ``ξ ~ N(0, I)`` over the whole horizon, a
*factor* ``δx_k = L^x_k ξ``, ``δu_k = L^u_k ξ``, ``δc_k = L^e_k ξ`` (``L L^T`` is the
source's own contribution):

- :class:`~superr.uncertainty.StateEstimate`: ``L^x_k = Ψ_k Σ_0^{1/2}`` (closed loop: the
  closed-loop Ψ, and ``L^u_k = K_k L^x_k``);
- :class:`~superr.uncertainty.Parameters`: ``L^x_k = Π_k Σ_p^{1/2}``, ``L^u_k = Θ_k Σ_p^{1/2}``;
- :class:`~superr.uncertainty.JointEstimate`: ``[Ψ_k, Π_k] J^{1/2}`` with ``J`` the joint
  covariance (the cross term included), ``L^u_k = [0, Θ_k] J^{1/2}``;
- :class:`~superr.uncertainty.ProcessNoise`: ``ξ = (w_0, …, w_{N−1})``, ``L^x_{k+1} = Φ_k
  L^x_k + E_k`` (``Φ_k = F_{x,k}``, or ``F_{x,k} + F_{u,k} K_k`` closed loop; ``E_k`` puts
  ``Σ_Q^{1/2}`` in block k): ``δx_l = Φ(l, k) δx_k +`` later noise;
- :class:`~superr.uncertainty.ObstacleEstimate` in fixed mode with one covariance: the
  centre error is one draw, ``L^e_k = Σ_j^{1/2}`` at every knot.

A row ``a`` at knot k then has the loading ``v_a = G^x_a L^x_k + G^u_a L^u_k + G^e_a L^e_k``
(sources side by side: they are independent) and ``Cov(z_a, z_b) = v_a · v_b``. A source
whose cross-knot structure is not known (a user's plugin, a tracked obstacle, a subclass
that overrides ``contribute``) adds its per-row variance ``u_a`` only; a pair that both
rows take from such sources gets the least covariance it allows, ``v_a · v_b − √(u_a u_b)``
(Cauchy–Schwarz), so Hunter's bound falls back towards Boole's for the rows it affects. A
plugin can give its factor by a method ``knot_factor(ctx, data) -> Factor``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..sensitivity import propagate
from ..tightening import row_variance
from ..uncertainty import JointEstimate, ObstacleEstimate, Parameters, ProcessNoise, StateEstimate
from ..uncertainty.base import PropagationContext


@dataclass
class Factor:
    """One source as ``δx_k = Lx[k] ξ``, ``δu_k = Lu[k] ξ``, ``δc_k = Le[c][k] ξ``, ξ ~ N(0, I)."""

    Lx: np.ndarray | None = None        # (N+1, ndx, r)
    Lu: np.ndarray | None = None        # (N, nu, r)
    Le: dict = field(default_factory=dict)  # constraint -> (N+1, ne, r)


def root(S: np.ndarray) -> np.ndarray:
    """``R`` (n, r) with ``R Rᵀ = S`` for a PSD ``S`` (eigenvectors of its positive part)."""
    S = np.atleast_2d(np.asarray(S, dtype=float))
    lam, U = np.linalg.eigh(0.5 * (S + S.T))
    keep = lam > 1e-14 * max(float(lam.max(initial=0.0)), 1e-300)
    return U[:, keep] * np.sqrt(lam[keep])


def _is(source, cls) -> bool:
    return type(source).contribute is cls.contribute


def _noise(ctx: PropagationContext, src, S) -> Factor:
    R = root(S)
    N, n, r = ctx.N, ctx.Fx.shape[1], R.shape[1]
    B = np.zeros((N, n, N * r))
    for k in range(N):
        B[k, :, k * r:(k + 1) * r] = R
    if not src.propagate:  # the paper's k Σ^Q: δx_k = w_0 + … + w_{k−1}
        return Factor(Lx=np.concatenate([np.zeros((1, n, N * r)), np.cumsum(B, axis=0)]))
    if src.closed_loop and ctx.K is not None:
        G, Gu = propagate(ctx.Fx, B, Fu=ctx.Fu, K=ctx.K)
        return Factor(Lx=G, Lu=Gu)
    return Factor(Lx=propagate(ctx.Fx, B)[0])


def source_factor(ctx: PropagationContext, b) -> Factor | None:
    """The :class:`Factor` of a bound source at ``ctx``, or None when its cross-knot
    structure is not known."""
    s, d = b.source, b.data
    hook = getattr(s, "knot_factor", None)
    if callable(hook):
        return hook(ctx, d)
    if _is(s, StateEstimate):
        R = root(d.Sigma)
        if s.closed_loop and ctx.K is not None:
            G, Gu = propagate(ctx.Fx, None, Fu=ctx.Fu, K=ctx.K, initial=np.eye(ctx.Fx.shape[1]))
            return Factor(Lx=G @ R, Lu=Gu @ R)
        return Factor(Lx=ctx.psi() @ R)
    if _is(s, Parameters):
        R = root(d.Sigma)
        Pi, Theta = ctx.pi_theta()
        return Factor(Lx=Pi @ R, Lu=Theta @ R)
    if _is(s, JointEstimate):
        n = d.Sx0.shape[0]
        R = root(np.block([[d.Sx0, d.Sxp], [d.Sxp.T, d.Sp]]))
        Pi, Theta = ctx.pi_theta()
        return Factor(Lx=ctx.psi() @ R[:n] + Pi @ R[n:], Lu=Theta @ R[n:])
    if _is(s, ProcessNoise):
        return _noise(ctx, s, d.Sigma)
    if _is(s, ObstacleEstimate) and s.tracker is None and d.covs is not None \
            and np.all(d.covs == d.covs[0]):
        R = root(d.covs[0])
        return Factor(Le={s.constraint: np.broadcast_to(R, (len(d.covs),) + R.shape)})
    return None


@dataclass
class GroupRows:
    """The rows of one budget group (flattened as the allocation flattens them): known
    loadings ``V`` (R, r), variance from sources without cross-knot structure ``u`` (R,),
    the rows' σ ``sigma`` (R,), the knot of each row ``knot`` (R,) and the (K_c, m_c)
    of each constraint in order ``shapes``."""

    V: np.ndarray
    u: np.ndarray
    sigma: np.ndarray
    knot: np.ndarray
    shapes: list = field(default_factory=list)

    def correlation(self, idx) -> np.ndarray:
        """Correlations (n, n) of rows ``idx`` (σ > 0), pairs with an unknown share at
        their least value (zero diagonal)."""
        V, su, s = self.V[idx], np.sqrt(self.u[idx]), self.sigma[idx]
        C = V @ V.T - np.outer(su, su)
        rho = np.clip(C / np.outer(s, s), -1.0, 1.0)
        np.fill_diagonal(rho, 0.0)
        return rho


def _rank(f: Factor) -> int:
    """The length r of a factor's random vector (0: it has no arrays)."""
    for a in (f.Lx, f.Lu, *f.Le.values()):
        if a is not None:
            return a.shape[-1]
    return 0


def _loading(cv, ks, con, factors, width):
    """Loadings (K, m, width) of one constraint's rows on the factors side by side."""
    K, m = cv.g.shape
    V = np.zeros((K, m, width))
    at = 0
    for f in factors:
        r = _rank(f)
        if f.Lx is not None and cv.Gx is not None:
            V[..., at:at + r] += np.matmul(cv.Gx, f.Lx[ks])
        if f.Lu is not None and cv.Gu is not None:
            V[..., at:at + r] += np.matmul(cv.Gu, f.Lu[ks])
        if con in f.Le and cv.Ge is not None:
            V[..., at:at + r] += np.matmul(cv.Ge, f.Le[con][ks])
        at += r
    return V


def _unknown_variance(cv, ks, con, contributions):
    u = np.zeros(cv.g.shape)
    for c in contributions:
        if c.Sx is not None and cv.Gx is not None:
            u += row_variance(cv.Gx, c.Sx[ks])
        if c.Su is not None and cv.Gu is not None:
            u += row_variance(cv.Gu, c.Su[ks])
        if con in c.Se and cv.Ge is not None:
            u += row_variance(cv.Ge, c.Se[con][ks])
    return np.maximum(u, 0.0)


def group_rows(problem, lin, K, bound, contributions, groups):
    """``(one GroupRows per group, names of the sources without cross-knot structure)`` at
    the linearisation ``lin`` with gains ``K`` (None: open loop); ``contributions`` are
    the bound sources' own, in order (a plan's ``contributions.values()``)."""
    ctx = PropagationContext(problem, lin.xs, lin.us, lin.p, lin.Fx, lin.Fu, lin.Fp, K,
                             t0=problem.t0)
    factors, unknown, names = [], [], []
    for b, c in zip(bound, contributions, strict=True):
        f = source_factor(ctx, b)
        if f is None:
            unknown.append(c)
            names.append(b.name)
        else:
            factors.append(f)
    factors = [f for f in factors if _rank(f)]
    width = sum(_rank(f) for f in factors)
    out = []
    for grp in groups:
        Vs, us, kn, shapes = [], [], [], []
        for i in grp.index:
            cv, ks, con = lin.cons[i], np.asarray(problem.knots[i]), problem.constraints[i]
            Vs.append(_loading(cv, ks, con, factors, width).reshape(-1, width))
            us.append(_unknown_variance(cv, ks, con, unknown).ravel())
            kn.append(np.repeat(ks, cv.g.shape[1]))
            shapes.append(cv.g.shape)
        V = np.concatenate(Vs) if Vs else np.zeros((0, width))
        u = np.concatenate(us) if us else np.zeros(0)
        out.append(GroupRows(V, u, np.sqrt(np.sum(V * V, axis=1) + u),
                             np.concatenate(kn) if kn else np.zeros(0, int), shapes))
    return out, names
