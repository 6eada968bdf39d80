"""The paper's Table I experiment, one episode at a time: the task, the episode function
and the metrics of a row. Every metric is defined in ``docs/metrics.md``, exactly as computed
here.
"""

from __future__ import annotations

import os
import resource
import sys
import time
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

import marl_highway
from coupling.overlays import check_overlays, truck_overlays
from coupling.registry import USES_PREDICTOR, make_policies


@dataclass(frozen=True)
class SweepTask:
    """One episode of a sweep: a controller on a scenario seed at a predictor noise level
    ``sigma`` (m/s^2; None for a controller that uses no predictor)."""

    controller: str
    sigma: float | None
    seed: int

    @property
    def key(self) -> str:
        """``controller/sigma/seed``, with sigma written so that it reads back exactly
        (``-`` when there is none)."""
        sigma = "-" if self.sigma is None else repr(float(self.sigma))
        return f"{self.controller}/{sigma}/{self.seed}"


def sweep_tasks(
    controllers: Sequence[str], sigmas: Sequence[float], seeds: Iterable[int]
) -> list[SweepTask]:
    """The paired design: every controller and sigma on the same seeds, seed by seed, so
    that any prefix of the sweep is a complete paired design over its first seeds. A
    controller that uses no predictor (not in ``USES_PREDICTOR``) runs once per seed, with
    sigma None: its episode does not depend on sigma."""
    tasks = []
    for seed in seeds:
        for controller in controllers:
            if controller in USES_PREDICTOR:
                tasks += [SweepTask(controller, float(s), int(seed)) for s in sigmas]
            else:
                tasks.append(SweepTask(controller, None, int(seed)))
    return tasks


TIMING_FIELDS = (
    "wall_s",
    "planner_s",
    "prediction_s",
    "simulation_s",
    "step_compute_ms_median",
    "step_compute_ms_p90",
)
"""Row fields measured in wall-clock time."""

MEASURED_FIELDS = (*TIMING_FIELDS, "process")
"""Row fields that differ between runs of the same episode: the wall-clock times and the
worker process's id and peak memory (``process_usage``)."""

ROW_FIELDS = (
    "controller",
    "sigma",
    "seed",
    "outcome",
    "success",
    "collision",
    "completion_time_s",
    "time_s",
    "steps",
    "total_cost",
    "mean_iterations",
    "convergence_rate",
    "solver_failures",
    *TIMING_FIELDS,
    "error",
)
"""Scalar columns of a row (and of ``episodes.csv``); the lists ``iterations``,
``converged``, ``losses`` and ``loss_changes`` ride along in ``rows.jsonl``."""


def planner_metrics(result: marl_highway.EpisodeResult, policies: dict) -> dict:
    """The planner's per-episode metrics (``docs/metrics.md``), lists included."""
    truck_policy = policies.get(marl_highway.TRUCK_AGENT)
    diagnostics = [d for d in result.diagnostics if hasattr(d, "step_time")]
    if not diagnostics:
        return {}
    step_times = np.array([d.step_time for d in diagnostics])
    solve_times = np.array([d.solve_time for d in diagnostics])
    metrics: dict[str, Any] = {
        "solver_failures": int(getattr(truck_policy, "solver_failures", 0)),
        "step_compute_ms_median": float(1000 * np.median(step_times)),
        "step_compute_ms_p90": float(1000 * np.percentile(step_times, 90)),
        "planner_s": float(solve_times.sum()),
        "prediction_s": float(max(step_times.sum() - solve_times.sum(), 0.0)),
    }
    runs = [run for d in diagnostics for run in d.extra.values() if "termination" in run]
    if runs:
        metrics["mean_iterations"] = float(np.mean([run["iterations"] for run in runs]))
        metrics["convergence_rate"] = float(
            np.mean([run["termination"] == "converged" for run in runs])
        )
        metrics["iterations"] = [int(run["iterations"]) for run in runs]
        metrics["converged"] = [run["termination"] == "converged" for run in runs]
        metrics["losses"] = [float(v) for run in runs for v in run["losses"]]
        metrics["loss_changes"] = [
            float(b - a)
            for run in runs
            for a, b in zip(run["losses"][:-1], run["losses"][1:], strict=True)
        ]
    return metrics


def process_usage() -> dict[str, float | int]:
    """The calling process's id and peak resident memory in MB so far (Linux reports
    ``ru_maxrss`` in kB, macOS in bytes): per worker, the largest value over its rows is its
    peak."""
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    scale = 1e-6 if sys.platform == "darwin" else 1e-3
    return {"pid": os.getpid(), "peak_rss_mb": peak * scale}


@dataclass(frozen=True)
class TableIEpisode:
    """The row function of the sweep (picklable): the forced lane change with the env
    keywords ``env_options``, IDM cars, the task's truck controller on ``predictor`` at the
    task's sigma, its noise seeded by the scenario seed."""

    env_options: dict[str, Any] = field(default_factory=lambda: {"num_cars": 10})
    predictor: str = "model"

    def make_env(self, render_mode: str | None = None) -> marl_highway.HighwayEnv:
        return marl_highway.parallel_env(**self.env_options, render_mode=render_mode)

    def play(
        self, task: SweepTask, record_frames: bool = False, overlays: Sequence[str] = ()
    ) -> tuple[marl_highway.EpisodeResult, dict, marl_highway.HighwayEnv]:
        """Run the episode of ``task``; returns the result, the policies and the env. With
        ``record_frames`` the frames carry the truck's ``overlays`` (``coupling.overlays``)."""
        kinds = check_overlays(overlays)
        env = self.make_env("rgb_array" if record_frames else None)
        policies = make_policies(env.config, task.controller, self.predictor, task.sigma)
        truck = policies[marl_highway.TRUCK_AGENT]
        if "iterates" in kinds and hasattr(truck, "keep_iterates"):
            truck.keep_iterates = True  # pictures only: the iterates cost memory, not results
        result = marl_highway.run_episode(
            env,
            policies,
            seed=task.seed,
            record_frames=record_frames,
            overlays=(lambda: truck_overlays(truck, kinds)) if kinds else None,
        )
        return result, policies, env

    def __call__(self, task: SweepTask) -> dict:
        start = time.perf_counter()
        result, policies, _ = self.play(task)
        row: dict[str, Any] = dict.fromkeys(ROW_FIELDS)
        row.update(
            controller=task.controller,
            sigma=task.sigma,
            seed=task.seed,
            outcome=result.outcome,
            success=result.success,
            collision=result.collision,
            completion_time_s=result.time_s if result.success else None,
            time_s=result.time_s,
            steps=result.steps,
            total_cost=result.total_cost,
        )
        row.update(planner_metrics(result, policies))
        if row["planner_s"] is not None:
            elapsed = time.perf_counter() - start
            row["simulation_s"] = elapsed - row["planner_s"] - row["prediction_s"]
        del row["wall_s"], row["error"]  # the harness's
        row["process"] = process_usage()
        return row


RUN_METRICS = (
    "solver_failures",
    "step_compute_ms_median",
    "step_compute_ms_p90",
    "mean_iterations",
    "convergence_rate",
)
"""The planner metrics that ``marl-highway run --json`` reports."""


def run_summary(
    episode: TableIEpisode, task: SweepTask, gif: str | None = None, overlays: Sequence[str] = ()
) -> dict:
    """One episode's JSON-ready summary (``EpisodeResult.summary`` plus the controller and
    ``RUN_METRICS``); with ``gif`` the episode is also written to that file, with the
    truck's ``overlays`` drawn on it."""
    result, policies, env = episode.play(task, record_frames=gif is not None, overlays=overlays)
    summary = result.summary()
    summary["controller"] = task.controller
    metrics = planner_metrics(result, policies)
    summary.update({k: v for k, v in metrics.items() if k in RUN_METRICS})
    if gif is not None:
        marl_highway.save_gif(result.frames, gif, fps=env.metadata["render_fps"])
        summary["gif"] = gif
    return summary
