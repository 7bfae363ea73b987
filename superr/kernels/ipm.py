"""A Riccati-structured primal-dual interior point for the multiple-shooting QP (numba).

The QP of one SQP iteration, written by stage ``k = 0 … N`` with ``w_k = [x_k, v_k]``
(``v_k``: the knot's inputs and slacks, padded to a common width):

.. math::
    \\min \\sum_k \\tfrac12 w_k^T H_k w_k + g_k^T w_k \\quad\\text{s.t.}\\quad
    x_0 = \\hat x_0,\\ x_{k+1} = [A_k\\ B_k]\\, w_k + c_k,\\ D_k w_k \\le d_k .

Mehrotra's predictor-corrector with an infeasible start. Each Newton system is the KKT system
of an equality-constrained LQ problem with Hessians ``H_k + D_kᵀ Σ_k D_k`` (``Σ = λ / t``),
solved by one backward Riccati factorisation (``O(N)``; HPIPM's approach) and two cheap
vector passes (predictor and corrector share the factorisation). The inequality rows are kept
sparse (column indices and values per row): box rows on the inputs cost one entry each.

The stage-wise QP (:class:`superr.qp.stagewise.StageQP`) is copied in by :func:`load_stages`
and :func:`load_rows`; the solve takes named structs (:class:`StageBlocks`,
:class:`Iterate`, :class:`Dims`, :class:`Elimination`, :class:`FactorWork`,
:class:`VectorWork`: numba compiles namedtuples as tuples, indexed by name or position;
the kernels read them by name).
Everything here is allocation-free: the caller owns every array (made once per stage layout
by :mod:`superr.qp.riccati`). There is no NumPy twin: this is a QP solver, checked in the tests
against PIQP's optimum, multipliers and verdicts (no reference kernel to match to rounding).

The factorisation's two products, ``P_{k+1} [A B]`` and ``[A B]ᵀ`` times that, go a row at a
time through :mod:`superr.kernels._rows` (a row's sums held in registers, SLP-vectorised: 31
against 64 µs on the racetrack's N 80 stages), and each solve first compacts the inequality
rows to their non-zeros (:func:`_compact`: an input's box row is declared on every input;
7 % of a QP at N 80). The gains' triangular solves and ``P_k = M_xx + M_xv K_k`` go through
the same row kernels when ``n_x`` is one of their widths (``Dims.xw``; their rows are ``n_x``
wide, and plain loops over 12 or 14 columns are remainders LLVM leaves scalar: the gains took
29 µs on the racetrack's N 80 stages, 24 with the rows, 4 % of a QP). All of these leave the
answers unchanged to the bit on the recorded racetrack QPs and 400 closed-loop steps.

Measured on the racetrack's recorded QPs (N 20, 12 states, 16 kept columns) and not taken,
as slower or no faster per factorisation: HPIPM's square-root Riccati (a 16×16 reverse
Cholesky of ``M``, ``Lᵀ[A B]`` and a lower ``syrk``: 1.7× the time, the Cholesky's short
rows alone 0.6-0.9 µs a stage); products on the lower triangles only (``M``'s and ``P``'s;
1.02-1.15×: flops saved on rows of 12-16 entries do not show, the loops' overhead does); the
parts of :func:`_factor` as separate compiled functions (1.15×: they are inlined in numba's
IR instead); axpy forms for ``P e`` and ``H w`` (1.09-1.18×: the dot products vectorise); rows
passed by index instead of as views (1.00×). At N 80, with the row products: ``P_k``'s update
as a row product (``P``, ``K`` padded to 16 columns; 1.04× per QP: a 4-step reduction and a
larger footprint); ``[A B]ᵀ v`` of the vector passes as one (1 of 25 µs a pass: under 1 % of
a step), and with it ``P v`` (``P`` padded to 16 columns; no faster per QP); row widths of
every multiple of 4 up to 32 (1.05-1.1× per QP: the larger kernel slows the factorisation);
``H w`` of the residuals on ``H``'s diagonal blocks only (1.05× per QP: the loops of variable
length no longer vectorise). With the 12-wide rows: the vector passes' ``P v`` (as ``Pᵀ v``)
and ``Kᵀ v`` as one-row products (1.13× per QP, and not to the bit: ``P v``'s dot products are
vectorised reductions); the predictor's backward pass interleaved with the factorisation,
stage by stage, to the bit (1.05× per QP); ``_scale`` leaving the states' block alone (no
faster). Later, with rounding allowed to move (to 1e-9 of an answer's scale): ``P_k`` as
``M_xx − YᵀY`` with ``Y = L⁻¹ M_vx``, so that ``K_k``'s second triangular solve leaves the
recursion's chain (1.015× per QP); ``M`` started from ``H_k``'s rows by the product instead
of a copy (no faster); ``H_k`` stored as its two blocks, the states' and the rest's (93 KB
less to stream at N 80, ``H w`` on the blocks: 1.04× per QP, and no faster with every cache
evicted before the solve). Of the factorisation's 80 µs on the racetrack's N 80 stages, by
ablation: the two products 42, the gains 18, the rest (``M``, ``Dᵀ Σ D``, the Cholesky
factor) 20. Partial condensing once per QP (HPIPM's) is not a change of rounding here: the
condensed QP's scaling and stopping residuals are not this one's, so it stops elsewhere;
condensing inside each Newton solve does the Riccati recursion's work again in larger blocks.
With the arrays on cache lines (:meth:`superr.qp.riccati._Layout._pack`: 5-7 % of a solve),
measured in separate processes against the same head and not taken, as no gain above the
runs' ±3 % spread at N 80: the corrector reading the predictor's ``P_{k+1} e_{k+1}``; the
complementarity right-hand side, the barrier weights and ``max λ`` computed in the passes
that already read the rows; ``1/t`` once per iterate and each eliminated column's pivot
inverted once per factorisation (multiplications for divisions). Timed on the products
alone: the row products two rows at a time (8 vector accumulators: 1.1× their time), and the
second one without its zero test or over a list of ``[A B]``'s non-zeros (1.14×, 1.2×).
"""

from __future__ import annotations

from collections import namedtuple

import numpy as np

from ._jit import jit as _exact_jit  # no fast-math: the stage-wise load copies, to the bit
from ._rows import WIDTHS, add_rows, add_rows_t, sub_rows, sub_rows_t

# a solver, not a reference twin: reassociation and fused multiply-adds let LLVM vectorise the
# small dot products (NaN/inf semantics kept: no "nnan"/"ninf")
_FAST = {"reassoc", "contract", "nsz", "arcp"}


def jit(fn):
    """:func:`superr.kernels._jit.jit` (the package's on-disk cache) with fast-math
    reassociation."""
    return _exact_jit(fn, fastmath=_FAST)


# status codes returned by ipm_solve
SOLVED, MAX_ITER, FACTOR_FAILED, INFEASIBLE, NOT_FINITE = 0, 1, 2, 3, 4
# row kinds: on kept columns only; one eliminated column among kept ones; a bound on one
NORMAL, COUPLING, BOUND = 0, 1, 2
# a warm start's products λ t are raised to at least CENTRE times their mean (ratios kept)
CENTRE = 0.2
# the robust path's floor of λ t, as a fraction of the stop's per-row gap (ipm_solve)
LIFT = 0.1


@jit
def _weights(qp, el, dims, sig, fw):
    """Per eliminated column ``j`` its weight ``δ_j = H_jj + Σ_bounds σ D²``, and per coupling
    row its effective weight ``σ δ / (δ + σ D_j²)`` (the column's exact elimination: no
    cancellation between the row's and the bounds' large weights)."""
    H, Dc, Dv, nr = qp.H, qp.Dc, qp.Dv, qp.nr
    rtype, rel = el.rtype, el.rel
    nwr = dims.nwr
    dl, sige = fw.dl, fw.sige
    for k in range(H.shape[0]):
        for e in range(H.shape[1] - nwr):
            dl[k, e] = H[k, nwr + e, nwr + e]
        for r in range(nr[k]):
            if rtype[k, r] == BOUND:
                dl[k, Dc[k, r, 0] - nwr] += sig[k, r] * Dv[k, r, 0] * Dv[k, r, 0]
        for r in range(nr[k]):
            if rtype[k, r] == COUPLING:
                a = rel[k, r]
                de = dl[k, Dc[k, r, a] - nwr]
                sa = Dv[k, r, a]
                sige[k, r] = sig[k, r] * de / (de + sig[k, r] * sa * sa)
            else:
                sige[k, r] = sig[k, r]


@_exact_jit(inline=True, fastmath=_FAST)
def _axpy4(D, i, c0, c1, c2, c3, x, n):
    """Rows ``i … i+3`` of ``D`` += ``c_r x`` over the first ``n`` columns (four rows per
    load of ``x``: :func:`_products_wide`)."""
    for j in range(n):
        q = x[j]
        D[i, j] += c0 * q
        D[i + 1, j] += c1 * q
        D[i + 2, j] += c2 * q
        D[i + 3, j] += c3 * q


@jit
def _products_wide(P, AB, M, PAB, nx, nab):
    """``M[:nab, :nab] += [A B]ᵀ P [A B]`` for rows wider than :data:`superr.kernels._rows.
    WIDTHS` (axpy form: the innermost loops run along rows, so LLVM vectorises them; four rows
    at a time share each load; a zero block of ``[A B]`` is skipped)."""
    for i in range(nx):
        for j in range(nab):
            PAB[i, j] = 0.0
    for i in range(0, nx, 4):
        if i + 4 <= nx:
            for m in range(nx):
                _axpy4(PAB, i, P[i, m], P[i + 1, m], P[i + 2, m], P[i + 3, m], AB[m], nab)
        else:
            for r in range(i, nx):
                for m in range(nx):
                    for j in range(nab):
                        PAB[r, j] += P[r, m] * AB[m, j]
    for i in range(0, nab, 4):
        for m in range(nx):
            if i + 4 <= nab:
                a0, a1, a2, a3 = AB[m, i], AB[m, i + 1], AB[m, i + 2], AB[m, i + 3]
                if a0 != 0.0 or a1 != 0.0 or a2 != 0.0 or a3 != 0.0:
                    _axpy4(M, i, a0, a1, a2, a3, PAB[m], nab)
            else:
                for r in range(i, nab):
                    for j in range(nab):
                        M[r, j] += AB[m, r] * PAB[m, j]


@_exact_jit(inline=True, fastmath=_FAST)
def _stage_hessian(qp, el, dims, fw, k):
    """``M = H_k + Dᵀ Σ D + [A B]ᵀ P_{k+1} [A B]`` on the kept columns (``Σ``: the
    weights of :func:`_weights`; an eliminated column's rows by their effective weight)."""
    H, AB, Dc, Dv, Dn, nr = qp.H, qp.AB, qp.Dc, qp.Dv, qp.Dn, qp.nr
    rtype, rel = el.rtype, el.rel
    nx, nab, nwr, W = dims.nx, dims.nab, dims.nwr, dims.rw
    Pm, M, PAB, sige = fw.Pm, fw.M, fw.PAB, fw.sige
    for i in range(nwr):
        for j in range(nwr):
            M[i, j] = H[k, i, j]
    for r in range(nr[k]):  # + Dᵀ Σ D, row by row on its kept non-zeros
        kind = rtype[k, r]
        if kind == BOUND:
            continue
        skip = rel[k, r] if kind == COUPLING else -1
        s = sige[k, r]
        for a in range(Dn[k, r]):  # (stored zeros skipped: box rows keep every input)
            if a == skip or Dv[k, r, a] == 0.0:
                continue
            ia, va = Dc[k, r, a], s * Dv[k, r, a]
            for b in range(Dn[k, r]):
                if b != skip:
                    M[ia, Dc[k, r, b]] += va * Dv[k, r, b]
    if k == H.shape[0] - 1:
        return
    P, A = Pm[k + 1], AB[k]
    if W == 0:
        _products_wide(P, A, M, PAB, nx, nab)
        return
    for i in range(nx):  # PAB = P [A B], then M += [A B]ᵀ PAB, a row W wide at a time
        for j in range(W):
            PAB[i, j] = 0.0
    add_rows(PAB, PAB, P, A, nx, W, nx)
    add_rows_t(M, M, A, PAB, nx, W, nab)


@_exact_jit(inline=True, fastmath=_FAST)
def _cholesky(fw, dims, k) -> bool:
    """The Cholesky factor of ``M_vv`` (lower, in ``L[k]``; ``Li[k]`` its pivots'
    reciprocals); False when a pivot is not positive. Near convergence huge barrier weights
    cancel in a pivot: one below 1e-13 of its diagonal is raised to it."""
    M, L, Li = fw.M, fw.L, fw.Li
    nx, nv = dims.nx, dims.nwr - dims.nx
    for j in range(nv):
        s = M[nx + j, nx + j]
        floor = 1e-13 * s
        for m in range(j):
            s -= L[k, j, m] * L[k, j, m]
        if not floor > 0.0:
            return False
        s = max(s, floor)
        ljj = np.sqrt(s)
        L[k, j, j] = ljj
        inv = 1.0 / ljj
        Li[k, j] = inv
        for i in range(j + 1, nv):
            s = M[nx + i, nx + j]
            for m in range(j):
                s -= L[k, i, m] * L[k, j, m]
            L[k, i, j] = s * inv
    return True


@_exact_jit(inline=True, fastmath=_FAST)
def _gain_and_cost(fw, dims, k):
    """``K_k = −M_vv⁻¹ M_vx`` (both triangular solves on whole rows of ``K``, vectorised
    over ``x``) and ``P_k = M_xx + M_xv K_k``, symmetrised."""
    Pm, K, L, Li, M = fw.Pm, fw.K, fw.L, fw.Li, fw.M
    nx, nv, X = dims.nx, dims.nwr - dims.nx, dims.xw
    if X > 0:  # rows nx wide through superr.kernels._rows
        for i in range(nv):
            for c in range(nx):
                K[k, i, c] = -M[nx + i, c]
        sub_rows(K[k], L[k], Li[k], nv, X)
        sub_rows_t(K[k], L[k], Li[k], nv, X)
        add_rows(Pm[k], M, M[:, nx:], K[k], nv, X, nx)
        _symmetrise(Pm[k], nx)
        return
    for i in range(nv):
        for c in range(nx):
            K[k, i, c] = -M[nx + i, c]
        for m in range(i):
            lim = L[k, i, m]
            for c in range(nx):
                K[k, i, c] -= lim * K[k, m, c]
        inv = Li[k, i]
        for c in range(nx):
            K[k, i, c] *= inv
    for i in range(nv - 1, -1, -1):
        for m in range(i + 1, nv):
            lmi = L[k, m, i]
            for c in range(nx):
                K[k, i, c] -= lmi * K[k, m, c]
        inv = Li[k, i]
        for c in range(nx):
            K[k, i, c] *= inv
    for i in range(nx):
        for j in range(nx):
            Pm[k, i, j] = M[i, j]
        for m in range(nv):
            a = M[i, nx + m]
            for j in range(nx):
                Pm[k, i, j] += a * K[k, m, j]
    _symmetrise(Pm[k], nx)


@_exact_jit(inline=True, fastmath=_FAST)
def _symmetrise(P, n):
    """``P ← (P + Pᵀ) / 2`` on its first ``n`` rows and columns."""
    for i in range(n):
        for j in range(i):
            v = 0.5 * (P[i, j] + P[j, i])
            P[i, j] = v
            P[j, i] = v


@jit
def _factor(qp, el, dims, sig, fw) -> bool:
    """Backward Riccati factorisation with barrier weights ``sig`` on the kept columns:
    per stage ``P_k``, ``K_k`` and the Cholesky factor ``L_k`` of ``M_vv``; False when a
    pivot is not positive."""
    _weights(qp, el, dims, sig, fw)
    for k in range(qp.H.shape[0] - 1, -1, -1):
        _stage_hessian(qp, el, dims, fw, k)
        if not _cholesky(fw, dims, k):
            return False
        _gain_and_cost(fw, dims, k)
    return True


@jit
def _reduce(qp, el, dims, sig, fw, g_hat):
    """Fold each eliminated column's gradient into its coupling row's kept columns."""
    Dc, Dv, Dn, nr = qp.Dc, qp.Dv, qp.Dn, qp.nr
    rtype, rel = el.rtype, el.rel
    nwr = dims.nwr
    dl = fw.dl
    for k in range(g_hat.shape[0]):
        for r in range(nr[k]):
            if rtype[k, r] != COUPLING:
                continue
            a = rel[k, r]
            j, sa = Dc[k, r, a], Dv[k, r, a]
            de = dl[k, j - nwr]
            f = -sig[k, r] * sa * g_hat[k, j] / (de + sig[k, r] * sa * sa)
            for b in range(Dn[k, r]):
                if b != a:
                    g_hat[k, Dc[k, r, b]] += Dv[k, r, b] * f


@jit
def _expand(qp, el, dims, sig, fw, g_hat, dw):
    """The eliminated columns' steps from the kept ones (their own Newton equation)."""
    Dc, Dv, Dn = qp.Dc, qp.Dv, qp.Dn
    rel, crow = el.rel, el.crow
    nwr = dims.nwr
    dl = fw.dl
    for k in range(dw.shape[0]):
        for e in range(dw.shape[1] - nwr):
            j = nwr + e
            r = crow[k, e]
            if r < 0:
                dw[k, j] = -g_hat[k, j] / dl[k, e]
                continue
            a = rel[k, r]
            sa = Dv[k, r, a]
            acc = 0.0
            for b in range(Dn[k, r]):
                if b != a:
                    acc += Dv[k, r, b] * dw[k, Dc[k, r, b]]
            dw[k, j] = (-g_hat[k, j] - sig[k, r] * sa * acc) / (dl[k, e]
                                                               + sig[k, r] * sa * sa)


@jit
def _solve(qp, dims, fw, g_hat, e, pv, kff, dw, dpi, tmp):
    """The two vector passes of one Newton solve on the kept columns with the factorisation
    in ``fw``: gradient ``g_hat`` (N1, nw), dynamics right-hand sides ``e`` (``e[0]`` the
    initial state's, ``e[k+1]`` stage k's); writes the step ``dw`` and the costate step
    ``dpi``."""
    AB = qp.AB
    nx, nab, nwr = dims.nx, dims.nab, dims.nwr
    Pm, K, L, Li = fw.Pm, fw.K, fw.L, fw.Li
    N1 = g_hat.shape[0]
    nv = nwr - nx
    for k in range(N1 - 1, -1, -1):
        for i in range(nwr):
            tmp[i] = g_hat[k, i]
        if k < N1 - 1:  # m += [A B]ᵀ (P_{k+1} e_{k+1} + p_{k+1})
            for i in range(nx):
                acc = pv[k + 1, i]
                for m in range(nx):
                    acc += Pm[k + 1, i, m] * e[k + 1, m]
                dpi[k, i] = acc  # scratch
            for m in range(nx):  # (axpy form: contiguous rows of AB)
                sm = dpi[k, m]
                for j in range(nab):
                    tmp[j] += AB[k, m, j] * sm
        for i in range(nv):  # kff = -M_vv⁻¹ m_v
            s = -tmp[nx + i]
            for m in range(i):
                s -= L[k, i, m] * kff[k, m]
            kff[k, i] = s * Li[k, i]
        for i in range(nv - 1, -1, -1):
            s = kff[k, i]
            for m in range(i + 1, nv):
                s -= L[k, m, i] * kff[k, m]
            kff[k, i] = s * Li[k, i]
        for i in range(nx):  # p_k = m_x + Kᵀ m_v
            pv[k, i] = tmp[i]
        for m in range(nv):
            sm = tmp[nx + m]
            for i in range(nx):
                pv[k, i] += K[k, m, i] * sm
    for i in range(nx):
        dw[0, i] = e[0, i]
    for k in range(N1):
        for i in range(nv):
            acc = kff[k, i]
            for m in range(nx):
                acc += K[k, i, m] * dw[k, m]
            dw[k, nx + i] = acc
        for i in range(nx):
            acc = pv[k, i]
            for m in range(nx):
                acc += Pm[k, i, m] * dw[k, m]
            dpi[k, i] = acc
        if k < N1 - 1:
            for i in range(nx):
                acc = e[k + 1, i]
                for j in range(nab):
                    acc += AB[k, i, j] * dw[k, j]
                dw[k + 1, i] = acc


@jit
def _newton(qp, el, dims, sig, fw, vw, g_hat, e):
    """One Newton solve for the gradient ``g_hat`` (changed: its kept part is reduced) and
    dynamics right-hand sides ``e``: the step in ``vw``'s ``dw`` and ``dpi``."""
    pv, kff, dw, dpi, tmp = vw.pv, vw.kff, vw.dw, vw.dpi, vw.tmp
    _reduce(qp, el, dims, sig, fw, g_hat)
    _solve(qp, dims, fw, g_hat, e, pv, kff, dw, dpi, tmp)
    _expand(qp, el, dims, sig, fw, g_hat, dw)


@jit
def _residuals(qp, dims, w, pi, lam, t, rw, rd, ri, cs, rs, tmp):
    """Stationarity ``rw``, dynamics ``rd`` and inequality ``ri = D w + t - d`` residuals;
    returns their ∞-norms in the QP's own units (unscaled by ``cs``, ``rs``), ``Σ λ t`` and
    the number of inequality rows (``tmp``: scratch of ``nw``)."""
    H, g, AB, c, x0, Dc, Dv, Dn, nr, d = qp
    nx, nab = dims.nx, dims.nab
    N1, nw = H.shape[0], H.shape[1]
    nrw = nrd = nri = gap = 0.0
    nrows = 0
    for i in range(nx):
        rd[0, i] = x0[i] - w[0, i]
        nrd = max(nrd, abs(rd[0, i]))
    for k in range(N1):
        for i in range(nw):
            acc = g[k, i]
            for j in range(nw):
                acc += H[k, i, j] * w[k, j]
            rw[k, i] = acc
        for i in range(nx):
            rw[k, i] -= pi[k, i]
        if k < N1 - 1:  # + [A B]ᵀ π_{k+1} (axpy form: along the rows of [A B])
            for j in range(nab):
                tmp[j] = 0.0
            for m in range(nx):
                pm = pi[k + 1, m]
                for j in range(nab):
                    tmp[j] += AB[k, m, j] * pm
            for j in range(nab):
                rw[k, j] += tmp[j]
            for i in range(nx):
                acc = c[k, i] - w[k + 1, i]
                for j in range(nab):
                    acc += AB[k, i, j] * w[k, j]
                rd[k + 1, i] = acc
                nrd = max(nrd, abs(acc))
        for r in range(nr[k]):
            acc = t[k, r] - d[k, r]
            for a in range(Dn[k, r]):
                col = Dc[k, r, a]
                acc += Dv[k, r, a] * w[k, col]
                rw[k, col] += Dv[k, r, a] * lam[k, r]
            ri[k, r] = acc
            nri = max(nri, abs(acc) / rs[k, r])
            gap += lam[k, r] * t[k, r]
        nrows += nr[k]
        for i in range(nw):
            nrw = max(nrw, abs(rw[k, i]) / cs[k, i])
    return nrw, nrd, nri, gap, nrows


@jit
def _newton_rhs(qp, rw, lam, t, ri, rc, g_hat):
    """``ĝ = r_w + Dᵀ (λ r_in − r_c) / t`` for a complementarity right-hand side ``rc``."""
    Dc, Dv, Dn, nr = qp.Dc, qp.Dv, qp.Dn, qp.nr
    N1, nw = rw.shape[0], rw.shape[1]
    for k in range(N1):
        for i in range(nw):
            g_hat[k, i] = rw[k, i]
        for r in range(nr[k]):
            f = (lam[k, r] * ri[k, r] - rc[k, r]) / t[k, r]
            for a in range(Dn[k, r]):
                g_hat[k, Dc[k, r, a]] += Dv[k, r, a] * f


@jit
def _recover(qp, el, dims, sig, rw, lam, t, ri, rc, dw, dlam, dt) -> float:
    """``Δt = −r_in − D Δw``, ``Δλ = (−r_c − λ Δt) / t``; returns the largest step in (0, 1]
    keeping ``t`` and ``λ`` non-negative.

    For an eliminated column the multiplier of its row with the largest weight is taken from
    the column's own stationarity instead (and that row's ``Δt`` from complementarity): there
    ``σ (D Δw + r_in)`` multiplies a difference of nearly equal numbers by up to 1e20."""
    H, Dc, Dv, Dn, nr = qp.H, qp.Dc, qp.Dv, qp.Dn, qp.nr
    rel, crow, brow = el.rel, el.crow, el.brow
    nwr = dims.nwr
    for k in range(dw.shape[0]):
        for r in range(nr[k]):
            acc = -ri[k, r]
            for a in range(Dn[k, r]):
                acc -= Dv[k, r, a] * dw[k, Dc[k, r, a]]
            dt[k, r] = acc
            dlam[k, r] = (-rc[k, r] - lam[k, r] * acc) / t[k, r]
        for e in range(dw.shape[1] - nwr):
            j = nwr + e
            best, coef = -1, 0.0  # the column's row with the largest weight
            rr = crow[k, e]
            if rr >= 0:
                best, coef = rr, Dv[k, rr, rel[k, rr]]
            for b in range(2):
                rb = brow[k, e, b]
                if rb >= 0 and (best < 0 or sig[k, rb] > sig[k, best]):
                    best, coef = rb, Dv[k, rb, 0]
            if best < 0 or coef == 0.0:
                continue
            acc = rw[k, j] + H[k, j, j] * dw[k, j]
            if rr >= 0 and rr != best:
                acc += Dv[k, rr, rel[k, rr]] * dlam[k, rr]
            for b in range(2):
                rb = brow[k, e, b]
                if rb >= 0 and rb != best:
                    acc += Dv[k, rb, 0] * dlam[k, rb]
            dlam[k, best] = -acc / coef
            dt[k, best] = (-rc[k, best] - t[k, best] * dlam[k, best]) / lam[k, best]
    amax = 1.0
    for k in range(dw.shape[0]):
        for r in range(nr[k]):
            if dt[k, r] < 0.0:
                amax = min(amax, -t[k, r] / dt[k, r])
            if dlam[k, r] < 0.0:
                amax = min(amax, -lam[k, r] / dlam[k, r])
    return amax


@jit
def _certificate(qp, dims, pi, lam, rw) -> float:
    """Farkas test of primal infeasibility on the current multipliers, once they diverge
    (``max λ > 1e6`` in the scaled QP): with ``λ ≥ 0`` and ``π`` scaled to ``max λ = 1``,
    returns ``dᵀλ − x̂₀ᵀπ₀ − Σ c_kᵀπ_{k+1}`` when it is below −1e-6 and
    ``‖Dᵀλ + [A B]ᵀπ_{k+1} − π_k‖ < 1e-9`` (a certificate: no ``w`` can satisfy the rows),
    else +1."""
    H, g, AB, c, x0, Dc, Dv, Dn, nr, d = qp
    nx, nab = dims.nx, dims.nab
    N1, nw = rw.shape[0], rw.shape[1]
    s = 0.0
    for k in range(N1):
        for r in range(nr[k]):
            s = max(s, lam[k, r])
    if not s > 1e6:  # the multipliers of an infeasible QP diverge; finite ones prove nothing
        return 1.0
    val, res = 0.0, 0.0
    for i in range(nx):
        val -= x0[i] * pi[0, i] / s
    for k in range(N1):
        for i in range(nw):
            rw[k, i] = 0.0
        for i in range(nx):
            rw[k, i] -= pi[k, i] / s
        if k < N1 - 1:
            for j in range(nab):
                acc = 0.0
                for m in range(nx):
                    acc += AB[k, m, j] * pi[k + 1, m]
                rw[k, j] += acc / s
            for i in range(nx):
                val -= c[k, i] * pi[k + 1, i] / s
        for r in range(nr[k]):
            val += d[k, r] * lam[k, r] / s
            for a in range(Dn[k, r]):
                rw[k, Dc[k, r, a]] += Dv[k, r, a] * lam[k, r] / s
        for i in range(nw):
            res = max(res, abs(rw[k, i]))
    return val if res < 1e-9 and val < -1e-6 else 1.0


@jit
def _scale(qp, dims, cs, rs):
    """Equilibrate in place: each input column by ``1/√H_jj`` (rotor speeds in rpm have
    ``H_jj ≈ 2e-6``), then each inequality row to a largest entry of 1. States are not scaled
    (they chain through the dynamics). ``cs``/``rs`` keep the factors."""
    H, g, AB, c, x0, Dc, Dv, Dn, nr, d = qp
    nx, nab = dims.nx, dims.nab
    N1, nw = H.shape[0], H.shape[1]
    for k in range(N1):
        for j in range(nw):
            f = 1.0
            if j >= nx:
                h = H[k, j, j]
                if h > 1e-7:  # (a slack, H ≈ 0, keeps its unit: it is a distance)
                    f = min(max(1.0 / np.sqrt(h), 1e-6), 1e6)
            cs[k, j] = f
        for i in range(nw):
            for j in range(nw):
                H[k, i, j] *= cs[k, i] * cs[k, j]
            g[k, i] *= cs[k, i]
        if k < N1 - 1:
            for i in range(nx):
                for j in range(nab):
                    AB[k, i, j] *= cs[k, j]
        for r in range(nr[k]):
            big = 0.0
            for a in range(Dn[k, r]):
                Dv[k, r, a] *= cs[k, Dc[k, r, a]]
                big = max(big, abs(Dv[k, r, a]))
            f = 1.0 / big if big > 0.0 else 1.0
            rs[k, r] = f
            for a in range(Dn[k, r]):
                Dv[k, r, a] *= f
            d[k, r] *= f


@jit
def _start(qp, el, dims, fw, vw, st, sig, g_hat, rd, rs, lam0, theta) -> bool:
    """CVXOPT's starting point: ``w`` minimising ``½wᵀHw + gᵀw + ½‖Dw − d‖²`` on the
    dynamics, ``t = d − Dw`` and ``λ = −t``, each shifted to at least 1 where not positive.
    With ``theta > 0`` (a warm start) ``λ`` is the previous solve's ``lam0`` instead, both
    are kept at least ``theta`` from the boundary, and a row whose product ``λ t`` falls below
    ``CENTRE`` times the mean has both raised by the same factor (its ratio, the active-set
    guess, is kept; a start far off the central path costs more iterations than a cold one:
    10 obstacles, 29 against 13)."""
    H, g, AB, c, x0, Dc, Dv, Dn, nr, d = qp
    nx = dims.nx
    w, pi, lam, t = st
    N1, nw = H.shape[0], H.shape[1]
    for k in range(N1):
        for r in range(nr[k]):
            sig[k, r] = 1.0
    if not _factor(qp, el, dims, sig, fw):
        return False
    for i in range(nx):
        rd[0, i] = x0[i]
    for k in range(N1):
        for i in range(nw):
            g_hat[k, i] = g[k, i]
        for r in range(nr[k]):
            for a in range(Dn[k, r]):
                g_hat[k, Dc[k, r, a]] -= Dv[k, r, a] * d[k, r]
        if k < N1 - 1:
            for i in range(nx):
                rd[k + 1, i] = c[k, i]
    _newton(qp, el, dims, sig, fw, vw, g_hat, rd)
    dw, dpi = vw.dw, vw.dpi
    smin = zmin = 1e300
    for k in range(N1):
        for i in range(nw):
            w[k, i] = dw[k, i]
        for i in range(nx):
            pi[k, i] = dpi[k, i]
        for r in range(nr[k]):
            acc = d[k, r]
            for a in range(Dn[k, r]):
                acc -= Dv[k, r, a] * w[k, Dc[k, r, a]]
            t[k, r] = acc
            smin = min(smin, acc)
            zmin = min(zmin, -acc)
    ps = 0.0 if smin > 0.0 else 1.0 - smin
    pz = 0.0 if zmin > 0.0 else 1.0 - zmin
    for k in range(N1):
        for r in range(nr[k]):
            if theta > 0.0:
                lam[k, r] = max(lam0[k, r] / rs[k, r], theta)
                t[k, r] = max(t[k, r], theta)
            else:
                lam[k, r] = -t[k, r] + pz
                t[k, r] += ps
    if theta > 0.0:  # centre the warm start: no product far below the mean
        mu, cnt = 0.0, 0
        for k in range(N1):
            for r in range(nr[k]):
                mu += lam[k, r] * t[k, r]
                cnt += 1
        mu /= max(cnt, 1)
        for k in range(N1):
            for r in range(nr[k]):
                prod = lam[k, r] * t[k, r]
                if prod < CENTRE * mu:
                    f = np.sqrt(CENTRE * mu / prod)
                    lam[k, r] *= f
                    t[k, r] *= f
    return True


@jit
def _lift(qp, el, dims, sig, fw, lam, t, mu_min) -> bool:
    """Every row whose product ``λ t`` is below ``mu_min`` has its smaller factor raised
    until it is ``mu_min`` (an active row its ``t``, an inactive one its ``λ``): the barrier
    weights ``λ / t`` are then at most ``λ² / mu_min``. Then factorise again (False: that
    failed too)."""
    nr = qp.nr
    for k in range(lam.shape[0]):
        for r in range(nr[k]):
            prod = lam[k, r] * t[k, r]
            if prod < mu_min:
                if t[k, r] < lam[k, r]:
                    t[k, r] = mu_min / lam[k, r]
                else:
                    lam[k, r] = mu_min / t[k, r]
            sig[k, r] = lam[k, r] / t[k, r]
    return _factor(qp, el, dims, sig, fw)


@jit
def _step(qp, el, dims, fw, vw, st, rw, rd, ri, rc, sig, g_hat, dlam, dt, mu, nrows,
          mu_min) -> None:
    """One Mehrotra predictor-corrector step (the factorisation is shared), its centring
    target ``σ μ`` at least ``mu_min`` (0 but on the robust path)."""
    nr = qp.nr
    w, pi, lam, t = st
    dw, dpi = vw.dw, vw.dpi
    N1 = w.shape[0]
    # predictor (affine scaling): r_c = λ t
    for k in range(N1):
        for r in range(nr[k]):
            rc[k, r] = lam[k, r] * t[k, r]
    _newton_rhs(qp, rw, lam, t, ri, rc, g_hat)
    _newton(qp, el, dims, sig, fw, vw, g_hat, rd)
    a_aff = _recover(qp, el, dims, sig, rw, lam, t, ri, rc, dw, dlam, dt)
    mu_aff = 0.0
    for k in range(N1):
        for r in range(nr[k]):
            mu_aff += (t[k, r] + a_aff * dt[k, r]) * (lam[k, r] + a_aff * dlam[k, r])
    mu_aff /= max(nrows, 1)
    sigma = min((mu_aff / mu) ** 3, 1.0) if mu > 0.0 else 0.0
    # corrector: r_c = λ t + Δt_aff Δλ_aff − σ μ
    target = sigma * mu
    if target < mu_min:  # (the robust path's floor)
        target = mu_min
    for k in range(N1):
        for r in range(nr[k]):
            rc[k, r] = lam[k, r] * t[k, r] + dt[k, r] * dlam[k, r] - target
    _newton_rhs(qp, rw, lam, t, ri, rc, g_hat)
    _newton(qp, el, dims, sig, fw, vw, g_hat, rd)
    alpha = min(1.0, 0.995 * _recover(qp, el, dims, sig, rw, lam, t, ri, rc, dw, dlam, dt))
    for k in range(N1):
        for i in range(w.shape[1]):
            w[k, i] += alpha * dw[k, i]
        for i in range(pi.shape[1]):
            pi[k, i] += alpha * dpi[k, i]
        for r in range(nr[k]):
            t[k, r] = max(t[k, r] + alpha * dt[k, r], 1e-300)
            lam[k, r] = max(lam[k, r] + alpha * dlam[k, r], 1e-300)


@jit
def ipm_solve(qp, el, dims, st, fw, vw, rw, rd, ri, rc, sig, g_hat, dlam, dt, cs, rs,
              lam0, theta, eps_abs, eps_rel, max_iter):
    """Solve the :class:`StageBlocks` ``qp`` from scratch into the :class:`Iterate` ``st``
    (``dims``: :class:`Dims`, ``el``: :class:`Elimination`, work arrays :class:`FactorWork`
    and :class:`VectorWork`, then the iteration's). ``qp``'s blocks are scaled in place. Returns
    ``(status, iterations, primal residual, dual residual, gap)``; see the status codes."""
    H, g, AB, c, x0, Dc, Dv, Dn, nr, d = qp
    w, pi, lam, t = st
    N1, nx = H.shape[0], dims.nx
    _scale(qp, dims, cs, rs)
    scale_p = scale_d = 1.0
    for k in range(N1):  # the data's size in its own units (as the residuals are measured)
        for i in range(g.shape[1]):
            scale_d = max(scale_d, abs(g[k, i]) / cs[k, i])
        for r in range(nr[k]):
            scale_p = max(scale_p, abs(d[k, r]) / rs[k, r])
        if k < N1 - 1:
            for i in range(nx):
                scale_p = max(scale_p, abs(c[k, i]))
    for i in range(nx):
        scale_p = max(scale_p, abs(x0[i]))
    tol_p, tol_d = eps_abs + eps_rel * scale_p, eps_abs + eps_rel * scale_d
    if not _start(qp, el, dims, fw, vw, st, sig, g_hat, rd, rs, lam0, theta):
        return FACTOR_FAILED, 0, 0.0, 0.0, 0.0
    status, it, mu_min = MAX_ITER, 0, 0.0
    nrw = nrd = nri = gap = 0.0
    while True:
        nrw, nrd, nri, gap, nrows = _residuals(qp, dims, w, pi, lam, t, rw, rd, ri, cs, rs, vw.tmp)
        if not (np.isfinite(nrw) and np.isfinite(nrd) and np.isfinite(nri) and np.isfinite(gap)):
            status = NOT_FINITE
            break
        # the complementarity Σ λ t within 0.01 tol_d, or within 1e-4 tol_d per inequality row
        # (HPIPM's mean μ) where that is looser: the stop does not tighten with the horizon
        # (the total alone asked N 80's 960 rows for 4× N 20's accuracy each: one iteration
        # more, 7 against 6), and a QP of up to 100 rows stops where it did
        if nrd <= tol_p and nri <= tol_p and nrw <= tol_d \
                and gap <= tol_d * max(0.01, 1e-4 * nrows):
            status = SOLVED
            break
        if it >= max_iter:
            break
        lmax = 0.0  # diverging multipliers: time to ask for a certificate
        for k in range(N1):
            for r in range(nr[k]):
                lmax = max(lmax, lam[k, r])
        if it >= 2 and lmax > 1e6 and nri > tol_p:
            if _certificate(qp, dims, pi, lam, rw) < 0.0:
                status = INFEASIBLE
                break
            nrw, nrd, nri, gap, nrows = _residuals(qp, dims, w, pi, lam, t, rw, rd, ri, cs, rs,
                                                   vw.tmp)
        it += 1
        for k in range(N1):
            for r in range(nr[k]):
                sig[k, r] = lam[k, r] / t[k, r]
        if not _factor(qp, el, dims, sig, fw):
            # huge barrier weights cancel in the Riccati recursion (Mehrotra's centring
            # drove λ t far below what the stop asks): once per solve, lift the products to
            # a tenth of the stop's per-row gap and keep the centring target there
            if mu_min > 0.0:
                status = FACTOR_FAILED
                break
            mu_min = LIFT * tol_d * max(0.01, 1e-4 * nrows) / max(nrows, 1)
            if not _lift(qp, el, dims, sig, fw, lam, t, mu_min):
                status = FACTOR_FAILED
                break
        _step(qp, el, dims, fw, vw, st, rw, rd, ri, rc, sig, g_hat, dlam, dt,
              gap / max(nrows, 1), nrows, mu_min)
    # an iteration cap or a factorisation lost to diverging multipliers: is it infeasible?
    if (status == MAX_ITER or status == FACTOR_FAILED) and nri > tol_p \
            and _certificate(qp, dims, pi, lam, rw) < 0.0:
        status = INFEASIBLE
    for k in range(N1):  # back to the QP's variables and multipliers
        for i in range(w.shape[1]):
            w[k, i] *= cs[k, i]
        for r in range(nr[k]):
            lam[k, r] *= rs[k, r]
            t[k, r] /= rs[k, r]
    return status, it, max(nrd, nri), nrw, gap


@jit
def _compact(qp, el, Dc, Dv, Dn, rel):
    """Each inequality row's non-zero entries (in order) into ``Dc``, ``Dv``, ``Dn``, and
    ``rel`` (a coupling row's eliminated entry, kept whatever its value, at its new place):
    a box row on one input is declared on every input (its ``G_u`` row), so the solve then
    reads one entry of it instead of ``n_u`` in every pass over the rows (7 % of a racetrack
    QP at N 80). Bound rows are kept as they are. Exact: the dropped terms are zeros."""
    rtype = el.rtype
    for k in range(qp.nr.shape[0]):
        for r in range(qp.nr[k]):
            n = 0
            for a in range(qp.Dn[k, r]):
                v = qp.Dv[k, r, a]
                coupled = rtype[k, r] == COUPLING and a == el.rel[k, r]
                if v != 0.0 or coupled or rtype[k, r] == BOUND:
                    if coupled:
                        rel[k, r] = n
                    Dc[k, r, n] = qp.Dc[k, r, a]
                    Dv[k, r, n] = v
                    n += 1
            Dn[k, r] = n


# -- one call per QP: the layout's arrays packed into two buffers ---------------------------------
#: the packed float arrays in order, with their dimensions (superr.qp.riccati._Layout packs
#: them in this order; :func:`solve_packed` unpacks them by these positions)
FLOATS = (("H", 3), ("g", 2), ("AB", 3), ("c", 2), ("x0", 1), ("Dv", 3), ("d", 2),
          ("w", 2), ("pi", 2), ("lam", 2), ("t", 2),
          ("Pm", 3), ("K", 3), ("L", 3), ("Li", 2), ("M", 2), ("PAB", 2), ("dl", 2), ("sige", 2),
          ("pv", 2), ("kff", 2), ("dw", 2), ("dpi", 2), ("tmp", 1),
          ("rw", 2), ("rd", 2), ("ri", 2), ("rc", 2), ("sig", 2), ("g_hat", 2), ("dlam", 2),
          ("dt", 2), ("cs", 2), ("rs", 2), ("lam0", 2), ("Dvc", 3))
#: the packed integer arrays in order: the stage rows, the eliminated columns' rows, then
#: each QP column's and inequality row's flat stage place (the answer's order)
INTS = (("Dc", 3), ("Dn", 2), ("nr", 1), ("rtype", 2), ("rel", 2), ("crow", 2), ("brow", 3),
        ("fx", 1), ("d_dst", 1), ("Dcc", 3), ("Dnc", 2), ("relc", 2))

# the interior point's named structs (HPIPM's qp, qp_sol, arg, ws): numba compiles
# namedtuples as it does tuples, so the kernels index them by position or by name alike
#: the stage-wise QP as the interior point holds it (scaled in place by the solve)
StageBlocks = namedtuple("StageBlocks", "H g AB c x0 Dc Dv Dn nr d")
#: the rows each eliminated column is eliminated through (superr.qp.riccati._Layout)
Elimination = namedtuple("Elimination", "rtype rel crow brow")
#: the state width, the columns [A B] fill, the columns kept in the recursion and the row
#: width of the products (one of superr.kernels._rows.WIDTHS, at least nab; 0: wider rows)
#: and the state rows' width (``nx`` when it is one of the WIDTHS, else 0: plain loops)
Dims = namedtuple("Dims", "nx nab nwr rw xw")


def row_width(nab: int) -> int:
    """The :data:`Dims` row width for ``nab`` columns of ``[A B]``: the narrowest of
    :data:`superr.kernels._rows.WIDTHS` that holds them, 0 when none does."""
    return next((w for w in WIDTHS if w >= nab), 0)


def state_width(nx: int) -> int:
    """The :data:`Dims` state rows' width: ``nx`` when it is one of
    :data:`superr.kernels._rows.WIDTHS` (the gains and ``P`` are not padded), else 0."""
    return nx if nx in WIDTHS else 0
#: the primal-dual iterate: stage variables, dynamics and inequality multipliers, slacks
Iterate = namedtuple("Iterate", "w pi lam t")
#: the factorisation's work arrays (_factor) and the vector passes' (_solve)
FactorWork = namedtuple("FactorWork", "Pm K L Li M PAB dl sige")
VectorWork = namedtuple("VectorWork", "pv kff dw dpi tmp")
#: the row of each packed array in the tables ``fm`` / ``im`` (by name: ``_F.rw``)
_F = namedtuple("FloatRows", [k for k, _ in FLOATS])(*range(len(FLOATS)))
_I = namedtuple("IntRows", [k for k, _ in INTS])(*range(len(INTS)))


@jit
def _v1(B, meta, i):
    o = meta[i, 0]
    return B[o:o + meta[i, 1]]


@jit
def _v2(B, meta, i):
    o, a, b = meta[i, 0], meta[i, 1], meta[i, 2]
    return B[o:o + a * b].reshape((a, b))


@jit
def _v3(B, meta, i):
    o, a, b, c = meta[i, 0], meta[i, 1], meta[i, 2], meta[i, 3]
    return B[o:o + a * b * c].reshape((a, b, c))


@jit
def _blocks(F, fm, Z, im):
    """The :class:`StageBlocks` of the packed buffers (views)."""
    return StageBlocks(_v3(F, fm, _F.H), _v2(F, fm, _F.g), _v3(F, fm, _F.AB), _v2(F, fm, _F.c),
                       _v1(F, fm, _F.x0), _v3(Z, im, _I.Dc), _v3(F, fm, _F.Dv),
                       _v2(Z, im, _I.Dn), _v1(Z, im, _I.nr), _v2(F, fm, _F.d))


@jit
def _elimination(Z, im, rel):
    """The :class:`Elimination` of the packed integers, with the entry positions ``rel``
    (``_I.rel``: as declared; ``_I.relc``: in the compacted rows)."""
    return Elimination(_v2(Z, im, _I.rtype), _v2(Z, im, rel), _v2(Z, im, _I.crow),
                       _v3(Z, im, _I.brow))


@jit
def solve_packed(F, fm, Z, im, dims, theta, eps_abs, eps_rel, max_iter, x, y, z):
    """:func:`ipm_solve` on the arrays packed in ``F`` / ``Z`` (row ``i`` of ``fm`` / ``im``:
    offset and shape of the ``i``-th entry of :data:`FLOATS` / :data:`INTS`), the stage
    blocks as :func:`load_stages` and :func:`load_rows` wrote them, in one call (one
    dispatch of a few arrays instead of some sixty). Solved (``x`` all finite, else
    NOT_FINITE): ``x`` (the QP's variables),
    ``y`` (equality multipliers, PIQP's sign), ``z`` (inequality multipliers) are written in
    the CSC rendering's order and the multipliers kept for a warm start. Returns
    ``(status, iterations, primal, dual, gap)``."""
    qp, el = _blocks(F, fm, Z, im), _elimination(Z, im, _I.rel)
    Dc, Dv = _v3(Z, im, _I.Dcc), _v3(F, fm, _F.Dvc)
    Dn, rel = _v2(Z, im, _I.Dnc), _v2(Z, im, _I.relc)
    _compact(qp, el, Dc, Dv, Dn, rel)  # the solve reads the rows' non-zeros only
    qp = StageBlocks(qp.H, qp.g, qp.AB, qp.c, qp.x0, Dc, Dv, Dn, qp.nr, qp.d)
    el = _elimination(Z, im, _I.relc)
    st = Iterate(_v2(F, fm, _F.w), _v2(F, fm, _F.pi), _v2(F, fm, _F.lam), _v2(F, fm, _F.t))
    fw = FactorWork(_v3(F, fm, _F.Pm), _v3(F, fm, _F.K), _v3(F, fm, _F.L), _v2(F, fm, _F.Li),
                    _v2(F, fm, _F.M), _v2(F, fm, _F.PAB), _v2(F, fm, _F.dl),
                    _v2(F, fm, _F.sige))
    vw = VectorWork(_v2(F, fm, _F.pv), _v2(F, fm, _F.kff), _v2(F, fm, _F.dw),
                    _v2(F, fm, _F.dpi), _v1(F, fm, _F.tmp))
    lam0 = _v2(F, fm, _F.lam0)
    status, it, rp, rd, gap = ipm_solve(
        qp, el, dims, st, fw, vw, _v2(F, fm, _F.rw), _v2(F, fm, _F.rd), _v2(F, fm, _F.ri),
        _v2(F, fm, _F.rc), _v2(F, fm, _F.sig), _v2(F, fm, _F.g_hat), _v2(F, fm, _F.dlam),
        _v2(F, fm, _F.dt), _v2(F, fm, _F.cs), _v2(F, fm, _F.rs), lam0, theta, eps_abs,
        eps_rel, max_iter)
    w, pi, lam = st.w, st.pi, st.lam
    fx, d_dst = _v1(Z, im, _I.fx), _v1(Z, im, _I.d_dst)
    if status == SOLVED:
        wf, lf, pf, l0 = w.reshape(-1), lam.reshape(-1), pi.reshape(-1), lam0.reshape(-1)
        finite = True
        for i in range(fx.size):
            x[i] = wf[fx[i]]
            finite &= np.isfinite(x[i])
        if not finite:  # (unscaled past the largest float: no answer; the caller need not scan)
            return NOT_FINITE, it, rp, rd, gap
        for i in range(pf.size):
            y[i] = -pf[i]
        for i in range(d_dst.size):
            z[i] = lf[d_dst[i]]
        for i in range(lf.size):
            l0[i] = lf[i]
    return status, it, rp, rd, gap


# -- the stage-wise QP (superr.qp.stagewise.StageQP) copied into the stage arrays ---------------
@_exact_jit
def load_stages(F, fm, Hxx, Huu, Fx, Fu, gx, gu, dx0, gaps, slack_at, penalty, slack_h):
    """A :class:`~superr.qp.stagewise.StageQP`'s cost and dynamics into the stage blocks:
    knot ``k``'s stage holds ``[δx_k, δu_k, slacks]``, so the Hessian blocks (their upper
    triangles, mirrored), ``[F_x F_u]``, the gradients, ``δx_0`` and the gaps are copied
    block by block, and each slack column (``slack_at``: its stage and local column) gets
    the Hessian ``slack_h`` and the gradient ``penalty``. The constraints:
    :func:`load_rows`."""
    H, g, AB = _v3(F, fm, _F.H), _v2(F, fm, _F.g), _v3(F, fm, _F.AB)
    c, x0 = _v2(F, fm, _F.c), _v1(F, fm, _F.x0)
    N1, n, nu = Hxx.shape[0], Hxx.shape[1], Huu.shape[1]
    for k in range(N1):
        for i in range(n):
            for j in range(i, n):
                v = Hxx[k, i, j]
                H[k, i, j] = v
                H[k, j, i] = v
            g[k, i] = gx[k, i]
        if k < N1 - 1:
            for i in range(nu):
                for j in range(i, nu):
                    v = Huu[k, i, j]
                    H[k, n + i, n + j] = v
                    H[k, n + j, n + i] = v
                g[k, n + i] = gu[k, i]
            for i in range(n):
                for j in range(n):
                    AB[k, i, j] = Fx[k, i, j]
                for j in range(nu):
                    AB[k, i, n + j] = Fu[k, i, j]
                c[k, i] = gaps[k, i]
    for i in range(n):
        x0[i] = dx0[i]
    for s in range(penalty.size):
        k, j = slack_at[0, s], slack_at[1, s]
        H[k, j, j] = slack_h
        g[k, j] = penalty[s]


@_exact_jit
def load_rows(F, fm, R, rm, ci, Gx, Gu, g, beta):
    """Constraint ``ci``'s rows (:class:`~superr.qp.stagewise.StageRows`, packed in ``R`` /
    ``rm``: rows ``5 ci …`` hold its knots, stage rows, support, floor and cap rows) into
    the stage blocks: row ``r`` at ``knots[a]`` is stage row ``rows[a, r]``, its entries
    ``Gx`` on ``support``, then ``Gu`` (when it has rows), then ``−1`` on its slack (when
    ``floor`` has rows: the slack's ``−s ≤ 0`` rows; ``cap``: its ``s ≤ β`` rows), its
    right-hand side the tightened ``−g − β``."""
    Dv, d = _v3(F, fm, _F.Dv), _v2(F, fm, _F.d)
    i = 5 * ci
    knots, rows, support = _v1(R, rm, i), _v2(R, rm, i + 1), _v1(R, rm, i + 2)
    floor, cap = _v2(R, rm, i + 3), _v2(R, rm, i + 4)
    ns, nu = support.size, Gu.shape[2]
    soft, capped = floor.shape[0] > 0, cap.shape[0] > 0
    for a in range(rows.shape[0]):
        k = knots[a]
        for r in range(rows.shape[1]):
            lr = rows[a, r]
            for j in range(ns):
                Dv[k, lr, j] = Gx[a, r, support[j]]
            for j in range(nu):
                Dv[k, lr, ns + j] = Gu[a, r, j]
            d[k, lr] = -g[a, r] - beta[a, r]
            if soft:
                Dv[k, lr, ns + nu] = -1.0
                Dv[k, floor[a, r], 0] = -1.0
                d[k, floor[a, r]] = 0.0
                if capped:
                    Dv[k, cap[a, r], 0] = 1.0
                    d[k, cap[a, r]] = beta[a, r]
