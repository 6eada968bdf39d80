"""The paper's Table I experiment, in one place: its tasks and episodes (``episodes``), the
aggregates and the table (``summary``), the whole sweep on disk (``sweep``) and the figures
(``figures``, needs matplotlib), the row's metrics (``metrics``), the scenarios' verification
(``feasibility``) and the ablation (``ablation``). Metric definitions: ``docs/metrics.md``.
"""

from coupling.experiment.episodes import (
    RunSettings,
    SweepTask,
    TableIEpisode,
    run_summary,
    sweep_tasks,
)
from coupling.experiment.metrics import (
    MEASURED_FIELDS,
    ROW_FIELDS,
    TIMING_FIELDS,
    planner_metrics,
)
from coupling.experiment.summary import (
    format_table,
    read_episodes_csv,
    summarize,
    task_rows,
    write_episodes_csv,
)
from coupling.experiment.sweep import SweepSettings, pending_tasks, run_sweep

__all__ = [
    "MEASURED_FIELDS",
    "ROW_FIELDS",
    "TIMING_FIELDS",
    "RunSettings",
    "SweepSettings",
    "SweepTask",
    "TableIEpisode",
    "format_table",
    "pending_tasks",
    "planner_metrics",
    "read_episodes_csv",
    "run_summary",
    "run_sweep",
    "summarize",
    "sweep_tasks",
    "task_rows",
    "write_episodes_csv",
]
