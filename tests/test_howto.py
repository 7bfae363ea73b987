"""Every ```python block of docs/howto.md runs, top to bottom, in one shared namespace.

The blocks run in a subprocess (so a hang in a backend fails the test after a timeout instead
of blocking the suite, and the doc's registrations do not leak into this process); a block
that raises fails the test with its number, its first line in the file and the traceback.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

HOWTO = Path(__file__).resolve().parents[1] / "docs" / "howto.md"
OWN_ROBOT = HOWTO.with_name("own-robot.md")
FENCE = re.compile(r"^```python[ \t]*\n(.*?)^```[ \t]*$", re.S | re.M)

RUNNER = r"""
import json, re, sys, traceback
path, pattern = sys.argv[1], sys.argv[2]
text = open(path, encoding="utf-8").read()
ns = {"__name__": "howto"}
i = 0
for i, m in enumerate(re.finditer(pattern, text, re.S | re.M), 1):
    line = text.count("\n", 0, m.start(1)) + 1
    try:
        exec(compile(m.group(1), f"{path}:block {i} (line {line})", "exec"), ns)
    except BaseException:
        print(json.dumps({"block": i, "line": line, "traceback": traceback.format_exc()}),
              file=sys.stderr)
        sys.exit(1)
print(f"ran {i} blocks")
"""


def python_blocks(text: str) -> list[str]:
    return [m.group(1) for m in FENCE.finditer(text)]


def run_blocks(path: Path, timeout: float = 180.0) -> str | None:
    """Run the python blocks of ``path``; None if all ran, else a message naming the block."""
    env = {**os.environ, "MPLBACKEND": "Agg"}
    try:
        out = subprocess.run([sys.executable, "-c", RUNNER, str(path), FENCE.pattern],
                             capture_output=True, text=True, timeout=timeout, env=env)
    except subprocess.TimeoutExpired as exc:
        return f"{path.name}: the blocks did not finish in {timeout:.0f} s; stdout:\n{exc.stdout}"
    if out.returncode == 0:
        n = len(python_blocks(path.read_text(encoding="utf-8")))
        if out.stdout.strip().endswith(f"ran {n} blocks"):
            return None
        return f"{path.name}: expected {n} blocks to run, got:\n{out.stdout[-2000:]}"
    lines = out.stderr.strip().splitlines()
    try:
        info = json.loads(lines[-1])
    except (IndexError, ValueError):
        return f"{path.name}: the runner failed:\n{out.stderr[-4000:]}"
    return (f"{path.name}: python block {info['block']} (line {info['line']}) raised:\n"
            f"{info['traceback']}\nstdout:\n{out.stdout[-2000:]}")


def test_howto_has_the_sections_and_blocks():
    text = HOWTO.read_text(encoding="utf-8")
    titles = [t.lower() for t in re.findall(r"^## (.+)$", text, re.M)]
    for word in ("action model", "constraint", "uncertainty source", "qp backend",
                 "monte carlo"):
        assert any(word in t for t in titles), word
    assert len(python_blocks(text)) >= 8


def test_howto_blocks_run():
    error = run_blocks(HOWTO)
    if error:
        pytest.fail(error)


def test_own_robot_page_runs_a_users_model_in_an_mpc_loop():
    text = OWN_ROBOT.read_text(encoding="utf-8")
    code = "\n".join(python_blocks(text))
    for needed in ("DifferentialActionModelAbstract", "superr.MPC(", "SphereObstacle(",
                   "ObstacleEstimate(", "superr.Estimate(", "mpc.step("):
        assert needed in code, needed
    error = run_blocks(OWN_ROBOT)
    if error:
        pytest.fail(error)


def test_a_failing_block_is_reported_by_number(tmp_path):
    doc = tmp_path / "doc.md"
    doc.write_text("# t\n\n```python\nx = 1\n```\n\n```toml\nnot = python\n```\n\n"
                   "```python\nassert x == 2, 'x is not 2'\n```\n", encoding="utf-8")
    error = run_blocks(doc)
    assert error is not None and "python block 2 (line 12)" in error and "x is not 2" in error
    doc.write_text("```python\nx = 1\n```\n\n```python\nassert x == 1\n```\n", encoding="utf-8")
    assert run_blocks(doc) is None


def test_howto_robots_blocks_run():
    """docs/howto-robots.md: load a robot, D-TO, SuperR-TO and an MPC, each block run."""
    page = HOWTO.with_name("howto-robots.md")
    assert len(python_blocks(page.read_text(encoding="utf-8"))) >= 6
    error = run_blocks(page)
    if error:
        pytest.fail(error)
