"""A parallel, resumable evaluation harness: many independent episodes, one row each.

The harness knows nothing of planners or predictors: it takes factories (picklable
callables) that build the env and the policies for a task, and an optional function that
turns an episode into extra row fields. Backends: ``"local"`` (a process pool, or in-process
with one worker) and ``"ray"`` (``pip install 'marl-highway[ray]'``; a local Ray instance or
an existing cluster by address). Rows are identical whichever backend and however many
workers run them, except the wall-clock timing fields.
"""

from __future__ import annotations

import csv
import json
import logging
import math
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass
from multiprocessing import get_context
from pathlib import Path
from typing import Any

from marl_highway.runner import run_episode

logger = logging.getLogger(__name__)

EPISODES_FILE = "episodes.csv"
DETAILS_FILE = "details.jsonl"

TIMING_FIELDS = (
    "wall_s",
    "planner_s",
    "prediction_s",
    "simulation_s",
    "step_compute_ms_median",
    "step_compute_ms_p90",
)
"""Row fields measured in wall-clock time: the only ones that differ between runs."""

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
"""Columns of ``episodes.csv``, documented in ``docs/metrics.md``."""


@dataclass(frozen=True, order=True)
class EpisodeTask:
    """One episode of a sweep: a controller on a scenario seed at a predictor noise level."""

    controller: str
    sigma: float
    seed: int

    @property
    def key(self) -> tuple[str, str, int]:
        return (self.controller, format_float(self.sigma), self.seed)


def format_float(value: float) -> str:
    """Shortest text that reads back to exactly ``value`` (``repr``), '' for None/NaN."""
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return ""
    return repr(float(value))


def sweep_tasks(
    controllers: Sequence[str], sigmas: Sequence[float], seeds: Iterable[int]
) -> list[EpisodeTask]:
    """The paired design: every controller and sigma on the same seeds."""
    seeds = list(seeds)
    return [
        EpisodeTask(c, float(s), int(seed)) for c in controllers for s in sigmas for seed in seeds
    ]


EnvFactory = Callable[[EpisodeTask], Any]
PolicyFactory = Callable[[Any, EpisodeTask], dict]
MetricsFunction = Callable[[Any, dict], dict]


def run_task(
    task: EpisodeTask,
    make_env: EnvFactory,
    make_policies: PolicyFactory,
    episode_metrics: MetricsFunction | None = None,
) -> tuple[dict, dict]:
    """Run one task; never raises. Returns ``(row, details)``.

    ``row`` has the ``ROW_FIELDS``: scalars from the episode and from ``episode_metrics(result,
    policies)`` (its list values go to ``details`` instead). An exception anywhere becomes an
    error row with the message.
    """
    row: dict[str, Any] = dict.fromkeys(ROW_FIELDS)
    row.update(controller=task.controller, sigma=task.sigma, seed=task.seed)
    details: dict[str, Any] = {}
    start = time.perf_counter()
    try:
        env = make_env(task)
        policies = make_policies(env, task)
        result = run_episode(env, policies, seed=task.seed)
        row.update(
            outcome=result.outcome,
            success=result.success,
            collision=result.collision,
            completion_time_s=result.time_s if result.success else None,
            time_s=result.time_s,
            steps=result.steps,
            total_cost=result.total_cost,
        )
        if episode_metrics is not None:
            for name, value in episode_metrics(result, policies).items():
                if isinstance(value, (list, tuple)):
                    details[name] = list(value)
                else:
                    row[name] = value
        row["wall_s"] = time.perf_counter() - start
        if row.get("planner_s") is not None and row.get("prediction_s") is not None:
            row["simulation_s"] = row["wall_s"] - row["planner_s"] - row["prediction_s"]
    except Exception as error:  # an episode that raises becomes an error row
        logger.warning("episode %s failed: %s", task, error)
        row.update(outcome="error", error=f"{type(error).__name__}: {error}")
        row["wall_s"] = time.perf_counter() - start
    return row, details


# -- results on disk ------------------------------------------------------------------------------
def _cell(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return format_float(value)
    return str(value)


def _parse(name: str, text: str) -> Any:
    if text == "":
        return None
    if name in ("success", "collision"):
        return text == "true"
    if name in ("seed", "steps", "solver_failures"):
        return int(text)
    if name in ("controller", "outcome", "error"):
        return text
    return float(text)


def read_rows(out_dir: str | Path) -> list[dict]:
    """The rows recorded in ``out_dir/episodes.csv`` (typed), or [] if there are none."""
    path = Path(out_dir) / EPISODES_FILE
    if not path.exists():
        return []
    with path.open(newline="") as handle:
        return [
            {name: _parse(name, record.get(name, "") or "") for name in ROW_FIELDS}
            for record in csv.DictReader(handle)
        ]


def row_key(row: dict) -> tuple[str, str, int]:
    return (row["controller"], format_float(row["sigma"]), int(row["seed"]))


class ResultWriter:
    """Appends rows to ``episodes.csv`` and details to ``details.jsonl`` as they arrive."""

    def __init__(self, out_dir: str | Path) -> None:
        self.out_dir = Path(out_dir)
        self.out_dir.mkdir(parents=True, exist_ok=True)
        self.path = self.out_dir / EPISODES_FILE
        new = not self.path.exists() or self.path.stat().st_size == 0
        self.handle = self.path.open("a", newline="")
        self.writer = csv.writer(self.handle)
        if new:
            self.writer.writerow(ROW_FIELDS)
            self.handle.flush()
        self.details = (self.out_dir / DETAILS_FILE).open("a")

    def write(self, row: dict, details: dict) -> None:
        self.writer.writerow([_cell(row.get(name)) for name in ROW_FIELDS])
        self.handle.flush()
        if details:
            record = {"controller": row["controller"], "sigma": row["sigma"], "seed": row["seed"]}
            self.details.write(json.dumps({**record, **details}) + "\n")
            self.details.flush()

    def close(self) -> None:
        self.handle.close()
        self.details.close()


def sort_results(out_dir: str | Path) -> list[dict]:
    """Rewrite ``episodes.csv`` sorted by (controller, sigma, seed), so that the file does not
    depend on the order in which workers finished; returns the rows."""
    rows = sorted(read_rows(out_dir), key=lambda r: (r["controller"], r["sigma"], r["seed"]))
    path = Path(out_dir) / EPISODES_FILE
    temporary = path.with_suffix(".tmp")
    with temporary.open("w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(ROW_FIELDS)
        for row in rows:
            writer.writerow([_cell(row.get(name)) for name in ROW_FIELDS])
    temporary.replace(path)
    return rows


# -- backends -------------------------------------------------------------------------------------
def _local_results(
    tasks: list[EpisodeTask], workers: int, arguments: tuple
) -> Iterator[tuple[dict, dict]]:
    if workers <= 1:
        for task in tasks:
            yield run_task(task, *arguments)
        return
    # spawn: fresh interpreters, so nothing of the parent's state leaks into the episodes
    with ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn")) as pool:
        pending = {pool.submit(run_task, task, *arguments) for task in tasks}
        while pending:
            done, pending = wait(pending, return_when=FIRST_COMPLETED)
            for future in done:
                yield future.result()


def _ray_results(
    tasks: list[EpisodeTask], workers: int, arguments: tuple, address: str | None
) -> Iterator[tuple[dict, dict]]:
    try:
        import ray
    except ImportError as error:
        raise ValueError("backend 'ray' needs Ray: pip install 'marl-highway[ray]'") from error
    started_here = not ray.is_initialized()
    if started_here:
        options: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False}
        if address is None:
            options["num_cpus"] = max(workers, 1)
        ray.init(address=address, **options)
    try:
        remote_task = ray.remote(num_cpus=1)(run_task)
        shared = [ray.put(argument) for argument in arguments]
        pending = [remote_task.remote(task, *shared) for task in tasks]
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            for reference in done:
                yield ray.get(reference)
    finally:
        if started_here:
            ray.shutdown()


def evaluate(
    tasks: Sequence[EpisodeTask],
    make_env: EnvFactory,
    make_policies: PolicyFactory,
    episode_metrics: MetricsFunction | None = None,
    *,
    out_dir: str | Path | None = None,
    workers: int = 1,
    backend: str = "local",
    address: str | None = None,
    progress: Callable[[dict], None] | None = None,
) -> list[dict]:
    """Run every task not yet recorded in ``out_dir`` and return all rows, sorted.

    Each task is an independent episode (``run_task``); rows are written as they finish, so
    an interrupted sweep loses only the episodes in flight, and a rerun with the same
    ``out_dir`` skips what is recorded (delete rows to rerun them). ``progress(row)`` is
    called after each episode. ``backend`` is ``"local"`` or ``"ray"`` (``address``: an
    existing cluster, default a local instance with ``workers`` CPUs).
    """
    if backend not in ("local", "ray"):
        raise ValueError(f"backend = {backend!r} is not allowed; expected 'local' or 'ray'")
    if not (isinstance(workers, int) and workers >= 1):
        raise ValueError(f"workers = {workers!r} is not allowed; expected an integer >= 1")
    done = {row_key(row) for row in read_rows(out_dir)} if out_dir is not None else set()
    todo = [task for task in tasks if task.key not in done]
    arguments = (make_env, make_policies, episode_metrics)
    writer = ResultWriter(out_dir) if out_dir is not None else None
    rows: list[dict] = []
    try:
        if backend == "ray":
            results = _ray_results(todo, workers, arguments, address)
        else:
            results = _local_results(todo, workers, arguments)
        for row, details in results:
            rows.append(row)
            if writer is not None:
                writer.write(row, details)
            if progress is not None:
                progress(row)
    finally:
        if writer is not None:
            writer.close()
    if out_dir is not None:
        return sort_results(out_dir)
    return sorted(rows, key=lambda r: (r["controller"], r["sigma"], r["seed"]))
