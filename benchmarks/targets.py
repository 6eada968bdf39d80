"""The speed targets (``docs/benchmarks.md``), printed beside what a benchmark run measured.

The benchmark scripts import this module as a sibling (they run as ``python benchmarks/...``);
a target is a bound on one figure of the run, and the verdict says whether this run met it.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass


def repeats_and_env(doc: str, default: int = 2000):
    """A micro-benchmark's ``--repeats`` (default ``default``) and the env it measures on:
    ten cars, reset with seed 0; returns ``(repeats, env, observations)``."""
    import argparse

    import marl_highway

    parser = argparse.ArgumentParser(description=doc.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=default)
    args = parser.parse_args()
    env = marl_highway.parallel_env(num_cars=10)
    observations, _ = env.reset(seed=0)
    return args.repeats, env, observations


def per_call(function: Callable[[], object], repeats: int) -> float:
    """Seconds per call of ``function`` over ``repeats`` calls, after one untimed call."""
    function()
    start = time.perf_counter()
    for _ in range(repeats):
        function()
    return (time.perf_counter() - start) / repeats


@dataclass(frozen=True)
class Target:
    """``figure`` must be at most (``at_most``) or at least ``bound`` in ``unit``."""

    figure: str
    bound: float
    unit: str
    at_most: bool

    def met(self, value: float) -> bool:
        return value <= self.bound if self.at_most else value >= self.bound

    def line(self, value: float) -> str:
        relation = "<=" if self.at_most else ">="
        verdict = "met" if self.met(value) else "not met"
        return (
            f"{self.figure:<46} {value:>10,.2f} {self.unit:<8} "
            f"target {relation} {self.bound:,g}: {verdict}"
        )


PP_DMPC_MEDIAN = Target("PP-DMPC control step, median", 40.0, "ms", at_most=True)
PP_DMPC_P90 = Target("PP-DMPC control step, p90", 80.0, "ms", at_most=True)
DC_MPC_MEDIAN = Target("DC-MPC control step, median", 25.0, "ms", at_most=True)
PREDICTION = Target("one model prediction (10 cars, N = 30)", 0.5, "ms", at_most=True)
LEARNED_PREDICTION = Target("one learned prediction (10 cars, N = 30)", 1.0, "ms", at_most=True)
WORLD_RATE_50 = Target("world + IDM at 50 vehicles", 20_000.0, "steps/s", at_most=False)
HIGHWAY_ENV_RATIO_50 = Target("world + IDM / highway-env at 50 vehicles", 200.0, "x", at_most=False)
GROWTH_50_400 = Target("largest growth per doubling, 50 -> 400", 1.5, "x", at_most=True)


def print_targets(measured: list[tuple[Target, float]]) -> None:
    """One line per target: the figure this run measured, the bound and the verdict."""
    print("\ntargets (this run, this machine)")
    for target, value in measured:
        print(target.line(value))
