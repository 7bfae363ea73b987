"""The built documentation site reads right: no raw markup in the API pages, rendered maths.

Builds the site once into a temporary folder (``mkdocs build``, not strict: the experiment
figures of ``make docs`` are not drawn here) and runs docs/check_site.py's checks on it, the
ones ``make docs`` runs after its strict build. Needs the docs extra (``pip install -e
'.[docs]'``); skipped without mkdocs.
"""

from __future__ import annotations

import importlib.util
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "docs"))
import check_site  # noqa: E402

needs_mkdocs = pytest.mark.skipif(
    importlib.util.find_spec("mkdocs") is None or importlib.util.find_spec("mkdocstrings") is None,
    reason="the docs extra is not installed (pip install -e '.[docs]'): no site to build")


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    out = tmp_path_factory.mktemp("site")
    env = {**os.environ, "NO_MKDOCS_2_WARNING": "1"}
    res = subprocess.run([sys.executable, "-m", "mkdocs", "build", "-q", "-f",
                          str(ROOT / "mkdocs.yml"), "-d", str(out)], cwd=ROOT, env=env,
                         capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr[-3000:]
    return out


@needs_mkdocs
def test_api_pages_have_no_raw_markup_and_concepts_has_maths(site):
    assert len(list((site / "api").glob("*/index.html"))) >= 10
    problems = check_site.check(site)
    assert not problems, "\n".join(problems)


@needs_mkdocs
def test_the_concepts_formulas_typeset_with_the_sites_mathjax(site, tmp_path):
    page = site / "concepts" / "index.html"
    assert len(check_site.formulas(page.read_text(encoding="utf-8"))) >= 20
    errors = check_site.mathjax_errors(site, page, tmp_path)
    if errors is None:
        pytest.skip("node is not installed: the formulas are not typeset here")
    assert errors == [], errors


def test_the_checks_find_raw_markup():
    table = ("<table><thead><tr><th>Name</th><th>Type</th><th>Description</th></tr></thead>"
             "<tbody><tr><td><code>nu</code></td><td><code>number of inputs.</code></td>"
             "<td></td></tr><tr><td><code>x</code></td><td><code>ndarray</code></td>"
             "<td>the state</td></tr></tbody></table>")
    assert check_site.type_cell_problems(table) == [
        "description in the Type column: 'number of inputs.'"]
    text = "<p>see ``nx`` and [`Solver`][superr.solver.Solver] or :class:`Plan`</p>"
    kinds = {p.split(":")[0] for p in check_site.raw_markup_problems(text)}
    assert kinds == {"double backticks", "unrendered cross-reference", "Sphinx role"}
    assert check_site.raw_markup_problems("<p><code>nx</code></p><script>a``b</script>") == []


def test_the_maths_check_wants_formulas_and_a_local_script(tmp_path):
    page = tmp_path / "concepts" / "index.html"
    page.parent.mkdir()
    page.write_text("<p>x = 1, $y$</p><script src='https://cdn.example/mathjax/tex-svg.js'>"
                    "</script>")
    problems = check_site.maths_problems(tmp_path, page)
    assert any("fewer than 5" in p for p in problems)
    assert any("no MathJax script" in p for p in problems)  # single quotes: not matched
    page.write_text('<span class="arithmatex">\\(a\\)</span>' * 5
                    + '<script src="https://cdn.example/mathjax/tex-svg.js"></script>')
    assert check_site.maths_problems(tmp_path, page) == [
        "MathJax fetched from elsewhere: https://cdn.example/mathjax/tex-svg.js"]
