"""superr as a user installs it: a wheel in a fresh venv, far from the source tree.

``python -m build`` makes an sdist and, from it, a wheel; the wheel goes into a new venv
with its core dependencies only (numpy, scipy, pin, qpsolvers, piqp), where the toy and the
racetrack must run and everything of an extra must answer with one line naming it. Then
``<wheel>[all]`` goes into the same venv: ``--version``, the figures, the HTML replay (with
the quadrotor mesh of example-robot-data) and the ``superr-wind`` plugin's entry point.

Needs PyPI (pip's cache makes it quick: about a minute). The tests of this module share one
venv and run in file order (core first, then the extras); deselect the module with
``pytest --ignore tests/test_wheel.py``.
"""

from __future__ import annotations

import os
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
PACKAGE = REPO / "superr"
PLUGIN = REPO / "plugins" / "superr-wind"
VIZ_HINT = "pip install 'superr[viz]'"


def _env() -> dict:
    env = {k: v for k, v in os.environ.items() if not k.startswith(("PYTHON", "VIRTUAL_ENV"))}
    env.update(MPLBACKEND="Agg", PIP_DISABLE_PIP_VERSION_CHECK="1", PIP_NO_INPUT="1")
    return env


def _run(args, cwd, check=True) -> subprocess.CompletedProcess:
    res = subprocess.run([str(a) for a in args], cwd=cwd, env=_env(), text=True,
                         capture_output=True, stdin=subprocess.DEVNULL)
    if check and res.returncode != 0:
        pytest.fail(f"{' '.join(map(str, args))} exited {res.returncode}\n"
                    f"--- stdout\n{res.stdout[-4000:]}\n--- stderr\n{res.stderr[-4000:]}")
    return res


class Venv:
    """A fresh venv with the wheel installed; ``cwd`` is an empty folder (no source tree)."""

    def __init__(self, root: Path, wheel: Path):
        self.root, self.wheel = root, wheel
        self.cwd = root / "work"
        self.cwd.mkdir()
        _run([sys.executable, "-m", "venv", root / "venv"], cwd=root)
        self.bin = root / "venv" / "bin"
        self.with_extras = False
        self.pip("install", "--quiet", wheel)

    def pip(self, *args):
        # no byte-compiling of the dependencies (matplotlib, distributed...): half the time
        return _run([self.bin / "python", "-m", "pip", *args, "--no-compile",
                     "--disable-pip-version-check"], cwd=self.cwd)

    def python(self, code: str, check=True):
        return _run([self.bin / "python", "-c", code], cwd=self.cwd, check=check)

    def superr(self, *args, check=True):
        return _run([self.bin / "superr", *args], cwd=self.cwd, check=check)


@pytest.fixture(scope="module")
def dist(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("dist")
    _run([sys.executable, "-m", "build", "--outdir", out, REPO], cwd=out)
    return out


@pytest.fixture(scope="module")
def wheel(dist) -> Path:
    wheels = sorted(dist.glob("superr-*.whl"))
    assert len(wheels) == 1, f"expected one wheel in {dist}, found {wheels}"
    return wheels[0]


@pytest.fixture(scope="module")
def venv(tmp_path_factory, wheel) -> Venv:
    return Venv(tmp_path_factory.mktemp("venv"), wheel)


def test_build_makes_an_sdist_and_a_wheel_with_the_package_data(dist, wheel):
    assert len(list(dist.glob("superr-*.tar.gz"))) == 1
    names = set(zipfile.ZipFile(wheel).namelist())
    shipped = [p.relative_to(REPO).as_posix() for p in PACKAGE.rglob("*")
               if p.is_file() and "__pycache__" not in p.parts and p.suffix != ".pyc"]
    missing = [p for p in shipped if p not in names]
    assert not missing, f"files of superr/ missing from the wheel: {missing}"
    assert "superr/py.typed" in names
    assert not any(n.startswith(("tests/", "examples/", "docs/", "plugins/")) for n in names)
    entry = next(n for n in names if n.endswith(".dist-info/entry_points.txt"))
    assert "superr = superr.cli:main" in zipfile.ZipFile(wheel).read(entry).decode()


def test_core_install_solves_and_names_the_missing_extras(venv):
    assert not venv.with_extras, "run this module in file order: core before the extras"
    res = venv.python("import superr, importlib.util as u; print(superr.__file__); "
                      "print(superr.__version__); "
                      "print([m for m in ('matplotlib', 'meshcat', 'tqdm')"
                      " if u.find_spec(m)])")
    path, version, extras = res.stdout.split("\n")[:3]
    assert Path(path).is_relative_to(venv.root / "venv"), path  # the wheel, not the tree
    assert version == _metadata_version(venv)
    assert extras == "[]", f"the core install pulled in {extras}"
    # a URDF robot from the core install (example-robot-data is a core dependency)
    panda = venv.python("import superr.robots as r; print(r.load('panda', dt=0.02).model.nu)")
    assert panda.stdout.strip() == "7"

    toy = venv.superr("toy", "--trials", "20", "--quiet", "--out", venv.cwd / "toy")
    assert "SuperR-TO" in toy.stdout and "lowest feasible delta" in toy.stdout
    assert "figure skipped" in toy.stdout and VIZ_HINT in toy.stdout
    assert not list((venv.cwd / "toy").glob("*.png"))

    # the quadrotor in closed loop: three MPCs around the racetrack, one trial each
    rt = venv.superr("racetrack", "--trials", "1", "--quiet", "--out", venv.cwd / "rt")
    for method in ("D-MPC", "PS-MPC", "SuperR-MPC"):
        assert method in rt.stdout
        assert (venv.cwd / "rt" / "racetrack" / method / "trial_0000.json").is_file()
    assert "figure skipped" in rt.stdout and VIZ_HINT in rt.stdout

    viz = venv.superr("viz", venv.cwd / "rt", "--trial", "0", "--method", "SuperR-MPC",
                      "--html", venv.cwd / "replay.html", check=False)
    assert viz.returncode == 2
    lines = viz.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("superr: error:"), viz.stderr
    assert "meshcat" in lines[0] and VIZ_HINT in lines[0]
    assert not (venv.cwd / "replay.html").exists()


def test_all_extras_version_figures_replay_and_plugin(venv):
    venv.pip("install", "--quiet", f"{venv.wheel}[all]")
    venv.with_extras = True

    version = venv.superr("--version").stdout.strip()
    assert version == f"superr {_metadata_version(venv)}"

    # the core run's campaigns resume (nothing is rerun) and now draw their figures
    venv.superr("toy", "--trials", "20", "--quiet", "--out", venv.cwd / "toy")
    assert (venv.cwd / "toy" / "toy_fig2.png").stat().st_size > 10_000

    out = venv.cwd / "rt"
    rt = venv.superr("racetrack", "--trials", "1", "--quiet", "--out", out)
    assert "figure skipped" not in rt.stdout
    assert (out / "racetrack.png").stat().st_size > 10_000

    html = venv.cwd / "replay.html"
    viz = venv.superr("viz", out, "--trial", "0", "--method", "SuperR-MPC", "--html", html)
    assert f"wrote {html}" in viz.stdout
    text = html.read_text()
    assert "<html" in text.lower()
    assert "_meshfile_geometry" in text  # the quadrotor's mesh file, from example-robot-data

    venv.pip("install", "--quiet", PLUGIN)
    sources = venv.superr("sources").stdout
    assert "wind_gust" in sources and "superr_wind:WindGust" in sources


def _metadata_version(venv) -> str:
    return venv.python("import importlib.metadata as m; print(m.version('superr'))").stdout.strip()
