"""A whole Table I sweep: tasks in, ``out_dir`` with rows, table, summary and figures out.

``run_sweep`` is what ``marl-highway evaluate`` calls; it writes into ``out_dir``:
``rows.jsonl`` (the harness's store, resumable), ``episodes.csv`` (the scalar columns, one
line per episode), ``table.md``, ``summary.json`` and, with ``figures``, ``figures/``.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from coupling.experiment.episodes import SweepTask, TableIEpisode, sweep_tasks
from coupling.experiment.summary import (
    EPISODES_FILE,
    format_table,
    summarize,
    task_rows,
    write_episodes_csv,
)
from marl_highway.evaluation import evaluate, read_rows

TIMING_TOTALS = ("wall_s", "planner_s", "prediction_s", "simulation_s")


@dataclass(frozen=True)
class SweepSettings:
    """Everything that defines a sweep (SI units)."""

    controllers: tuple[str, ...] = ("dc-mpc", "dc-mpc-previous-plan", "pp-dmpc")
    sigmas: tuple[float, ...] = (0.1, 0.5, 1.0)
    """Model predictor noise ``sigma_a`` in m/s^2."""
    scenarios: int = 100
    first_seed: int = 0
    predictor: str = "model"
    num_cars: int = 10
    max_time: float = 30.0
    """s."""

    @property
    def tasks(self) -> list[SweepTask]:
        seeds = range(self.first_seed, self.first_seed + self.scenarios)
        return sweep_tasks(self.controllers, self.sigmas, seeds)

    @property
    def episode(self) -> TableIEpisode:
        return TableIEpisode({"num_cars": self.num_cars, "max_time": self.max_time}, self.predictor)


def pending_tasks(settings: SweepSettings, out_dir: str | Path) -> int:
    """How many of the sweep's episodes are not yet recorded in ``out_dir``."""
    recorded = {row["key"] for row in read_rows(out_dir)}
    return sum(task.key not in recorded for task in settings.tasks)


def run_sweep(
    settings: SweepSettings,
    out_dir: str | Path,
    *,
    workers: int = 1,
    backend: str = "local",
    address: str | None = None,
    figures: bool = False,
    command: str | None = None,
    progress: Callable[[dict], None] | None = None,
) -> dict[str, Any]:
    """Run (or resume) the sweep into ``out_dir``; returns the summary, which also holds
    the Markdown table under ``"table"``. ``command`` is recorded in ``summary.json``."""
    out = Path(out_dir)
    tasks = settings.tasks
    ran: list[dict] = []

    def on_row(row: dict) -> None:
        ran.append(row)
        if progress is not None:
            progress(row)

    start = time.perf_counter()
    rows = task_rows(
        tasks,
        evaluate(
            tasks,
            settings.episode,
            out_dir=out,
            workers=workers,
            backend=backend,
            address=address,
            progress=on_row,
        ),
    )
    wall = time.perf_counter() - start
    summary = summarize(rows)
    summary["run"] = {
        "command": command,
        "episodes": len(rows),
        "episodes_run_now": len(ran),
        "wall_time_s": wall,
        "episodes_per_minute": 60.0 * len(ran) / wall if wall > 0 else None,
        "workers": workers,
        "backend": backend,
        "episode_time_s": {
            name: float(sum(r[name] or 0.0 for r in rows)) for name in TIMING_TOTALS
        },
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    write_episodes_csv(rows, out / EPISODES_FILE)
    table = format_table(summary)
    (out / "table.md").write_text(table)
    if figures:
        write_figures(settings, rows, out / "figures")
    return {**summary, "table": table}


def figure_tasks(rows: Sequence[dict]) -> tuple[SweepTask, SweepTask]:
    """The sweep's episodes that the figures rerun, chosen by rules on the rows (stated in
    the README's captions): for Fig. 2 the PP-DMPC episode at the largest sigma with the
    most Algorithm 1 iterations per run; for the GIF the successful PP-DMPC episode at the
    smallest sigma that took longest (the truck gauged longest before it merged), or the
    first PP-DMPC episode at that sigma when none succeeded. Ties go to the smaller seed."""
    pp = [r for r in rows if r["controller"] == "pp-dmpc" and r["outcome"] != "error"]
    if not pp:
        raise ValueError("the figures need PP-DMPC episodes in the sweep")
    largest, smallest = max(r["sigma"] for r in pp), min(r["sigma"] for r in pp)
    noisy = [r for r in pp if r["sigma"] == largest]
    iterated = max(noisy, key=lambda r: (r["mean_iterations"] or 0.0, -r["seed"]))
    calm = [r for r in pp if r["sigma"] == smallest]
    merged = [r for r in calm if r["success"]]
    if merged:
        shown = max(merged, key=lambda r: (r["completion_time_s"], -r["seed"]))
    else:
        shown = min(calm, key=lambda r: r["seed"])
    return (
        SweepTask("pp-dmpc", largest, iterated["seed"]),
        SweepTask("pp-dmpc", smallest, shown["seed"]),
    )


def write_figures(settings: SweepSettings, rows: Sequence[dict], folder: Path) -> None:
    """Fig. 4 from the rows; Fig. 2 and an episode GIF from reruns of the sweep's episodes
    chosen by ``figure_tasks``."""
    from coupling.experiment.figures import episode_gif, iterates_figure, loss_figure

    loss_figure(rows, folder / "loss_distribution.png")
    iterates_task, gif_task = figure_tasks(rows)
    episode = settings.episode
    iterates_figure(folder / "dmpc_iterates.png", episode, iterates_task)
    episode_gif(folder / "episode.gif", episode, gif_task)
