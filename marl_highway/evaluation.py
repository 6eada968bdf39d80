"""A parallel, resumable evaluation harness: many independent tasks, one row each (the
backends that run them are ``marl_highway.backends``).

The harness knows nothing of what a task means. A task is any picklable value with a
``key`` (a string that names it uniquely within a run); ``run(task) -> dict`` (a picklable
callable, typically an episode) returns the task's row, a JSON-ready dict. Backends:
``"local"`` (worker processes, or in-process with one worker) and ``"ray"`` (``pip install
'marl-highway[ray]'``; a local Ray instance or an existing cluster by address). The rows do
not depend on the backend or the number of workers, except for fields the row function
itself measures in wall-clock time.

Storage, in ``out_dir``:

- ``manifest.json``: the run's settings (any JSON-ready dict the caller passes as
  ``manifest``), written before the first task. A rerun with the same manifest resumes; with
  another it stops before running anything (``SettingsMismatch``) unless ``overwrite``.
- ``rows.jsonl``: one JSON object per task, the row plus ``key``, ``error`` (None, or
  ``"Type: message"`` of a task that raised; its ``traceback`` rides along), ``wall_s`` and
  ``manifest_hash`` (the manifest it was computed under, so that a stray row is detected).
  Each row is appended with a single write as its task finishes; a half line left by a
  killed run is dropped (with a warning) and its task reruns; at the end the file is
  rewritten in task order, so that it does not depend on which worker finished first.

Interruption: SIGINT or SIGTERM during ``evaluate`` stops scheduling, stops the workers
(local processes are killed, Ray tasks cancelled and a Ray instance started here shut down),
keeps every recorded row and raises ``Interrupted``; a second signal exits the process at
once (after killing the local workers).
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from marl_highway.backends import (
    Interrupted,
    RowFunction,
    Task,
    _InProcess,
    _LocalWorkers,
    _RayWorkers,
    _SignalGuard,
    run_task,
)
from marl_highway.validation import check_choice, check_integer, require

__all__ = [
    "HARNESS_FIELDS",
    "MANIFEST_FILE",
    "ROWS_FILE",
    "Interrupted",
    "RowFunction",
    "SettingsMismatch",
    "Task",
    "add_rows",
    "evaluate",
    "manifest_differences",
    "manifest_hash",
    "read_rows",
    "run_task",
]

logger = logging.getLogger(__name__)

ROWS_FILE = "rows.jsonl"
MANIFEST_FILE = "manifest.json"
HARNESS_FIELDS = ("key", "error", "traceback", "wall_s", "manifest_hash")
"""Fields the harness adds to every row."""


class SettingsMismatch(ValueError):
    """``out_dir`` holds a run with other settings; ``differences`` names them."""

    def __init__(self, out_dir: Path, differences: list[str]) -> None:
        self.differences = differences
        self.out_dir = out_dir
        super().__init__(
            f"{out_dir} holds a run with other settings ({'; '.join(differences)}); "
            "use another out_dir, or overwrite=True to discard it"
        )


def manifest_hash(manifest: dict) -> str:
    """A short, stable hash of a JSON-ready dict (keys sorted)."""
    text = json.dumps(manifest, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _flatten(value: Any, prefix: str = "") -> dict[str, Any]:
    if isinstance(value, dict):
        flat: dict[str, Any] = {}
        for key, item in value.items():
            flat.update(_flatten(item, f"{prefix}.{key}" if prefix else str(key)))
        return flat
    return {prefix: value}


def manifest_differences(recorded: dict, wanted: dict) -> list[str]:
    """``"name: recorded -> wanted"`` for every setting (dotted path) that differs."""
    old, new = _flatten(recorded), _flatten(json.loads(json.dumps(wanted)))
    return [
        f"{name}: {old.get(name, '(absent)')!r} -> {new.get(name, '(absent)')!r}"
        for name in sorted(set(old) | set(new))
        if old.get(name) != new.get(name)
    ]


def read_rows(out_dir: str | Path | None, repair: bool = False) -> list[dict]:
    """The rows recorded in ``out_dir/rows.jsonl`` (in file order), or [] if there are none.

    A line that is not a complete JSON object (a run killed while writing it) is dropped
    with a warning, so that its task runs again; with ``repair`` the file is rewritten
    without it, so that rows appended later start on a line of their own.
    """
    if out_dir is None:
        return []
    path = Path(out_dir) / ROWS_FILE
    if not path.exists():
        return []
    rows, broken = [], 0
    for number, line in enumerate(path.read_text().splitlines(), start=1):
        if not line.strip():
            continue
        try:
            row = json.loads(line)
        except json.JSONDecodeError:
            row = None
        if not isinstance(row, dict) or "key" not in row:
            logger.warning("%s:%d is not a complete row; its task will run again", path, number)
            broken += 1
            continue
        rows.append(row)
    if repair and (broken or not path.read_bytes().endswith(b"\n")):
        _write_rows(path, rows)
    return rows


def _write_rows(path: Path, rows: Sequence[dict]) -> None:
    temporary = path.with_suffix(".tmp")
    with temporary.open("w") as handle:
        for row in rows:
            handle.write(json.dumps(row) + "\n")
    temporary.replace(path)


def _write_json(path: Path, value: dict) -> None:
    temporary = path.with_suffix(".tmp")
    temporary.write_text(json.dumps(value, indent=2, sort_keys=True) + "\n")
    temporary.replace(path)


class _RowFile:
    """``rows.jsonl`` opened for appending: one ``os.write`` per row, so that a killed run
    leaves at most one incomplete line (which ``read_rows`` drops)."""

    def __init__(self, path: Path) -> None:
        self.descriptor = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)

    def append(self, row: dict) -> None:
        os.write(self.descriptor, (json.dumps(row) + "\n").encode())

    def close(self) -> None:
        os.close(self.descriptor)


def _prepare(
    out_dir: Path, manifest: dict | None, overwrite: bool, write: bool = True
) -> tuple[dict[str, dict], str | None]:
    """Check ``out_dir`` against ``manifest`` (before anything runs) and return the rows
    recorded under it (by key) and the manifest's hash; with ``write``, also discard what
    ``overwrite`` discards, drop a half-written last row and write the manifest, else
    only check."""
    manifest_path = out_dir / MANIFEST_FILE
    wanted_hash = manifest_hash(manifest) if manifest is not None else None
    if overwrite:
        if not write:
            return {}, wanted_hash
        for name in (ROWS_FILE, MANIFEST_FILE):
            (out_dir / name).unlink(missing_ok=True)
    rows = read_rows(out_dir, repair=write)
    if manifest is not None:
        if manifest_path.exists():
            differences = manifest_differences(json.loads(manifest_path.read_text()), manifest)
            if differences:
                raise SettingsMismatch(out_dir, differences)
        elif rows:
            raise SettingsMismatch(out_dir, [f"{len(rows)} rows recorded without a manifest"])
    stray = [row["key"] for row in rows if row.get("manifest_hash") != wanted_hash]
    if stray:
        raise SettingsMismatch(
            out_dir, [f"{len(stray)} rows recorded under other settings (first: {stray[0]})"]
        )
    if write and manifest is not None and not manifest_path.exists():
        out_dir.mkdir(parents=True, exist_ok=True)
        _write_json(manifest_path, manifest)
    return {row["key"]: row for row in rows}, wanted_hash


def add_rows(out_dir: str | Path, manifest: dict, rows: Sequence[dict]) -> int:
    """Record ``rows`` (each with its ``key``) in ``out_dir`` under ``manifest`` as if they
    had been run there (rows computed elsewhere under the same settings: the suite takes
    the exit family's from a Table I run); a key already recorded is left alone. Checks
    ``out_dir`` as a resume does (``SettingsMismatch``). Returns the rows added."""
    out = Path(out_dir)
    recorded, run_hash = _prepare(out, manifest, overwrite=False)
    fresh = [row for row in rows if row["key"] not in recorded]
    if fresh:
        handle = _RowFile(out / ROWS_FILE)
        try:
            for row in fresh:
                handle.append({**row, "manifest_hash": run_hash})
        finally:
            handle.close()
    return len(fresh)


def _checked_keys(
    tasks: Sequence[Task], workers: int, backend: str, address: str | None
) -> list[str]:
    """The tasks' keys, after checking them (unique) and the arguments of ``evaluate``."""
    check_choice("evaluate", "backend", backend, ("local", "ray"))
    check_integer("evaluate", "workers", workers, 1)
    keys = [task.key for task in tasks]
    if len(set(keys)) != len(keys):
        duplicates = sorted({k for k in keys if keys.count(k) > 1})
        raise ValueError(f"evaluate: task keys must be unique, got duplicates {duplicates}")
    require(
        address is None or backend == "ray",
        "evaluate",
        "address",
        address,
        "expected None unless backend = 'ray' (the address of a Ray cluster)",
    )
    return keys


def _recorded(
    out: Path | None, manifest: dict | None, overwrite: bool, retry_errors: bool
) -> tuple[dict[str, dict], str | None]:
    """The rows already recorded in ``out`` (by key; without the error rows when
    ``retry_errors``) and the run's manifest hash; ``out`` is prepared for writing."""
    if out is None:
        return {}, manifest_hash(manifest) if manifest is not None else None
    recorded, run_hash = _prepare(out, manifest, overwrite)
    if retry_errors:
        recorded = {key: row for key, row in recorded.items() if row.get("error") is None}
    return recorded, run_hash


def _in_task_order(out: Path | None, keys: Sequence[str], recorded: dict) -> list[dict]:
    """The rows of ``keys`` in their order; ``out``'s rows file is rewritten in that order
    (rows of other keys after them)."""
    rows = [recorded[key] for key in keys]
    if out is not None:
        wanted = set(keys)
        _write_rows(out / ROWS_FILE, rows + [r for k, r in recorded.items() if k not in wanted])
    return rows


class _Store:
    """Where finished rows go: ``recorded`` (by key), each marked with the run's manifest
    hash, appended to ``out``'s rows file as it arrives, and reported to ``progress``."""

    def __init__(self, recorded: dict, run_hash: str | None, out: Path | None, progress) -> None:
        self.recorded, self.run_hash, self.progress = recorded, run_hash, progress
        self.row_file = None
        if out is not None:
            out.mkdir(parents=True, exist_ok=True)
            self.row_file = _RowFile(out / ROWS_FILE)

    def add(self, row: dict) -> None:
        row["manifest_hash"] = self.run_hash
        self.recorded[row["key"]] = row
        if self.row_file is not None:
            self.row_file.append(row)
        if self.progress is not None:
            self.progress(row)

    def close(self) -> None:
        if self.row_file is not None:
            self.row_file.close()


def _choose_pool(ray_pool, workers: int, pending: int, run: RowFunction, guard):
    """Where the ``pending`` tasks run: the Ray pool if there is one (signals caught by the
    guard), worker processes for more than one task and worker, else this process (a
    signal raises at once)."""
    if ray_pool is not None:
        guard.install()
        return ray_pool
    if workers > 1 and pending > 1:
        return _LocalWorkers(min(workers, pending), run)
    guard.raise_at_once = True
    return _InProcess(run)


def evaluate(
    tasks: Sequence[Task],
    run: RowFunction,
    *,
    out_dir: str | Path | None = None,
    workers: int = 1,
    backend: str = "local",
    address: str | None = None,
    progress: Callable[[dict], None] | None = None,
    manifest: dict | None = None,
    overwrite: bool = False,
    retry_errors: bool = False,
) -> list[dict]:
    """Run every task not yet recorded in ``out_dir`` and return the rows of ``tasks``, in
    task order.

    Each task is independent (``run_task``); rows are written as they finish, so an
    interrupted run loses only the tasks in flight, and a rerun with the same ``out_dir``
    and ``manifest`` skips what is recorded; ``retry_errors`` reruns the recorded error
    rows, ``overwrite`` starts ``out_dir`` afresh. ``progress(row)`` is called after each
    task. ``backend`` is ``"local"`` or ``"ray"`` (``address``: an existing cluster, default
    a local instance with ``workers`` CPUs).

    Raises:
        SettingsMismatch: ``out_dir`` holds rows of another manifest (before any task runs).
        Interrupted: SIGINT or SIGTERM arrived; the recorded rows are kept.
    """
    keys = _checked_keys(tasks, workers, backend, address)
    out = Path(out_dir) if out_dir is not None else None
    if out is not None:
        _prepare(out, manifest, overwrite, write=False)
    # Ray first: a cluster that cannot be reached fails here, before anything is written
    ray_pool = _RayWorkers(workers, run, address) if backend == "ray" else None
    recorded, run_hash = _recorded(out, manifest, overwrite, retry_errors)
    todo = [task for task in tasks if task.key not in recorded]
    store = _Store(recorded, run_hash, out, progress)
    pool: _LocalWorkers | _RayWorkers | _InProcess | None = None

    def kill_local_workers() -> None:
        if isinstance(pool, _LocalWorkers):
            pool.kill()

    try:
        with _SignalGuard(kill_local_workers) as guard:
            try:
                pool = _choose_pool(ray_pool, workers, len(todo), run, guard)
                for row in pool.results(todo, guard.check):
                    store.add(row)
            except BaseException as stop:
                if pool is not None:
                    pool.kill()
                if isinstance(stop, Interrupted):
                    finished = sum(key in recorded for key in keys)
                    raise Interrupted(stop.signal_number, finished, len(keys)) from None
                raise
            pool.close()
    finally:
        store.close()
    return _in_task_order(out, keys, recorded)
