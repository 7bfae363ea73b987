"""Feedback on every source: StateEstimate / ProcessNoise with ``closed_loop=True``.

The predicted covariances are checked against Monte Carlo of the closed loop the gains
describe, ``u_k = ū_k + K_k (x_k ⊖ x̄_k)``: the linearised system and the nonlinear
quadrotor (RK4), every tangent block (position, velocity, attitude, rates) and Σu, at
several knots of a racetrack plan. The tolerance is the sampling error: 4.5 standard errors
of the Monte Carlo mean of the block's squared norm (estimated from the samples).
"""

import numpy as np
import pytest

from superr.exceptions import InputError
from superr.experiments import closed_loop as cl
from superr.experiments import racetrack as rt
from superr.gains import compute_gains
from superr.sensitivity import compute_psi, sandwich
from superr.uncertainty import ProcessNoise, StateEstimate
from superr.uncertainty.base import PropagationContext

N, DT, M = 20, 0.025, 2000
BLOCKS = {"position": slice(0, 3), "velocity": slice(3, 6), "attitude": slice(6, 9),
          "rates": slice(9, 12)}
KNOTS = (1, 5, 10, 20)
SX0 = np.diag([1e-4] * 3 + [1e-3] * 3 + [1e-4] * 3 + [1e-3] * 3)
SQ = cl.Q_PLANT * (DT / cl.NOISE_DT)


@pytest.fixture(scope="module")
def plan():
    """A racetrack plan at t = 0.5 s (deterministic warm start), its nominal rollout, the
    linearisation there and the Riccati gains."""
    mpc = cl.build_mpc("SuperR-MPC", rt.walls(), N=N, dt=DT, control_dt=0.01, delta=0.02,
                       Sp=5e-4 * np.eye(4))
    pb, p = mpc.problem, cl.P_NOMINAL
    pb.set_reference(x_ref=rt.make_reference(N, DT)(0.5))
    x0 = rt.reference_state(0.5)
    us = mpc.reset(x0, p).us
    m, d = pb.model, pb.model.create_data()
    xbar = np.empty((N + 1, m.nx))
    xbar[0] = x0
    for k in range(N):
        m.calc(d, xbar[k], us[k], p)
        xbar[k + 1] = d.xnext
    lin = pb.linearize(xbar, us, p)
    K = compute_gains(lin.Fx, lin.Fu, lin.Hxx, lin.Huu)
    ctx = PropagationContext(pb, xbar, us, p, lin.Fx, lin.Fu, lin.Fp, K)
    return pb, ctx


def _monte_carlo(ctx, kind, nonlinear, rng):
    """Deviations E (N+1, M, 12) from the nominal and feedback inputs U (N, M, 4)."""
    m, K = ctx.problem.model, ctx.K
    L0, LQ = np.linalg.cholesky(SX0), np.linalg.cholesky(SQ)
    E, U = np.zeros((N + 1, M, 12)), np.zeros((N, M, 4))
    if kind == "state":
        E[0] = rng.standard_normal((M, 12)) @ L0.T
    X = m.state.integrate_batch(np.repeat(ctx.xs[:1], M, 0), E[0])
    bd = m.create_batch_data(M)
    for k in range(N):
        w = rng.standard_normal((M, 12)) @ LQ.T if kind == "noise" else np.zeros((M, 12))
        U[k] = E[k] @ K[k].T
        if nonlinear:
            m.calc_batch(bd, X, ctx.us[k] + U[k], ctx.p)
            X = m.state.integrate_batch(bd.xnext, w)
            E[k + 1] = m.state.difference_batch(np.repeat(ctx.xs[k + 1][None], M, 0), X)
        else:
            E[k + 1] = E[k] @ (ctx.Fx[k] + ctx.Fu[k] @ K[k]).T + w
    return E, U


def _check(pred, samples, what):
    """The block's predicted trace against the Monte Carlo mean of its squared norm."""
    s2 = np.sum(samples**2, axis=1)
    mc, se = s2.mean(), s2.std(ddof=1) / np.sqrt(len(s2))
    assert abs(pred - mc) < 4.5 * se, f"{what}: predicted {pred:.4e}, sampled {mc:.4e} ± {se:.2e}"


@pytest.mark.parametrize("nonlinear", [False, True], ids=["linearised", "nonlinear"])
@pytest.mark.parametrize("kind", ["state", "noise"])
def test_closed_loop_covariance_matches_monte_carlo(plan, kind, nonlinear):
    pb, ctx = plan
    src = StateEstimate(SX0, closed_loop=True) if kind == "state" else ProcessNoise(
        SQ, closed_loop=True)
    c = src.contribute(ctx, src.create_data(pb))
    assert c.Sx.shape == (N + 1, 12, 12) and c.Su.shape == (N, 4, 4)
    E, U = _monte_carlo(ctx, kind, nonlinear, np.random.default_rng(7))
    for k in KNOTS:
        for name, sl in BLOCKS.items():
            _check(np.trace(c.Sx[k][sl, sl]), E[k][:, sl], f"{kind} Sx[{k}] {name}")
        if k < N:
            _check(np.trace(c.Su[k]), U[k], f"{kind} Su[{k}]")
    # Σu is K Σx Kᵀ knot by knot (state estimate: K_0 Σx0 K_0ᵀ at knot 0)
    np.testing.assert_allclose(c.Su, sandwich_each(ctx.K, c.Sx[:-1]), rtol=1e-10, atol=1e-12)


def sandwich_each(K, S):
    return np.einsum("kij,kjl,kml->kim", K, S, K)


def test_open_loop_model_is_the_default_and_misses_the_feedback(plan):
    """Default: the paper's Ψ Σx0 Ψᵀ and open-loop noise, no Σu; the nonlinear closed loop
    is then far from it (position over-predicted at the end of the horizon)."""
    pb, ctx = plan
    s = StateEstimate(SX0)
    c = s.contribute(ctx, s.create_data(pb))
    ref = sandwich(compute_psi(ctx.Fx), SX0)  # computed as F Σ Fᵀ without Ψ: to rounding
    np.testing.assert_allclose(c.Sx, ref, rtol=0, atol=1e-12 * np.abs(ref).max())
    assert c.Su is None and s.closed_loop is False
    q = ProcessNoise(SQ)
    assert q.contribute(ctx, q.create_data(pb)).Su is None and q.closed_loop is False
    E, _ = _monte_carlo(ctx, "state", True, np.random.default_rng(3))
    pos = BLOCKS["position"]
    ratio = np.trace(c.Sx[N][pos, pos]) / np.mean(np.sum(E[N][:, pos] ** 2, axis=1))
    assert ratio > 2.0


def test_without_gains_closed_loop_is_the_open_loop(plan):
    pb, ctx = plan
    ol = PropagationContext(pb, ctx.xs, ctx.us, ctx.p, ctx.Fx, ctx.Fu, ctx.Fp, None)
    for a, b in ((StateEstimate(SX0, closed_loop=True), StateEstimate(SX0)),
                 (ProcessNoise(SQ, closed_loop=True), ProcessNoise(SQ))):
        ca, cb = (s.contribute(ol, s.create_data(pb)) for s in (a, b))
        np.testing.assert_allclose(ca.Sx, cb.Sx)
        assert ca.Su is None


def test_closed_loop_option_is_checked():
    with pytest.raises(InputError, match="closed_loop"):
        StateEstimate(1e-4, closed_loop="yes")
    with pytest.raises(InputError, match="closed_loop"):
        ProcessNoise(1e-6, closed_loop=1)
    with pytest.raises(InputError, match="closed_loop"):
        ProcessNoise(1e-6, propagate=False, closed_loop=True)


def test_experiments_pass_the_option_to_superr_sources():
    mpc = cl.build_mpc("SuperR-MPC", rt.walls(), N=4, dt=DT, control_dt=0.01, delta=0.02,
                       Sp=5e-4 * np.eye(4), closed_loop_sources=True)
    flags = {type(s).__name__: getattr(s, "closed_loop", None) for s in mpc.sources}
    assert flags == {"StateEstimate": True, "Parameters": None, "ProcessNoise": True}
    default = cl.build_mpc("SuperR-MPC", rt.walls(), N=4, dt=DT, control_dt=0.01,
                           delta=0.02, Sp=5e-4 * np.eye(4))
    assert not any(getattr(s, "closed_loop", False) for s in default.sources)
