"""The source registry and the installable ``plugins/superr-wind`` entry-point plugin.

The plugin is pip-installed into the running interpreter's environment (and left there, so
the CLI and other tests can use ``wind_gust``); entry-point discovery is checked in fresh
subprocesses, since this process's registry may already have read its entry points.
"""

from __future__ import annotations

import importlib
import importlib.metadata
import importlib.util
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import superr
import superr.warnings
from superr.actions import ActionModelAbstract, LinearToyModel
from superr.constraints import HalfSpace
from superr.registry import Registry
from superr.uncertainty import (
    SOURCES,
    PropagationContext,
    UncertaintySource,
    get_source,
    register_source,
)

PLUGIN = Path(__file__).resolve().parents[1] / "plugins" / "superr-wind"


# ---------------------------------------------------------------------------------------------
# the registry
# ---------------------------------------------------------------------------------------------
@pytest.fixture
def scratch_name():
    name = "test_plugin_scratch_source"
    yield name
    SOURCES.unregister(name)


def _source_class():
    class Scratch(UncertaintySource):
        def contribute(self, ctx, data):
            raise NotImplementedError

    return Scratch


def test_registered_source_is_found_by_name(scratch_name):
    cls = register_source(name=scratch_name)(_source_class())
    assert get_source(scratch_name) is cls
    assert cls.name == scratch_name
    assert scratch_name in superr.uncertainty.available_sources()
    register_source(cls, name=scratch_name)  # the same class again is no clash


def test_duplicate_name_is_a_registry_error(scratch_name):
    register_source(name=scratch_name)(_source_class())
    with pytest.raises(superr.RegistryError, match=scratch_name):
        register_source(name=scratch_name)(_source_class())
    other = register_source(name=scratch_name, replace=True)(_source_class())
    assert get_source(scratch_name) is other


def test_unknown_name_lists_available_sources():
    with pytest.raises(superr.UnknownNameError) as err:
        get_source("no_such_source")
    assert isinstance(err.value, ValueError)
    for name in ("state_estimate", "parameters", "process_noise"):
        assert name in str(err.value) and name in err.value.available
    assert "no_such_source" in str(err.value)


def test_broken_entry_point_warns_and_is_skipped(monkeypatch):
    group = "superr.uncertainty"
    eps = [importlib.metadata.EntryPoint("broken", "superr_no_such_module_xyz:Thing", group),
           importlib.metadata.EntryPoint("good", "superr.uncertainty.sources:StateEstimate",
                                         group)]
    calls = []

    def fake_entry_points(**kw):
        calls.append(kw)
        return [ep for ep in eps if kw.get("group") == ep.group]

    monkeypatch.setattr(importlib.metadata, "entry_points", fake_entry_points)
    reg = Registry("uncertainty source", group=group)
    assert calls == []  # lazy: nothing read before the first lookup
    with pytest.warns(superr.warnings.PluginWarning, match="broken"):
        names = reg.names()
    assert names == ["good"] and "broken" not in reg
    assert reg.get("good").__name__ == "StateEstimate"
    assert len(calls) == 1  # read once
    with pytest.raises(superr.UnknownNameError, match="good"):
        reg.get("broken")


def test_import_superr_reads_no_entry_points():
    code = ("import sys, superr, superr.uncertainty as su\n"
            "assert 'superr_wind' not in sys.modules, 'superr_wind imported by import superr'\n"
            "assert not su.SOURCES._entry_points_loaded\n"
            "print('ok')")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "ok"


# ---------------------------------------------------------------------------------------------
# the installed plugin
# ---------------------------------------------------------------------------------------------
def _can_build_without_isolation() -> bool:
    """setuptools builds wheels by itself from 70.1 on; before, it needs ``wheel``."""
    if importlib.util.find_spec("setuptools") is None:
        return False
    if importlib.util.find_spec("wheel") is not None:
        return True
    major, minor = (int(v) for v in importlib.metadata.version("setuptools").split(".")[:2])
    return (major, minor) >= (70, 1)


@pytest.fixture(scope="module")
def wind(tmp_path_factory):
    """Install superr-wind (from a copy: the build leaves no files in the repository)."""
    src = tmp_path_factory.mktemp("plugin") / "superr-wind"
    shutil.copytree(PLUGIN, src, ignore=shutil.ignore_patterns("build", "*.egg-info",
                                                               "__pycache__"))
    cmd = [sys.executable, "-m", "pip", "install", "--no-deps", "--force-reinstall", "-q"]
    if _can_build_without_isolation():
        cmd.append("--no-build-isolation")  # offline with the environment's setuptools
    out = subprocess.run(cmd + [str(src)], capture_output=True, text=True, timeout=240)
    assert out.returncode == 0, f"{' '.join(cmd)} failed:\n{out.stdout}\n{out.stderr}"
    importlib.invalidate_caches()
    return importlib.import_module("superr_wind")


def test_plugin_found_through_entry_point(wind):
    code = ("import sys, superr.uncertainty as su\n"
            "cls = su.get_source('wind_gust')\n"
            "assert cls.__module__ == 'superr_wind' and cls.__name__ == 'WindGust'\n"
            "assert issubclass(cls, su.UncertaintySource)\n"
            "assert 'superr-wind' in su.SOURCES.origin('wind_gust')\n"
            "assert 'pinocchio' not in sys.modules and 'superr.solver' not in sys.modules\n"
            "print('ok')")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "ok"


def test_cli_lists_plugin(wind):
    out = subprocess.run([sys.executable, "-m", "superr.cli", "sources"], capture_output=True,
                         text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    lines = {ln.split()[0]: ln for ln in out.stdout.splitlines() if ln.strip()}
    assert "wind_gust" in lines and "superr_wind:WindGust" in lines["wind_gust"]
    assert "state_estimate" in lines


class DoubleIntegrator(ActionModelAbstract):
    """A point mass: state [p (3), v (3)] [m, m/s], input force (3) [N], parameter [m]."""

    parameter_names = ("m",)

    def __init__(self, dt=0.1, mass=1.5):
        super().__init__(6, nu=3, npar=1, dt=dt, p_nominal=[mass])

    def matrices(self, m):
        A = np.eye(6)
        A[:3, 3:] = self.dt * np.eye(3)
        B = np.zeros((6, 3))
        B[3:] = self.dt / m * np.eye(3)
        return A, B

    def calc(self, data, x, u, p):
        A, B = self.matrices(p[0])
        data.xnext[:] = A @ x + B @ u

    def calc_diff(self, data, x, u, p):
        A, B = self.matrices(p[0])
        data.xnext[:] = A @ x + B @ u
        data.Fx[:], data.Fu[:] = A, B
        data.Fp[:, 0] = 0.0
        data.Fp[3:, 0] = -self.dt / p[0] ** 2 * u


def _monte_carlo(model, xs, us, K, G, Sd, n, rng):
    """Disturbed rollouts x⁺ = A x + B u + G d, u = ū + K (x - x̄): sample covariances."""
    A, B = model.matrices(model.p_nominal[0])
    d = rng.multivariate_normal(np.zeros(len(Sd)), Sd, size=n)
    X = np.tile(xs[0], (n, 1))
    Sx, Su = [np.cov(X.T)], []
    for k in range(len(us)):
        U = us[k] + (0.0 if K is None else (X - xs[k]) @ K[k].T)
        Su.append(np.cov(U.T))
        X = X @ A.T + U @ B.T + d @ G.T
        Sx.append(np.cov(X.T))
    return np.array(Sx), np.array(Su)


def _rel(a, b):
    return np.linalg.norm(a - b) / np.linalg.norm(b)


@pytest.mark.parametrize("closed_loop", [False, True])
def test_wind_covariance_matches_monte_carlo(wind, closed_loop):
    rng = np.random.default_rng(7)
    model, N = DoubleIntegrator(), 12
    problem = superr.ShootingProblem(model, N)
    us = rng.normal(0.0, 1.0, size=(N, 3))
    xs = problem.rollout(rng.normal(size=6), us)
    lin = problem.linearize(xs, us, model.p_nominal)
    K = None
    if closed_loop:  # a PD law on position and velocity error, slightly different per knot
        gains = np.hstack([-2.0 * np.eye(3), -3.0 * np.eye(3)])
        K = np.stack([gains * (1.0 + 0.05 * k) for k in range(N)])
    src = wind.WindGust(sigma=[0.5, 0.3])
    data = src.create_data(problem)
    ctx = PropagationContext(problem, xs, us, model.p_nominal, lin.Fx, lin.Fu, lin.Fp, K)
    c = src.contribute(ctx, data)
    assert c.Sx.shape == (N + 1, 6, 6) and np.all(c.Sx[0] == 0.0)
    G = src.input_matrix(model)
    assert G.shape == (6, 2) and np.allclose(G[[3, 4], [0, 1]], 0.1 / 1.5)
    assert np.count_nonzero(G) == 2
    Sx, Su = _monte_carlo(model, xs, us, K, G, src.Sd, 40000, rng)
    for k in range(1, N + 1):
        assert _rel(Sx[k], c.Sx[k]) < 0.04, k
    assert np.allclose(c.Sx[:, 2, :], 0.0) and np.allclose(c.Sx[:, 5, :], 0.0)  # no wind in z
    if closed_loop:
        assert c.Su.shape == (N, 3, 3) and np.all(c.Su[0] == 0.0)
        for k in range(1, N):
            assert _rel(Su[k], c.Su[k]) < 0.04, k
    else:
        assert c.Su is None


def test_wind_in_a_solve_tightens_the_plan(wind):
    model = DoubleIntegrator()
    wall = HalfSpace([0.0, 1.0], 0.3, indices=[0, 1], name="wall")   # y <= 0.3
    cost = superr.costs.QuadraticCost(R=1e-3, QT=100.0, x_ref=[1.0, 0.4, 0, 0, 0, 0])
    problem = superr.ShootingProblem(model, 15, cost, [wall])
    solver = superr.Solver(problem)
    x0 = np.zeros(6)
    det = solver.solve(x0)
    rob = solver.solve(x0, sources=[wind.WindGust(sigma=0.5)], delta=0.05, xs=det.xs,
                       us=det.us)
    assert det.status == rob.status == "solved"
    assert set(rob.contributions) == {"wind_gust"}
    assert np.max(det.xs[:, 1]) == pytest.approx(0.3, abs=1e-6)
    sd_y = np.sqrt(rob.Sx[1:, 1, 1])
    assert np.all(rob.xs[1:, 1] <= 0.3 - 1.6 * sd_y + 1e-6)  # Φ⁻¹(0.95) ≈ 1.645


def test_wind_validation(wind):
    toy = superr.ShootingProblem(LinearToyModel(), 5)
    with pytest.raises(superr.InputError, match="velocity_rows"):
        wind.WindGust(0.1, mass=1.0).create_data(toy)     # rows 3, 4 beyond ndx = 2
    with pytest.raises(superr.InputError, match="mass"):
        wind.WindGust(0.1, velocity_rows=(0, 1)).create_data(toy)   # no mass parameter
    src = wind.WindGust(0.1, velocity_rows=(0, 1), mass=2.0)
    src.create_data(toy)
    assert np.allclose(src.input_matrix(toy.model), 0.01 / 2.0 * np.eye(2))
    for bad in (dict(sigma=-1.0), dict(sigma=[0.1, 0.2, 0.3]), dict(sigma=0.1, axes=(0, 3)),
                dict(sigma=0.1, axes=(0, 0)), dict(sigma=0.1, mass=0.0)):
        with pytest.raises(superr.InputError):
            wind.WindGust(**bad)


def test_racetrack_uses_plugin_source_by_name(wind):
    """`superr racetrack --source wind_gust:SIGMA` adds the plugin to SuperR-MPC's sources."""
    code = """
import numpy as np
from superr.experiments import racetrack as rt
from superr.experiments.closed_loop import build_mpc, hover_state, P_NOMINAL
from superr import Estimate
extra = rt.extra_sources(["wind_gust:0.5"])
assert type(extra[0]).__name__ == "WindGust"
sig = []
for ex in ((), extra):
    mpc = build_mpc("SuperR-MPC", rt.walls(), N=20, dt=0.025, control_dt=0.01, delta=0.02,
                    Sp=5e-4 * np.eye(4), extra_sources=ex)
    x = hover_state([0, 0, 1])
    mpc.problem.set_reference(x_ref=rt.make_reference(20, 0.025)(0.0))
    mpc.reset(x, P_NOMINAL)
    r = mpc.step(Estimate(x=x, Sx=1e-4 * np.eye(12), p=P_NOMINAL), t=0.0)
    sig.append(r.Sx[-1, 0, 0])
assert sig[1] > sig[0] * 1.01, sig
recs = rt.run(trials=1, methods=["SuperR-MPC"], sources=["wind_gust:0.5"],
              settings={"T": 0.3}, workers=1, progress=False)
assert recs[0]["spec"]["sources"] == ["wind_gust:0.5"] and recs[0]["result"]["success"]
print("ok")
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip().endswith("ok")
    bad = subprocess.run([sys.executable, "-m", "superr.cli", "racetrack", "--trials", "1",
                          "--source", "no_such_source", "--quiet", "--no-record"],
                         capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "source: expected one of" in bad.stderr
