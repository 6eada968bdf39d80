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


def installed(module: str) -> bool:
    """Whether ``module`` imports (``ray.rllib`` ships with Ray but needs its own extras)."""
    try:
        importlib.import_module(module)
    except ImportError:
        return False
    return True


def test_the_readme_has_its_python_blocks():
    assert len(BLOCKS) >= 4


@pytest.mark.parametrize("block", BLOCKS, ids=[f"block {i}" for i in range(len(BLOCKS))])
def test_a_readme_block_runs(block):
    module = needed_module(block)
    if module is not None and not installed(module):
        pytest.skip(f"needs {module}")
    exec(compile(block, str(README), "exec"), {"__name__": "readme"})
