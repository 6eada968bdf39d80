"""A parallel, resumable evaluation harness: many independent tasks, one row each.

The harness knows nothing of what a task means. A task is any picklable value with a
``key`` (a string that names it uniquely within a run); ``run(task) -> dict`` (a picklable
callable, typically an episode) returns the task's row, a JSON-ready dict. Backends:
``"local"`` (a process pool, or in-process with one worker) and ``"ray"`` (``pip install
'marl-highway[ray]'``; a local Ray instance or an existing cluster by address). The rows do
not depend on the backend or the number of workers, except for fields the row function
itself measures in wall-clock time.

Storage: ``out_dir/rows.jsonl``, one JSON object per task: the row plus ``key``, ``error``
(None, or the exception of a task that raised) and ``wall_s``. Rows are appended as tasks
finish; a rerun skips the keys already recorded; at the end the file is rewritten in task
order, so that it does not depend on which worker finished first.
"""

from __future__ import annotations

import json
import logging
import time
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from multiprocessing import get_context
from pathlib import Path
from typing import Any, Protocol

from marl_highway.validation import check_choice, check_integer

logger = logging.getLogger(__name__)

ROWS_FILE = "rows.jsonl"


class Task(Protocol):
    """What the harness needs of a task: a unique, stable ``key``."""

    @property
    def key(self) -> str: ...


RowFunction = Callable[[Any], dict]
"""``run(task) -> row``: a picklable callable returning a JSON-ready dict."""


def run_task(task: Task, run: RowFunction) -> dict:
    """Run one task; never raises. An exception becomes an error row (``error`` holds
    ``"Type: message"``); ``wall_s`` is the task's wall time in s."""
    start = time.perf_counter()
    try:
        row = dict(run(task))
        row["error"] = None
    except Exception as error:  # a task that raises becomes an error row
        logger.warning("task %s failed: %s", task.key, error)
        row = {"error": f"{type(error).__name__}: {error}"}
    row["key"] = task.key
    row["wall_s"] = time.perf_counter() - start
    return row


# -- results on disk ------------------------------------------------------------------------------
def read_rows(out_dir: str | Path) -> list[dict]:
    """The rows recorded in ``out_dir/rows.jsonl`` (in file order), or [] if there are none.

    A line that is not a complete JSON object (a run killed while writing it) is dropped
    with a warning, so that its task runs again.
    """
    path = Path(out_dir) / ROWS_FILE
    if not path.exists():
        return []
    rows = []
    for number, line in enumerate(path.read_text().splitlines(), start=1):
        if not line.strip():
            continue
        try:
            row = json.loads(line)
        except json.JSONDecodeError:
            logger.warning("%s:%d is not a complete row; its task will run again", path, number)
            continue
        if isinstance(row, dict) and "key" in row:
            rows.append(row)
    return rows


def _write_rows(path: Path, rows: Sequence[dict]) -> None:
    temporary = path.with_suffix(".tmp")
    with temporary.open("w") as handle:
        for row in rows:
            handle.write(json.dumps(row) + "\n")
    temporary.replace(path)


# -- backends -------------------------------------------------------------------------------------
def _local_results(tasks: Sequence[Task], workers: int, run: RowFunction) -> Iterator[dict]:
    if workers <= 1:
        for task in tasks:
            yield run_task(task, run)
        return
    # spawn: fresh interpreters, so nothing of the parent's state leaks into the tasks
    with ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn")) as pool:
        pending = {pool.submit(run_task, task, run) for task in tasks}
        while pending:
            done, pending = wait(pending, return_when=FIRST_COMPLETED)
            for future in done:
                yield future.result()


def _ray_results(
    tasks: Sequence[Task], workers: int, run: RowFunction, address: str | None
) -> Iterator[dict]:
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
        shared = ray.put(run)
        pending = [remote_task.remote(task, shared) for task in tasks]
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            for reference in done:
                yield ray.get(reference)
    finally:
        if started_here:
            ray.shutdown()


def evaluate(
    tasks: Sequence[Task],
    run: RowFunction,
    *,
    out_dir: str | Path | None = None,
    workers: int = 1,
    backend: str = "local",
    address: str | None = None,
    progress: Callable[[dict], None] | None = None,
) -> list[dict]:
    """Run every task not yet recorded in ``out_dir`` and return the rows of ``tasks``, in
    task order.

    Each task is independent (``run_task``); rows are written as they finish, so an
    interrupted run loses only the tasks in flight, and a rerun with the same ``out_dir``
    skips what is recorded (delete rows to rerun them). ``progress(row)`` is called after
    each task. ``backend`` is ``"local"`` or ``"ray"`` (``address``: an existing cluster,
    default a local instance with ``workers`` CPUs).
    """
    check_choice("evaluate", "backend", backend, ("local", "ray"))
    check_integer("evaluate", "workers", workers, 1)
    keys = [task.key for task in tasks]
    if len(set(keys)) != len(keys):
        duplicates = sorted({k for k in keys if keys.count(k) > 1})
        raise ValueError(f"evaluate: task keys must be unique, got duplicates {duplicates}")
    recorded = {row["key"]: row for row in read_rows(out_dir)} if out_dir is not None else {}
    todo = [task for task in tasks if task.key not in recorded]
    handle = None
    if out_dir is not None:
        Path(out_dir).mkdir(parents=True, exist_ok=True)
        handle = (Path(out_dir) / ROWS_FILE).open("a")
    try:
        if backend == "ray":
            results = _ray_results(todo, workers, run, address)
        else:
            results = _local_results(todo, workers, run)
        for row in results:
            recorded[row["key"]] = row
            if handle is not None:
                handle.write(json.dumps(row) + "\n")
                handle.flush()
            if progress is not None:
                progress(row)
    finally:
        if handle is not None:
            handle.close()
    rows = [recorded[key] for key in keys]
    if out_dir is not None:
        wanted = set(keys)
        others = [row for key, row in recorded.items() if key not in wanted]
        _write_rows(Path(out_dir) / ROWS_FILE, rows + others)
    return rows
