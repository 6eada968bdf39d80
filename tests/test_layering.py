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
    # every module of the package, not only what its __init__ pulls in
    code = (
        f"import importlib, pkgutil, sys, {package}\n"
        f"names = [m.name for m in pkgutil.walk_packages({package}.__path__, '{package}.')]\n"
        "for name in names:\n"
        "    importlib.import_module(name)\n"
        f"bad = [m for m in {forbidden!r} if m in sys.modules]\n"
        "print(len(names), ','.join(bad))\n"
    )
    output = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True
    ).stdout.split()
    assert int(output[0]) >= 5, "found too few modules"
    assert output[1:] == [], f"{package} imports {output[1:]}"
