"""examples/tutorial.ipynb: committed without outputs, and every cell runs (nbclient).

The notebook's own cells assert what they show (SuperR-TO beats D-TO on the rollouts, the
quadrotor stays near its altitude, the custom source is feasible); here we check that each
section produced its output: the toy's figure, the meshcat scene inline as an iframe with a
meshcat page in it, and the custom source's contribution.
"""

from __future__ import annotations

from pathlib import Path

import pytest

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")

NOTEBOOK = Path(__file__).resolve().parents[1] / "examples" / "tutorial.ipynb"


def _cells(nb, tag):
    return [c for c in nb.cells if c.cell_type == "code" and tag in c.metadata.get("tags", [])]


def _outputs(cells, mime):
    for c in cells:
        for out in c.get("outputs", []):
            if mime == "stream" and out.output_type == "stream":
                yield out.text
            elif mime in out.get("data", {}):
                yield out["data"][mime]


def test_committed_notebook_is_valid_and_has_no_outputs():
    nb = nbformat.read(NOTEBOOK, as_version=4)
    nbformat.validate(nb)
    code = [c for c in nb.cells if c.cell_type == "code"]
    assert code, "the tutorial has no code cell"
    dirty = [i for i, c in enumerate(code) if c.outputs or c.execution_count is not None]
    assert not dirty, f"code cells {dirty} have outputs: strip them before committing"
    for tag in ("setup", "toy", "mpc", "meshcat", "source"):
        assert _cells(nb, tag), f"no code cell tagged {tag!r}"


@pytest.fixture(scope="module")
def executed(tmp_path_factory):
    nb = nbformat.read(NOTEBOOK, as_version=4)
    client = nbclient.NotebookClient(
        nb, timeout=300, kernel_name="python3",
        resources={"metadata": {"path": str(tmp_path_factory.mktemp("nb"))}})
    client.execute()  # raises CellExecutionError with the cell's traceback on any failure
    return nb


def test_toy_section_prints_both_plans_and_draws_the_figure(executed):
    cells = _cells(executed, "toy")
    text = "".join(_outputs(cells, "stream"))
    assert "D-TO" in text and "SuperR-TO" in text and "success" in text
    pngs = list(_outputs(cells, "image/png"))
    assert len(pngs) == 1 and len(pngs[0]) > 10_000


def test_mpc_section_flies_and_shows_the_meshcat_scene_inline(executed):
    text = "".join(_outputs(_cells(executed, "mpc"), "stream"))
    assert "50 steps" in text
    pages = list(_outputs(_cells(executed, "meshcat"), "text/html"))
    assert len(pages) == 1
    assert pages[0].startswith("<div><iframe srcdoc=") and "meshcat" in pages[0]


def test_custom_source_section_adds_its_contribution(executed):
    cells = _cells(executed, "source")
    text = "".join(_outputs(cells, "stream"))
    assert "constant_drift" in text
    assert len(list(_outputs(cells, "image/png"))) == 1
