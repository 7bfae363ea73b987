"""The rows' joint Gaussian across knots: every source as a linear map of one random vector.

Per-knot covariances ``Σ^x_k``, ``Σ^u_k`` give each row's σ but not how the rows at two
knots move together, which Hunter's bound needs (:mod:`superr.risk.bounds`). Each source of
the paper is linear in one random vector ``ξ ~ N(0, I)`` over the whole horizon, a
*factor* ``δx_k = L^x_k ξ``, ``δu_k = L^u_k ξ``, ``δc_k = L^e_k ξ`` (``L L^T`` is the
source's own contribution), which it gives through the source contract
(:meth:`~superr.uncertainty.UncertaintySource.knot_factor`, a
:class:`~superr.uncertainty.Factor`; ``Solver.knot_factors`` asks every bound source):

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
plugin gives its own by overriding ``knot_factor``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..tightening import row_variance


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


def _rank(f) -> int:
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


def group_rows(problem, lin, factors, names, contributions, groups):
    """``(one GroupRows per group, names of the sources without cross-knot structure)`` at
    the linearisation ``lin``: ``factors`` are the bound sources' (``Solver.knot_factors``,
    None where not known), ``names`` and ``contributions`` theirs, in the same order (a
    plan's ``contributions.values()``)."""
    known, unknown, missing = [], [], []
    for f, name, c in zip(factors, names, contributions, strict=True):
        if f is None:
            unknown.append(c)
            missing.append(name)
        else:
            known.append(f)
    factors = known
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
    return out, missing
