"""Propagated covariances against Monte Carlo, and sensitivities against finite differences."""

import numpy as np

from superr.actions import ActionModelNumDiff, LinearToyModel
from superr.experiments import toy
from superr.sensitivity import compute_pi_theta, compute_psi, propagate_noise
from superr.uncertainty import Parameters, ProcessNoise, PropagationContext, StateEstimate


def _plan():
    problem, solver, sources, x0 = toy.build()
    return problem, solver.solve(x0), sources, x0


def _simulate(us, x0, Sx0, Sp, SQ, n, rng, p0=(0.1, 0.25), dt=0.01):
    """Open-loop perturbed rollouts of the toy (x0, p and w all sampled)."""
    m = LinearToyModel(dt)
    A = np.eye(2) + dt * m.differential.A
    x = rng.multivariate_normal(x0, Sx0, size=n)
    p = rng.multivariate_normal(p0, Sp, size=n)
    out = [x]
    for u in us:
        w = rng.multivariate_normal(np.zeros(2), SQ, size=n)
        Bu = np.stack([u[0] + (0.1 + p[:, 0]) * u[1], 0.1 * u[0] + (1 + p[:, 1]) * u[1]], 1)
        x = x @ A.T + dt * Bu + w
        out.append(x)
    return np.stack(out, 1)  # (n, N+1, 2)


def test_toy_covariance_matches_monte_carlo(rng):
    problem, plan, _, x0 = _plan()
    Sx0, Sp, SQ = 2e-5 * np.eye(2), 2e-3 * np.eye(2), 2e-6 * np.eye(2)
    lin = problem.linearize(plan.xs, plan.us, problem.model.p_nominal)
    ctx = PropagationContext(problem, plan.xs, plan.us, lin.p, lin.Fx, lin.Fu, lin.Fp, None)
    srcs = {"x": StateEstimate(Sx0), "p": Parameters(Sp), "q": ProcessNoise(SQ)}
    for s in srcs.values():
        s.validate(problem)
    parts = {k: s.contribute(ctx).Sx for k, s in srcs.items()}
    n = 40000
    cases = {"x": (Sx0, 0 * Sp, 0 * SQ), "p": (0 * Sx0, Sp, 0 * SQ), "q": (0 * Sx0, 0 * Sp, SQ)}
    for key, (a, b, c) in cases.items():
        paths = _simulate(plan.us, x0, a, b, c, n, rng)
        for k in (5, 10, 20):
            emp = np.cov(paths[:, k].T)
            pred = parts[key][k]
            # standard error of a sample covariance ~ sqrt(2/n) relative
            np.testing.assert_allclose(emp, pred, rtol=0.05, atol=0.05 * np.abs(pred).max())
    # the toy is linear in (x0, p, w) under open loop, so the sum is exact too
    paths = _simulate(plan.us, x0, Sx0, Sp, SQ, n, rng)
    total = sum(parts.values())
    np.testing.assert_allclose(np.cov(paths[:, -1].T), total[-1], rtol=0.05,
                               atol=0.05 * np.abs(total[-1]).max())
    # the mean of the perturbed rollouts is the plan
    np.testing.assert_allclose(paths.mean(0), plan.xs, atol=5 * np.sqrt(total.max() / n) + 1e-6)


def test_paper_noise_accumulation_is_close_to_propagated():
    Fx = np.tile(np.eye(2) + 0.01 * np.diag([0.1, 0.2]), (20, 1, 1))
    SQ = 2e-6 * np.eye(2)
    prop = propagate_noise(Fx, SQ)
    paper = np.arange(21)[:, None, None] * SQ
    np.testing.assert_allclose(prop, paper, rtol=0.05)
    assert np.all(prop[-1].diagonal() > paper[-1].diagonal())  # growth through A > I


def test_closed_loop_pi_theta_against_finite_differences(rng):
    """Π_k, Θ_k with gains K equal d x_k / d p of the closed-loop rollout u = ū + K (x - x̄)."""
    m = LinearToyModel(0.01)
    N = 15
    us = rng.normal(size=(N, 2))
    K = 0.3 * rng.normal(size=(N, 2, 2))
    p0 = m.p_nominal
    x0 = np.array([0.0, 0.1])
    xbar = m.rollout(x0, us, p0)

    def closed(p):
        xs, x = [x0], x0
        for k in range(N):
            u = us[k] + K[k] @ (x - xbar[k])
            x = m.step(x, u, p)
            xs.append(x)
        return np.array(xs)

    b = m.create_batch_data(N)
    m.calc_diff_batch(b, xbar[:-1], us, p0)
    Pi, Theta = compute_pi_theta(b.Fx, b.Fu, b.Fp, K)
    h = 1e-6
    for i in range(2):
        e = np.zeros(2)
        e[i] = h
        fd = (closed(p0 + e) - closed(p0 - e)) / (2 * h)
        np.testing.assert_allclose(Pi[:, :, i], fd, atol=1e-6)
        # Θ_k = K_k Π_k is the input sensitivity
        np.testing.assert_allclose(Theta[:, :, i], np.einsum("kij,kj->ki", K, fd[:-1]), atol=1e-6)
    Psi = compute_psi(b.Fx)
    np.testing.assert_allclose(Psi[N], np.linalg.matrix_power(b.Fx[0], N), atol=1e-12)


def test_numdiff_twin_used_for_sensitivities(rng):
    m = LinearToyModel(0.01)
    nd = ActionModelNumDiff(m)
    d, dn = m.create_data(), nd.create_data()
    x, u = rng.normal(size=2), rng.normal(size=2)
    m.calc_diff(d, x, u, m.p_nominal)
    nd.calc_diff(dn, x, u, m.p_nominal)
    np.testing.assert_allclose(d.Fp, dn.Fp, atol=1e-8)
