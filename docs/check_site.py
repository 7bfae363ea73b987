"""Check a built site for markup that reached the reader raw: ``python docs/check_site.py site``.

``make docs`` runs it after ``mkdocs build --strict`` (tests/test_docs_site.py runs the same
checks on a site it builds). On the API pages it fails on

- a description in a parameter table's monospace *Type* column (a sentence, markup, a
  cross-reference: numpydoc's ``name : description`` on one line read as a type);
- literal double backticks, an unrendered ``[text][superr.…]`` cross-reference, a Sphinx
  role (``:class:`…```) or a ``.. math::`` directive in the text;

and on the concepts page it requires rendered maths: arithmatex elements, and the MathJax
script the pages load present on the site itself. Exit status 1 with one line per problem.
"""

from __future__ import annotations

import html
import json
import re
import shutil
import subprocess
import sys
from pathlib import Path

TABLE = re.compile(r"<table>(.*?)</table>", re.S)
ROW = re.compile(r"<tr[^>]*>(.*?)</tr>", re.S)
HEAD = re.compile(r"<th[^>]*>(.*?)</th>", re.S)
CELL = re.compile(r"<td[^>]*>(.*?)</td>", re.S)
TAG = re.compile(r"<[^>]*>", re.S)
RAW = {"double backticks": re.compile(r"``"),
       "unrendered cross-reference": re.compile(r"\]\[superr[\w.]*\]"),
       "Sphinx role": re.compile(r":(?:class|func|meth|mod|attr|exc|data|obj|math):`"),
       "reST directive": re.compile(r"\.\. (?:math|note|code-block)::")}
SCRIPT = re.compile(r'<script[^>]+src="([^"]*mathjax[^"]*\.js)"')


def text_of(fragment: str) -> str:
    """The text a reader sees of an HTML fragment (tags removed, entities decoded)."""
    return html.unescape(TAG.sub("", fragment)).strip()


def _visible(page: str) -> str:
    """The page's text outside <script>, <style> and the search index."""
    page = re.sub(r"<(script|style)[^>]*>.*?</\1>", "", page, flags=re.S)
    return html.unescape(TAG.sub(" ", page))


def looks_like_prose(cell: str) -> bool:
    """Whether a Type cell holds a description: a sentence, markup or many words."""
    words = cell.split()
    return (cell.endswith(".") and len(words) > 1) or "`" in cell or "][" in cell \
        or len(words) > 5


def type_cell_problems(page: str) -> list[str]:
    """The Type cells of a page's parameter tables that read as descriptions."""
    bad = []
    for table in TABLE.findall(page):
        heads = [text_of(h) for h in HEAD.findall(table)]
        if "Type" not in heads:
            continue
        col = heads.index("Type")
        for row in ROW.findall(table):
            cells = CELL.findall(row)
            if len(cells) > col and looks_like_prose(text_of(cells[col])):
                bad.append(f"description in the Type column: {text_of(cells[col])[:70]!r}")
    return bad


def raw_markup_problems(page: str) -> list[str]:
    """Raw reST / markdown markup in the text a reader sees."""
    text = _visible(page)
    out = []
    for what, pattern in RAW.items():
        for m in pattern.finditer(text):
            out.append(f"{what}: {text[max(0, m.start() - 30):m.end() + 30]!r}")
    return out


def maths_problems(site: Path, page_path: Path) -> list[str]:
    """What keeps a page's maths from rendering: no arithmatex element, or a MathJax script
    that the site does not serve itself."""
    page = page_path.read_text(encoding="utf-8")
    out = []
    if page.count('class="arithmatex"') < 5:
        out.append("fewer than 5 arithmatex formulas (pymdownx.arithmatex missing?)")
    scripts = SCRIPT.findall(page)
    if not scripts:
        out.append("no MathJax script on the page")
    for src in scripts:
        if re.match(r"^[a-z]+:|^//", src):
            out.append(f"MathJax fetched from elsewhere: {src}")
        elif not (page_path.parent / src).resolve().is_file():
            out.append(f"MathJax script {src} is not on the site")
    if "$" in _visible(page).replace("\\$", ""):
        out.append("a literal $ in the text (maths left unconverted?)")
    return out


MATHJAX_NODE = r"""
const fs = require('fs');
const [main, data] = process.argv.slice(1);
const formulas = JSON.parse(fs.readFileSync(data, 'utf8'));
require(main).init({loader: {load: ['input/tex', 'output/svg']}}).then((MathJax) => {
  for (const tex of formulas) {
    const svg = MathJax.startup.adaptor.outerHTML(MathJax.tex2svg(tex, {display: true}));
    if (svg.includes('data-mjx-error') || svg.includes('merror')) console.log(tex);
  }
});
"""


def formulas(page: str) -> list[str]:
    """The TeX of a page's arithmatex elements, without their ``\\(…\\)`` / ``\\[…\\]``."""
    found = re.findall(r'class="arithmatex">(.*?)</(?:span|div)>', page, re.S)
    return [re.sub(r"^\\[(\[]|\\[)\]]$", "", text_of(f).strip()).strip() for f in found]


def mathjax_errors(site: Path, page_path: Path, tmp: Path) -> list[str] | None:
    """The formulas of a page that the site's own MathJax cannot typeset (run under node,
    with MathJax's node build from the docs extra); None when node or MathJax is missing."""
    node = shutil.which("node")
    try:
        import mathjax
    except ImportError:
        return None
    main = Path(mathjax.__file__).resolve().parent / "static" / "mathjax" / "es5" / "node-main.js"
    if node is None or not main.is_file():
        return None
    data = tmp / "formulas.json"
    data.write_text(json.dumps(formulas(page_path.read_text(encoding="utf-8"))))
    out = subprocess.run([node, "-e", MATHJAX_NODE, str(main), str(data)], capture_output=True,
                         text=True, timeout=120)
    if out.returncode:
        return [f"node failed: {out.stderr[-300:]}"]
    return [line for line in out.stdout.splitlines() if line.strip()]


def check(site: Path) -> list[str]:
    """Every problem of the built site ``site``, as ``page: problem`` lines."""
    problems = []
    for page_path in sorted((site / "api").glob("*/index.html")):
        page = page_path.read_text(encoding="utf-8")
        name = page_path.parent.relative_to(site).as_posix()
        problems += [f"{name}: {p}" for p in type_cell_problems(page) + raw_markup_problems(page)]
    concepts = site / "concepts" / "index.html"
    problems += [f"concepts: {p}" for p in maths_problems(site, concepts)]
    return problems


def main(argv=None) -> int:
    """Print the problems of the site named on the command line; 1 if there are any."""
    args = sys.argv[1:] if argv is None else argv
    site = Path(args[0] if args else "site")
    if not (site / "index.html").is_file():
        print(f"check_site: {site} is not a built site (no index.html)", file=sys.stderr)
        return 2
    problems = check(site)
    for p in problems:
        print(f"check_site: {p}", file=sys.stderr)
    print(f"check_site: {len(problems)} problems in {site}")
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
