"""The layers import one way only: marl_highway <- policies <- coupling."""

from __future__ import annotations

import subprocess
import sys

import pytest


@pytest.mark.parametrize(
    "package, forbidden",
    [
        ("marl_highway", ["policies", "coupling", "casadi"]),
        ("policies", ["coupling"]),
    ],
)
def test_imports_point_one_way(package, forbidden):
    code = (
        f"import sys, {package}\n"
        f"bad = [m for m in {forbidden!r} if m in sys.modules]\n"
        "print(','.join(bad))\n"
    )
    output = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True
    ).stdout.strip()
    assert output == "", f"{package} imports {output}"
