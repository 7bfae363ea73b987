"""The import graph of ``superr/``: every import runs down the layers of docs/architecture.md.

The imports are read from the source (``ast``), lazy ones inside functions included, so an
arrow that would only show at run time is caught too. A module may import from its own layer
or a lower one; the test fails on an upward arrow and on a cycle between top-level parts.
"""

from __future__ import annotations

import ast
import re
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
    ("entry points", {"bench", "cli_args", "cli", "__init__", "__main__"}),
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
    """The top-level part of ``superr`` a module belongs to (``__init__`` for the package;
    ``__main__`` for a ``python -m`` entry point anywhere, which stands on top)."""
    parts = module.split(".")
    if parts[-1] == "__main__":
        return "__main__"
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


def _concrete_sources() -> set[str]:
    """The names of the concrete source classes that ``superr.uncertainty`` exports."""
    import inspect

    import superr.uncertainty as su

    return {n for n in su.__all__ if isinstance(getattr(su, n), type)
            and issubclass(getattr(su, n), su.UncertaintySource)
            and not inspect.isabstract(getattr(su, n))}


def test_only_the_uncertainty_part_names_a_concrete_source():
    """Below the applications, no module outside ``superr/uncertainty/`` names a concrete
    source (``StateEstimate``, ``Parameters``, ...) in its code: the solver, the loop and
    the maths take any source through the contract (``contribute``, ``batch_kernel``).
    Experiments, benchmarks and the command line build sources, as users do."""
    concrete = _concrete_sources()
    assert {"StateEstimate", "Parameters", "ProcessNoise", "ObstacleEstimate"} <= concrete
    top = LEVEL["experiments"]
    found = []
    for path in ROOT.rglob("*.py"):
        module = _module(path)
        if _part(module) == "uncertainty" or LEVEL[_part(module)] >= top:
            continue
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            name = (node.id if isinstance(node, ast.Name) else node.attr
                    if isinstance(node, ast.Attribute) else node.name
                    if isinstance(node, ast.alias) else None)
            if name in concrete:
                found.append(f"{module}:{node.lineno}: {name}")
    assert found == []


#: the longest a function of ``superr/`` may be, in code lines (no blank, comment-only or
#: docstring lines)
MAX_FUNCTION_LINES = 75

#: the functions over the limit today, with their length now: the list may only shrink.
#: An entry fails the test when its function grows, and when it is split or gone (then
#: delete the entry). Never add one: split the function, or generate it (a file whose first
#: lines say ``# generated by <its generator>`` and whose generator exists is not read).
LONG_FUNCTIONS: dict[str, int] = {}


_GENERATED = re.compile(r"^# generated by (\S+?)[:\s]")


def _generated(src: str, repo: Path) -> bool:
    """A generated file says ``# generated by <path of its generator>`` in a comment on its
    first three lines, and that generator is in the repository."""
    for line in src.splitlines()[:3]:
        m = _GENERATED.match(line + " ")
        if m and (repo / m.group(1)).is_file():
            return True
    return False


def _code_lines(src: str) -> tuple[set[int], ast.Module]:
    """The line numbers that hold code (not blank, not only a comment, not a docstring)."""
    import io
    import tokenize

    skip = {tokenize.COMMENT, tokenize.NL, tokenize.NEWLINE, tokenize.INDENT,
            tokenize.DEDENT, tokenize.ENDMARKER}
    lines = set()
    for tok in tokenize.generate_tokens(io.StringIO(src).readline):
        if tok.type not in skip:
            lines.update(range(tok.start[0], tok.end[0] + 1))
    tree = ast.parse(src)
    for node in ast.walk(tree):
        body = getattr(node, "body", None)
        if (isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef, ast.Module))
                and body and isinstance(body[0], ast.Expr)
                and isinstance(body[0].value, ast.Constant)
                and isinstance(body[0].value.value, str)):
            lines -= set(range(body[0].lineno, body[0].end_lineno + 1))
    return lines, tree


def _function_lengths(root: Path) -> dict[str, int]:
    """``"superr/path.py::qualname"`` -> code lines of every function in ``root``."""
    out = {}
    for path in sorted(root.rglob("*.py")):
        src = path.read_text(encoding="utf-8")
        if _generated(src, root.parent):
            continue
        lines, tree = _code_lines(src)
        rel = path.relative_to(root.parent).as_posix()

        def walk(node, prefix, rel=rel, lines=lines):
            for child in ast.iter_child_nodes(node):
                if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
                    name = prefix + child.name
                    if not isinstance(child, ast.ClassDef):
                        out[f"{rel}::{name}"] = sum(
                            1 for n in lines if child.lineno <= n <= child.end_lineno)
                    walk(child, name + ".")

        walk(tree, "")
    return out


def test_no_function_over_75_code_lines():
    """Every function of ``superr/`` (generated files aside) has at most 75 code lines, but
    those of :data:`LONG_FUNCTIONS`, which may not grow and leave the list once split."""
    lengths = _function_lengths(ROOT)
    long = {f: n for f, n in lengths.items() if n > MAX_FUNCTION_LINES}
    new = {f: n for f, n in long.items() if f not in LONG_FUNCTIONS}
    grown = {f: (n, LONG_FUNCTIONS[f]) for f, n in long.items()
             if f in LONG_FUNCTIONS and n > LONG_FUNCTIONS[f]}
    fixed = sorted(f for f in LONG_FUNCTIONS if f not in long)
    assert new == {}, f"functions over {MAX_FUNCTION_LINES} code lines: split them"
    assert grown == {}, "allowed long functions grew (now, allowed)"
    assert fixed == [], "now short or gone: delete their LONG_FUNCTIONS entries"


def test_the_length_check_counts_code_lines_only(tmp_path):
    """Docstrings, comments and blank lines do not count; a generated file is not read, but
    only when its generator exists."""
    pkg = tmp_path / "superr"
    pkg.mkdir()
    body = "".join(f"    x{i} = {i}\n" for i in range(76))
    (pkg / "long.py").write_text('def f():\n    """Doc.\n\n    More."""\n    # note\n\n'
                                 + body + "    return x0\n")
    (pkg / "short.py").write_text("def g():\n" + "    # comment\n" * 90 + "    return 1\n")
    (pkg / "gen.py").write_text("# generated by tools/gen.py: do not edit\n" + "def h():\n"
                                + body)
    assert _function_lengths(pkg)["superr/gen.py::h"] == 77  # no generator: read
    (tmp_path / "tools").mkdir()
    (tmp_path / "tools" / "gen.py").write_text("")
    lengths = _function_lengths(pkg)
    assert lengths == {"superr/long.py::f": 78, "superr/short.py::g": 2}
