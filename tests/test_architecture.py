"""The import graph of ``superr/``: every import runs down the layers of docs/architecture.md.

The imports are read from the source (``ast``), lazy ones inside functions included, so an
arrow that would only show at run time is caught too. A module may import from its own layer
or a lower one; the test fails on an upward arrow and on a cycle between top-level parts.
"""

from __future__ import annotations

import ast
from collections import defaultdict
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1] / "superr"

#: the layers, lowest first (the same table as docs/architecture.md)
LAYERS = [
    ("base", {"exceptions", "warnings", "validation", "optional", "registry", "kernels"}),
    ("models and maths", {"actions", "constraints", "costs", "estimate", "gains", "sensitivity",
                          "tightening", "risk", "qp", "checks"}),
    ("composition", {"uncertainty", "problem", "robots"}),
    ("solver", {"solver"}),
    ("loop", {"mpc", "step", "estimation", "sim"}),
    ("applications", {"experiments", "viz"}),
    ("entry points", {"bench", "cli_args", "cli", "__init__"}),
]
LEVEL = {part: i for i, (_, parts) in enumerate(LAYERS) for part in parts}


def _module(path: Path) -> str:
    parts = list(path.relative_to(ROOT.parent).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imports(path: Path, module: str) -> set[str]:
    """The ``superr`` modules that ``path`` (module ``module``) imports, anywhere in it."""
    package = module if path.name == "__init__.py" else module.rsplit(".", 1)[0]
    out = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            out |= {f"{target}.{a.name}" if not node.module else target for a in node.names}
        elif isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
    return {m for m in out if m == "superr" or m.startswith("superr.")}


def _part(module: str) -> str:
    """The top-level part of ``superr`` a module belongs to (``__init__`` for the package)."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "__init__"


def _graph() -> dict[str, set[str]]:
    """Arrows between top-level parts, each with the module that draws it."""
    arrows = defaultdict(set)
    for path in ROOT.rglob("*.py"):
        module = _module(path)
        for target in _imports(path, module):
            if _part(target) != _part(module):
                arrows[(_part(module), _part(target))].add(module)
    return arrows


def test_every_part_of_superr_has_a_layer():
    parts = {_part(_module(p)) for p in ROOT.rglob("*.py")}
    assert parts - LEVEL.keys() == set(), "add the new part to LAYERS and docs/architecture.md"


def test_no_import_runs_up_the_layers():
    upward = [f"{'/'.join(sorted(mods))}: {a} ({LAYERS[LEVEL[a]][0]}) imports {b} "
              f"({LAYERS[LEVEL[b]][0]})"
              for (a, b), mods in _graph().items() if LEVEL.get(b, -1) > LEVEL.get(a, -1)]
    assert upward == []


def test_no_cycle_between_parts():
    succ = defaultdict(set)
    for a, b in _graph():
        succ[a].add(b)
    state: dict[str, int] = {}

    def visit(node, path):
        state[node] = 1
        for nxt in succ[node]:
            if state.get(nxt) == 1:
                pytest.fail("import cycle: " + " -> ".join(path + [node, nxt]))
            if nxt not in state:
                visit(nxt, path + [node])
        state[node] = 2

    for node in list(succ):
        if node not in state:
            visit(node, [])


def test_the_check_sees_an_upward_arrow(tmp_path):
    """The reader finds a lazy import inside a function (what an upward arrow usually is)."""
    src = tmp_path / "superr" / "kernels" / "x.py"
    src.parent.mkdir(parents=True)
    src.write_text("def f():\n    from ..solver import Solver\n    return Solver\n")
    global ROOT
    old, ROOT = ROOT, tmp_path / "superr"
    try:
        assert _imports(src, "superr.kernels.x") == {"superr.solver"}
        assert ("kernels", "solver") in _graph()
    finally:
        ROOT = old
