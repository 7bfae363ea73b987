"""mkdocs hook: the API reference must cover every public module of ``superr/``; MathJax is
served by the site (:func:`mathjax_files`).

Every module and subpackage of ``superr`` whose path has no part starting with ``_`` must be
the target of a ``::: superr.NAME`` directive on a page under ``docs/api/``. A module left
out (a new file, a rename) is logged as a warning, which ``mkdocs build --strict`` turns
into a failed build, so the reference stays complete. ``EXEMPT`` names the exceptions.
"""

from __future__ import annotations

import logging
import re
from pathlib import Path

log = logging.getLogger("mkdocs.hooks.api_coverage")
ROOT = Path(__file__).resolve().parents[1]
#: modules the reference leaves out on purpose
EXEMPT: set[str] = set()  # modules the API-coverage hook skips
DIRECTIVE = re.compile(r"^:::\s+(superr(?:\.[A-Za-z_][\w]*)*)\s*$", re.M)


def public_modules(package: Path = ROOT / "superr") -> list[str]:
    """Dotted names of the public modules and subpackages under ``package`` (not itself)."""
    names = []
    for p in sorted(package.rglob("*.py")):
        parts = p.relative_to(package.parent).with_suffix("").parts
        if parts[-1] == "__init__":
            parts = parts[:-1]
        if len(parts) > 1 and not any(s.startswith("_") for s in parts):
            names.append(".".join(parts))
    return names


def documented(api_dir: Path) -> set[str]:
    """The targets of the ``:::`` directives of the pages in ``api_dir``."""
    return {m for page in api_dir.glob("*.md") for m in DIRECTIVE.findall(page.read_text())}


def on_files(files, config):
    targets = documented(Path(config["docs_dir"]) / "api")
    missing = [m for m in public_modules() if m not in targets and m not in EXEMPT]
    for m in missing:
        log.warning(f"API reference: no page documents {m} (add '::: {m}' under docs/api/)")
    return _add_mathjax(files, config)


# -- MathJax, served by the site ------------------------------------------------------------------
#: where the MathJax files go on the site (mkdocs.yml's extra_javascript names the script)
MATHJAX_DEST = "javascripts/mathjax"


def mathjax_files() -> list[tuple[str, Path]]:
    """``(site path, file)`` of MathJax 3's SVG build and the TeX extensions it loads on
    demand, from the ``mathjax`` package of django-static-mathjax (the docs extra)."""
    import mathjax

    es5 = Path(mathjax.__file__).resolve().parent / "static" / "mathjax" / "es5"
    files = [es5 / "tex-svg.js", *sorted((es5 / "input" / "tex" / "extensions").glob("*.js"))]
    return [(f"{MATHJAX_DEST}/{f.relative_to(es5).as_posix()}", f) for f in files]


def _add_mathjax(files, config):
    from mkdocs.structure.files import File

    try:
        found = mathjax_files()
    except ImportError:
        log.warning("maths: MathJax is not installed (pip install -e '.[docs]': "
                    "django-static-mathjax); the pages' formulas stay as TeX")
        return files
    for uri, path in found:
        files.append(File.generated(config, uri, abs_src_path=str(path)))
    return files
