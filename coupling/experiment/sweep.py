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


def write_figures(settings: SweepSettings, rows: Sequence[dict], folder: Path) -> None:
    """Fig. 4 from the rows; Fig. 2 and an episode GIF from reruns of the sweep's episodes."""
    from coupling.experiment.figures import episode_gif, iterates_figure, loss_figure

    loss_figure(rows, folder / "loss_distribution.png")
    episode = settings.episode
    iterates_figure(
        folder / "dmpc_iterates.png",
        episode,
        SweepTask("pp-dmpc", max(settings.sigmas), settings.first_seed),
    )
    episode_gif(
        folder / "episode.gif",
        episode,
        SweepTask("pp-dmpc", min(settings.sigmas), settings.first_seed),
    )
