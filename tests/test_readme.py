"""Every Python block of the README runs as written (blocks marked ``# needs: module`` run
where that module is installed)."""

from __future__ import annotations

import importlib
import re
from pathlib import Path

import pytest

README = Path(__file__).resolve().parent.parent / "README.md"
BLOCKS = re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.DOTALL)


def needed_module(block: str) -> str | None:
    match = re.match(r"# needs: ([\w.]+)", block)
    return match.group(1) if match else None


def missing(module: str) -> str | None:
    """Why ``module`` cannot be imported (a package that is not installed, or a dependency
    of it that is not, as ``ray.rllib`` without ``ray[rllib]``), or None when it imports. An
    installed package that fails to import for any other reason is a broken install: the
    error propagates and the test fails."""
    try:
        importlib.import_module(module)
    except ModuleNotFoundError as error:
        return f"No module named {error.name!r}"
    return None


def test_the_readme_has_its_python_blocks():
    assert len(BLOCKS) >= 4


@pytest.mark.parametrize("block", BLOCKS, ids=[f"block {i}" for i in range(len(BLOCKS))])
def test_a_readme_block_runs(block):
    module = needed_module(block)
    reason = None if module is None else missing(module)
    if reason is not None:
        pytest.skip(f"needs {module}: {reason}")
    exec(compile(block, str(README), "exec"), {"__name__": "readme"})
