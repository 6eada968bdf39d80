"""Every example runs as a newcomer would run it."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"


@pytest.mark.parametrize(
    "script, expected",
    [
        ("parallel_loop.py", "outcome: "),
        ("swap_predictors.py", "black-box lambda"),
        ("custom_policy.py", "outcome: "),
        ("vector_env.py", "episode ends seen by the cars"),
        ("replay_recording.py", "lane-changing truck(s)"),
    ],
)
def test_example_runs(script, expected):
    output = subprocess.run(
        [sys.executable, str(EXAMPLES / script)],
        capture_output=True,
        text=True,
        check=True,
        timeout=300,
    ).stdout
    assert expected in output
    if script == "replay_recording.py":  # highD, then exiD: each its log and two planners
        lines = output.splitlines()
        assert [line.strip().split()[0] for line in lines if line.startswith("  ")] == [
            "log", "dc-mpc", "pp_dmpc_on_constant_velocity"
        ] * 2, output  # fmt: skip
        assert all("success 1/1, 0.0 vehicle" in line for line in lines if "  log" in line)
    if script == "swap_predictors.py":
        lines = [line for line in output.splitlines() if line and not line.startswith("predictor")]
        outcomes = ("success", "missed_exit", "timeout", "collision", "off_road")
        predictors = ("model", "cars' own", "learned", "constant velocity", "black-box")
        assert len(lines) == len(predictors), output
        named = zip(lines, predictors, strict=True)
        assert all(line.startswith(name) for line, name in named), output
        assert all(line.split()[-5] in outcomes for line in lines), output
