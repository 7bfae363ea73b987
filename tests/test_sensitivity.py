"""Propagated covariances against Monte Carlo, and sensitivities against finite differences."""

import numpy as np
import pytest

import superr
from superr.actions import ActionModelNumDiff, LinearToyModel, QuadrotorModel
from superr.experiments import toy
from superr.sensitivity import compute_pi_theta, compute_psi, propagate, propagate_noise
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
    parts = {k: s.contribute(ctx, s.create_data(problem)).Sx for k, s in srcs.items()}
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


# ---------------------------------------------------------------------------------------------
# the public recursion: propagate
# ---------------------------------------------------------------------------------------------
def _loop(Fx, forcing, Fu, K, initial):
    """The Γ recursion written out plainly (Γ_{k+1} = Fx Γ + Fu K Γ + B_k)."""
    N, n, _ = Fx.shape
    G = [initial]
    Gu = []
    for k in range(N):
        nxt = Fx[k] @ G[k]
        if K is not None:
            Gu.append(K[k] @ G[k])
            nxt = nxt + Fu[k] @ Gu[k]
        if forcing is not None:
            nxt = nxt + (forcing if forcing.ndim == 2 else forcing[k])
        G.append(nxt)
    return np.array(G), (np.array(Gu) if K is not None else None)


@pytest.mark.parametrize("closed", [False, True], ids=["open", "closed"])
@pytest.mark.parametrize("kind", ["per_knot", "constant", "none"])
def test_propagate_matches_a_hand_rolled_loop(rng, closed, kind):
    N, n, nu, m = 9, 5, 2, 3
    Fx = np.eye(n) + 0.2 * rng.normal(size=(N, n, n))
    Fu = rng.normal(size=(N, n, nu))
    K = 0.5 * rng.normal(size=(N, nu, n)) if closed else None
    forcing = {"per_knot": rng.normal(size=(N, n, m)), "constant": rng.normal(size=(n, m)),
               "none": None}[kind]
    initial = rng.normal(size=(n, m)) if kind != "per_knot" else None
    G, Gu = propagate(Fx, forcing, Fu=Fu, K=K, initial=initial)
    G0 = np.zeros((n, m)) if initial is None else initial
    ref, ref_u = _loop(Fx, forcing, Fu, K, G0)
    assert G.shape == (N + 1, n, m)
    np.testing.assert_allclose(G, ref, rtol=1e-13, atol=1e-13)
    if closed:
        assert Gu.shape == (N, nu, m)
        np.testing.assert_allclose(Gu, ref_u, rtol=1e-13, atol=1e-13)
    else:
        assert Gu is None
    if initial is not None:
        assert not np.shares_memory(G, initial)


def test_psi_and_pi_theta_are_propagate(rng):
    """compute_psi / compute_pi_theta give exactly propagate's numbers (same loop)."""
    N, n, nu, npar = 20, 12, 4, 4
    Fx = np.eye(n) + 0.1 * rng.normal(size=(N, n, n))
    Fu, Fp = rng.normal(size=(N, n, nu)), rng.normal(size=(N, n, npar))
    K = rng.normal(size=(N, nu, n))
    np.testing.assert_array_equal(compute_psi(Fx), propagate(Fx, initial=np.eye(n))[0])
    Pi, Theta = compute_pi_theta(Fx, Fu, Fp, K)
    G, Gu = propagate(Fx, Fp, Fu=Fu, K=K)
    np.testing.assert_array_equal(Pi, G)
    np.testing.assert_array_equal(Theta, Gu)
    Pi, Theta = compute_pi_theta(Fx, Fu, Fp)
    np.testing.assert_array_equal(Pi, propagate(Fx, Fp)[0])
    assert Theta.shape == (N, nu, npar) and not Theta.any()  # open loop: Θ = 0


def _closed_loop(model, x0, xbar, ubar, K, p):
    """Rollout from x0 with u_k = ū_k + K_k (x_k ⊖ x̄_k) (K = None: open loop)."""
    xs, x, d = [x0], x0, model.create_data()
    for k in range(len(ubar)):
        u = ubar[k] if K is None else ubar[k] + K[k] @ model.difference(xbar[k], x)
        model.calc(d, x, u, p)
        x = d.xnext.copy()
        xs.append(x)
    return xs


def _fd_sensitivities(model, x0, ubar, K, p, h=1e-6):
    """∂x_k/∂x_0 (tangent) and ∂x_k/∂p of the closed-loop rollout, by central differences."""
    xbar = model.rollout(x0, ubar, p)

    def dk(plus, minus, step):
        return np.array([model.difference(b, a) - model.difference(b, c)
                         for a, b, c in zip(plus, xbar, minus, strict=True)]) / (2 * step)

    Psi = np.stack([dk(_closed_loop(model, model.integrate(x0, h * e), xbar, ubar, K, p),
                       _closed_loop(model, model.integrate(x0, -h * e), xbar, ubar, K, p), h)
                    for e in np.eye(model.ndx)], -1)
    Pi = np.stack([dk(_closed_loop(model, x0, xbar, ubar, K, p + h * e),
                      _closed_loop(model, x0, xbar, ubar, K, p - h * e), h)
                   for e in np.eye(model.npar)], -1)
    return xbar, Psi, Pi


def _toy_case(rng):
    model, N = LinearToyModel(0.01), 15
    return model, np.array([0.0, 0.1]), rng.normal(size=(N, 2)), model.p_nominal, \
        0.5 * rng.normal(size=(N, 2, 2))


def _quadrotor_case(rng):
    """A rotated, moving quadrotor with a CoM offset, rotors near hover, a loose PD law."""
    model, N = QuadrotorModel(0.025), 10
    q = np.array([0.9, 0.2, -0.3, 0.1])
    x0 = np.concatenate([[0.1, -0.2, 1.0], [0.3, -0.1, 0.2], q / np.linalg.norm(q),
                         [0.2, -0.4, 0.3]])
    us = model.hover_input(1.1) + 100.0 * rng.normal(size=(N, 4))  # [rpm]
    p = np.array([1.1, 0.01, -0.02, 0.015])
    K = 20.0 * rng.normal(size=(N, 4, 12))  # [rpm per tangent unit]
    return model, x0, us, p, K


@pytest.mark.parametrize("make", [_toy_case, _quadrotor_case], ids=["toy", "quadrotor"])
@pytest.mark.parametrize("closed", [False, True], ids=["open", "closed"])
def test_propagate_against_finite_differences_of_a_rollout(rng, make, closed):
    """Ψ = ∂x_k/∂x_0 and Π = ∂x_k/∂p of the rollout u_k = ū_k + K_k (x_k ⊖ x̄_k)."""
    model, x0, us, p, K = make(rng)
    K = K if closed else None
    xbar, Psi_fd, Pi_fd = _fd_sensitivities(model, x0, us, K, p)
    b = model.create_batch_data(len(us))
    model.calc_diff_batch(b, xbar[:-1], us, p)
    Psi, Psi_u = propagate(b.Fx, initial=np.eye(model.ndx), Fu=b.Fu, K=K)
    Pi, Theta = propagate(b.Fx, b.Fp, Fu=b.Fu, K=K)
    scale = max(1.0, np.abs(Psi_fd).max())
    np.testing.assert_allclose(Psi, Psi_fd, rtol=1e-5, atol=1e-6 * scale)
    np.testing.assert_allclose(Pi, Pi_fd, rtol=1e-5, atol=1e-6 * max(1.0, np.abs(Pi_fd).max()))
    if closed:  # Γ^u_k = K_k Γ_k is the input's sensitivity
        np.testing.assert_allclose(Theta, np.einsum("kij,kjl->kil", K, Pi_fd[:-1]),
                                   rtol=1e-5, atol=1e-6 * max(1.0, np.abs(Theta).max()))
    else:
        assert Psi_u is None and Theta is None
        np.testing.assert_array_equal(Psi, compute_psi(b.Fx))


@pytest.mark.parametrize("call, argument", [
    (lambda F, B, U, K: propagate(F[0], B), "Fx"),
    (lambda F, B, U, K: propagate(F[:, :, :2], B), "Fx"),
    (lambda F, B, U, K: propagate(F, B[:, :2]), "forcing"),
    (lambda F, B, U, K: propagate(F, B[:3]), "forcing"),
    (lambda F, B, U, K: propagate(F), "forcing"),
    (lambda F, B, U, K: propagate(F, B, initial=np.eye(3)), "initial"),
    (lambda F, B, U, K: propagate(F, B, K=K), "Fu"),
    (lambda F, B, U, K: propagate(F, B, Fu=U[1:], K=K), "Fu"),
    (lambda F, B, U, K: propagate(F, B, Fu=U, K=K[:, :, :2]), "K"),
    (lambda F, B, U, K: propagate(F, "big", Fu=U, K=K), "forcing"),
])
def test_propagate_bad_input_names_the_argument(rng, call, argument):
    F, B = rng.normal(size=(5, 4, 4)), rng.normal(size=(5, 4, 2))
    U, K = rng.normal(size=(5, 4, 3)), rng.normal(size=(5, 3, 4))
    with pytest.raises(superr.InputError) as err:
        call(F, B, U, K)
    assert err.value.argument == argument, str(err.value)


@pytest.mark.parametrize("closed", [False, True])
def test_paper_covariances_totals_and_check(rng, closed):
    """:func:`superr.sensitivity.paper_covariances`: each term as its own function gives it,
    the total the IEEE sums in the order asked for (``last`` added last), one term its own
    total, several without ``last`` none; ``ok`` false for a negative diagonal; None with the
    NumPy kernels."""
    from superr import kernels
    from superr.sensitivity import paper_covariances, pi_theta_covariance, propagate_covariance

    N, n, nu, npar = 6, 5, 2, 3
    Fx = np.eye(n) + 0.1 * rng.standard_normal((N, n, n))
    Fu, Fp = rng.standard_normal((N, n, nu)), rng.standard_normal((N, n, npar))
    K = 0.1 * rng.standard_normal((N, nu, n)) if closed else None
    S0, SQ = np.diag(rng.uniform(0.1, 1, n)), np.diag(rng.uniform(0.1, 1, n))
    Sp = np.diag(rng.uniform(0.1, 1, npar))
    with kernels.use_kernels("numba"):
        terms = {1: propagate_covariance(Fx, S0), 2: pi_theta_covariance(Fx, Fu, Fp, K, Sp)[2:],
                 4: propagate_noise(Fx, SQ)}
        for which in range(1, 8):
            args = [S if which & k else None for k, S in ((1, S0), (2, Sp), (4, SQ))]
            kinds = [k for k in (1, 2, 4) if which & k]
            for last in [0, *kinds]:
                est, par, noise, total, ok = paper_covariances(Fx, Fu, Fp, K, *args, last=last)
                assert ok
                for k, got in ((1, est), (2, par), (4, noise)):
                    want = terms[k] if which & k else None
                    assert (got is None) == (want is None)
                    if k == 2 and got is not None:
                        assert all(np.array_equal(a, b) for a, b in zip(got, want, strict=True))
                    elif got is not None:
                        assert np.array_equal(got, want)
                xs = {1: est, 2: par[0] if par else None, 4: noise}
                if len(kinds) == 1:
                    assert total is xs[kinds[0]]
                elif not last:
                    assert total is None
                else:
                    first = [xs[k] for k in kinds if k != last]
                    want = first[0] + first[1] if len(first) == 2 else first[0]
                    assert np.array_equal(total, want + xs[last])
        bad = np.diag([1.0, -1.0, 1.0])
        assert not paper_covariances(Fx, Fu, Fp, K, S0, bad, SQ, last=4)[4]
    with kernels.use_kernels("numpy"):
        assert paper_covariances(Fx, Fu, Fp, K, S0, Sp, SQ, last=4) is None
