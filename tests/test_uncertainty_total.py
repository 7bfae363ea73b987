"""The sum of the sources' contributions (superr.uncertainty.total) and the batched kernels.

The paper's three sources offer one compiled kernel (``PAPER_KERNEL``); these tests hold it
to the general path (every source's own ``contribute``, summed by the loop) to the bit, and
run a plugin source's own batched kernel through the same contract.
"""

import itertools

import numpy as np
import pytest

import superr
from superr.uncertainty import Contribution, ProcessNoise, UncertaintySource
from superr.uncertainty.base import BatchKernel
from superr.uncertainty.sources import PAPER_KERNEL
from superr.uncertainty.total import _batched


def _quadrotor_plan(closed):
    """The quadrotor MPC (N 8) linearised at hover, with gains if ``closed``."""
    from superr.experiments import racetrack as rt
    from superr.experiments.closed_loop import build_mpc

    mpc = build_mpc("SuperR-MPC", rt.walls(), N=8, dt=0.025, control_dt=0.01, delta=0.02,
                    Sp=5e-4 * np.eye(4))
    solver, pb = mpc.solver, mpc.problem
    us = np.tile(pb.model.hover_input(), (8, 1))
    xs = pb.rollout(pb.model.state.zero() + np.r_[np.zeros(2), 1.0, np.zeros(10)], us)
    lin = solver.linearize(xs, us, pb.model.p_nominal)
    K = solver.gains(lin, None, solver.structure) if closed else None
    return mpc, lin, K


def _ctx(pb, lin, K):
    return superr.uncertainty.PropagationContext(pb, lin.xs, lin.us, lin.p, lin.Fx, lin.Fu,
                                                 lin.Fp, K)


def _general_uncertainty(solver, lin, bound, K, monkeypatch):
    """:meth:`Solver.uncertainty` with every source's own ``contribute`` (nothing batched)."""
    with monkeypatch.context() as m:
        m.setattr(PAPER_KERNEL, "contribute_batch", lambda *a: None)
        return solver.uncertainty(lin, bound, 0.02, K)


def _same(a, b):
    return (a is None and b is None) or np.array_equal(a, b)


@pytest.mark.parametrize("closed", [False, True])
def test_paper_sources_in_one_call_equal_their_own_contribute(closed, monkeypatch):
    """The paper's three sources computed in one compiled call give each source's own
    ``contribute`` to the bit (open loop and with gains), in order, beside other sources
    (a second process noise, computed by its own ``contribute``); a subclass that
    overrides ``contribute`` offers no kernel."""
    mpc, lin, K = _quadrotor_plan(closed)

    class MyNoise(ProcessNoise):
        def contribute(self, ctx, data):
            return super().contribute(ctx, data)

    solver, pb = mpc.solver, mpc.problem
    assert MyNoise(1e-5).batch_kernel() is None
    assert ProcessNoise(1e-5, closed_loop=True).batch_kernel() is None
    extra = solver.bind([ProcessNoise(1e-5 * np.eye(12)), MyNoise(2e-5 * np.eye(12))])
    bound = mpc.bound[:2] + extra[:1] + mpc.bound[2:] + extra[1:]
    fused, totals = _batched(_ctx(pb, lin, K), bound)
    assert [c is None for c in fused] == [False, False, False, True, True]  # 2nd noise
    assert totals is None  # other sources: the loop sums
    ctx = _ctx(pb, lin, K)
    for c, b in zip(fused, bound, strict=True):
        if c is not None:
            ref = b.source.contribute(ctx, b.data)
            assert _same(c.Sx, ref.Sx) and _same(c.Su, ref.Su), b.name
    u = solver.uncertainty(lin, bound, 0.02, K)
    ref = _general_uncertainty(solver, lin, bound, K, monkeypatch)
    assert list(u.contributions) == list(ref.contributions) and len(u.contributions) == 5
    assert np.array_equal(u.Sx, ref.Sx) and np.array_equal(u.Su, ref.Su)
    for a, r in zip(u.backoffs, ref.backoffs, strict=True):
        assert np.array_equal(a, r)


@pytest.mark.parametrize("closed", [False, True])
def test_fused_sums_and_checks_equal_the_general_path(closed, monkeypatch):
    """With only the paper's sources bound (any of them, in any order), the kernel's summed
    Σ^x (added in bound order), Σ^u and value check give what the general loop gives,
    to the bit: the contributions, their labels, the sums (the source's own array when it
    is alone) and the back-offs."""
    mpc, lin, K = _quadrotor_plan(closed)
    solver = mpc.solver
    for r in (1, 2, 3):
        for bound in itertools.permutations(mpc.bound, r):
            bound = list(bound)
            assert _batched(_ctx(mpc.problem, lin, K), bound)[1] is not None  # all fused
            u = solver.uncertainty(lin, bound, 0.02, K)
            ref = _general_uncertainty(solver, lin, bound, K, monkeypatch)
            assert list(u.contributions) == list(ref.contributions)
            for c, rc in zip(u.contributions.values(), ref.contributions.values(),
                             strict=True):
                assert _same(c.Sx, rc.Sx) and _same(c.Su, rc.Su)
            for part in ("Sx", "Su"):
                a, b = getattr(u, part), getattr(ref, part)
                assert _same(a, b), (r, part)
                alone = [getattr(c, part) for c in u.contributions.values()
                         if getattr(c, part) is not None]
                assert (len(alone) == 1) == (a is not None and a is alone[0])
            assert u.Se == {} and ref.Se == {}
            for a, b in zip(u.backoffs, ref.backoffs, strict=True):
                assert np.array_equal(a, b)


@pytest.mark.parametrize("bad", [np.nan, -1.0])
def test_fused_check_names_the_failing_source_as_the_general_path(bad, monkeypatch):
    """A covariance the kernel's check rejects (non-finite, a negative diagonal) raises the
    general path's error, naming the same source; the description stays untouched."""
    mpc, lin, K = _quadrotor_plan(True)
    solver = mpc.solver
    bound = solver.bind([b.source for b in mpc.bound])
    Sp = bound[1].data.Sigma.copy()
    Sp[1, 1] = bad
    bound[1].data.Sigma = Sp
    errors = []
    for run in (solver.uncertainty,
                lambda *a: _general_uncertainty(solver, *a[:2], a[3], monkeypatch)):
        with pytest.raises(superr.CovarianceError) as e:
            run(lin, bound, 0.02, K)
        errors.append(str(e.value))
    assert errors[0] == errors[1] and "parameters" in errors[0]
    assert np.isfinite(mpc.bound[1].source.Sigma).all()


class _Scaled(UncertaintySource):
    """A plugin source: a constant state covariance ``s I`` at every knot but the first."""

    name = "scaled"

    def __init__(self, s):
        self.s = s

    def contribute(self, ctx, data):
        n = ctx.problem.model.ndx
        Sx = np.zeros((ctx.N + 1, n, n))
        Sx[1:] = self.s * np.eye(n)
        return Contribution(Sx=Sx)

    def batch_kernel(self):
        return _SCALED_KERNEL


class _ScaledKernel(BatchKernel):
    """All ``_Scaled`` sources in one call; counts its calls and what it was given."""

    def __init__(self):
        self.calls = []

    def contribute_batch(self, ctx, members, whole):
        self.calls.append((len(members), whole))
        n = ctx.problem.model.ndx
        base = np.zeros((ctx.N + 1, n, n))
        base[1:] = np.eye(n)
        cs = [Contribution(Sx=b.source.s * base) for b in members]
        return cs, None


_SCALED_KERNEL = _ScaledKernel()


def test_a_plugin_source_offers_its_own_batched_kernel(monkeypatch):
    """Two plugin sources sharing a kernel are computed in one call beside the paper's
    sources (their own kernel), and the sum is what every ``contribute`` gives."""
    mpc, lin, K = _quadrotor_plan(False)
    solver = mpc.solver
    bound = mpc.bound + solver.bind([_Scaled(1e-4), _Scaled(3e-4)])
    _SCALED_KERNEL.calls.clear()
    u = solver.uncertainty(lin, bound, 0.02, K)
    assert _SCALED_KERNEL.calls == [(2, False)]
    assert list(u.contributions) == ["state_estimate", "parameters", "process_noise",
                                     "scaled", "scaled#2"]
    with monkeypatch.context() as m:
        m.setattr(_SCALED_KERNEL, "contribute_batch", lambda *a: None)
        ref = _general_uncertainty(solver, lin, bound, K, monkeypatch)
    np.testing.assert_allclose(u.Sx, ref.Sx, rtol=1e-12, atol=0)
    assert np.array_equal(u.contributions["scaled#2"].Sx, ref.contributions["scaled#2"].Sx)
    assert u.Sx[3, 0, 0] == pytest.approx(ref.Sx[3, 0, 0])
    assert u.Sx[3, 0, 0] > mpc.solver.uncertainty(lin, mpc.bound, 0.02, K).Sx[3, 0, 0] + 3.9e-4


def test_a_wrong_contribution_from_a_kernel_is_named_like_one_from_contribute(monkeypatch):
    """A batched kernel's contribution of the wrong shape meets the general checks."""
    mpc, lin, K = _quadrotor_plan(False)
    bound = mpc.solver.bind([_Scaled(1e-4)])
    with monkeypatch.context() as m:
        m.setattr(_SCALED_KERNEL, "contribute_batch",
                  lambda ctx, members, whole: ([Contribution(Sx=np.zeros((2, 2, 2)))], None))
        with pytest.raises(superr.ShapeError, match="scaled: Sx"):
            mpc.solver.uncertainty(lin, bound, 0.02, K)
