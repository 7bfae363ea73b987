"""mkdocs hook: the API reference must cover every public module of ``superr/``.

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
    return files
