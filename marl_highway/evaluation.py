"""A parallel, resumable evaluation harness: many independent tasks, one row each.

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

import contextlib
import hashlib
import json
import logging
import os
import signal
import threading
import time
import traceback
from collections.abc import Callable, Iterator, Sequence
from multiprocessing import get_context
from multiprocessing.connection import Connection, wait
from pathlib import Path
from typing import Any, Protocol

from marl_highway.validation import check_choice, check_integer

logger = logging.getLogger(__name__)

ROWS_FILE = "rows.jsonl"
MANIFEST_FILE = "manifest.json"
HARNESS_FIELDS = ("key", "error", "traceback", "wall_s", "manifest_hash")
"""Fields the harness adds to every row."""


class Task(Protocol):
    """What the harness needs of a task: a unique, stable ``key``."""

    @property
    def key(self) -> str: ...


RowFunction = Callable[[Any], dict]
"""``run(task) -> row``: a picklable callable returning a JSON-ready dict."""


class SettingsMismatch(ValueError):
    """``out_dir`` holds a run with other settings; ``differences`` names them."""

    def __init__(self, out_dir: Path, differences: list[str]) -> None:
        self.differences = differences
        self.out_dir = out_dir
        super().__init__(
            f"{out_dir} holds a run with other settings ({'; '.join(differences)}); "
            "use another out_dir, or overwrite=True to discard it"
        )


class Interrupted(BaseException):
    """The run was stopped by ``signal_number``; ``recorded`` rows of this run's tasks are
    on disk. A ``BaseException``, like ``KeyboardInterrupt``, so that no task turns it into
    an error row."""

    def __init__(self, signal_number: int, recorded: int = 0, total: int = 0) -> None:
        self.signal_number = signal_number
        self.recorded = recorded
        self.total = total
        super().__init__(f"interrupted by {signal.Signals(signal_number).name}")

    @property
    def exit_code(self) -> int:
        """The shell's convention: 128 + the signal number (130 SIGINT, 143 SIGTERM)."""
        return 128 + self.signal_number


def run_task(task: Task, run: RowFunction) -> dict:
    """Run one task; never raises (``Exception``). An exception becomes an error row
    (``error`` holds ``"Type: message"``, ``traceback`` the formatted traceback); ``wall_s``
    is the task's wall time in s."""
    start = time.perf_counter()
    try:
        row = dict(run(task))
        row["error"] = None
    except Exception as error:  # a task that raises becomes an error row
        logger.warning("task %s failed: %s", task.key, error)
        row = {"error": f"{type(error).__name__}: {error}", "traceback": traceback.format_exc()}
    row["key"] = task.key
    row["wall_s"] = time.perf_counter() - start
    return row


# -- results on disk ------------------------------------------------------------------------------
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
    out_dir: Path, manifest: dict | None, overwrite: bool
) -> tuple[dict[str, dict], str | None]:
    """Check ``out_dir`` against ``manifest`` (before anything runs) and return the rows
    recorded under it (by key) and the manifest's hash."""
    manifest_path = out_dir / MANIFEST_FILE
    if overwrite:
        for name in (ROWS_FILE, MANIFEST_FILE):
            (out_dir / name).unlink(missing_ok=True)
    rows = read_rows(out_dir, repair=True)
    wanted_hash = manifest_hash(manifest) if manifest is not None else None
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
    if manifest is not None and not manifest_path.exists():
        out_dir.mkdir(parents=True, exist_ok=True)
        _write_json(manifest_path, manifest)
    return {row["key"]: row for row in rows}, wanted_hash


# -- backends -------------------------------------------------------------------------------------
def _worker(connection: Connection, run: RowFunction) -> None:
    # The terminal's Ctrl-C goes to the whole process group; the parent decides what stops.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    while True:
        try:
            task = connection.recv()
        except EOFError:  # the parent is gone
            return
        if task is None:
            return
        connection.send(run_task(task, run))


class _LocalWorkers:
    """``count`` spawned worker processes, one pipe each, fed one task at a time in task
    order. A worker that dies (e.g. a crash inside a native solver) turns its task into an
    error row and is replaced."""

    def __init__(self, count: int, run: RowFunction) -> None:
        self.context = get_context("spawn")  # fresh interpreters: nothing of ours leaks in
        self.run = run
        self.workers: list[tuple[Any, Connection]] = [self._start() for _ in range(count)]

    def _start(self) -> tuple[Any, Connection]:
        parent, child = self.context.Pipe()
        process = self.context.Process(target=_worker, args=(child, self.run), daemon=True)
        process.start()
        child.close()
        return process, parent

    def results(self, tasks: Sequence[Task], check: Callable[[], None]) -> Iterator[dict]:
        queue = list(reversed(tasks))
        busy: dict[Connection, tuple[int, Task]] = {}
        for index, (_, connection) in enumerate(self.workers):
            if queue:
                task = queue.pop()
                connection.send(task)
                busy[connection] = (index, task)
        while busy:
            check()
            for connection in wait(list(busy), timeout=0.5):
                index, task = busy.pop(connection)
                try:
                    row = connection.recv()
                except EOFError:
                    code = self.workers[index][0].exitcode
                    row = {
                        "key": task.key,
                        "error": f"WorkerDied: the worker process exited with code {code}",
                        "wall_s": None,
                    }
                    self.workers[index][0].join()
                    self.workers[index] = self._start()
                    connection = self.workers[index][1]
                yield row
                if queue:
                    task = queue.pop()
                    connection.send(task)
                    busy[connection] = (index, task)

    def kill(self) -> None:
        for process, connection in self.workers:
            if process.is_alive():
                process.kill()
            connection.close()
        for process, _ in self.workers:
            process.join(timeout=5)

    def close(self) -> None:
        for _, connection in self.workers:
            with contextlib.suppress(OSError):
                connection.send(None)
        for process, connection in self.workers:
            process.join(timeout=5)
            if process.is_alive():
                process.kill()
                process.join()
            connection.close()


def _ray_task(task: Task, run: RowFunction) -> dict:
    # As in the local workers: the terminal's Ctrl-C is for the driver, which decides.
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, signal.SIG_IGN)
    return run_task(task, run)


class _RayWorkers:
    """Ray tasks, one per harness task; a Ray instance started here is shut down at the end."""

    def __init__(self, count: int, run: RowFunction, address: str | None) -> None:
        try:
            import ray
        except ImportError as error:
            raise ValueError("backend 'ray' needs Ray: pip install 'marl-highway[ray]'") from error
        self.ray = ray
        self.started_here = not ray.is_initialized()
        if self.started_here:
            options: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False}
            if address is None:
                options["num_cpus"] = count
            ray.init(address=address, **options)
        self.run = run
        self.pending: list[Any] = []

    def results(self, tasks: Sequence[Task], check: Callable[[], None]) -> Iterator[dict]:
        ray = self.ray
        remote_task = ray.remote(num_cpus=1, max_retries=0)(_ray_task)
        shared = ray.put(self.run)
        self.pending = [remote_task.remote(task, shared) for task in tasks]
        while self.pending:
            check()
            done, self.pending = ray.wait(self.pending, num_returns=1, timeout=0.5)
            check()  # a row that finished after a signal may have been interrupted by it
            for reference in done:
                yield ray.get(reference)

    def kill(self) -> None:
        for reference in self.pending:
            with contextlib.suppress(Exception):
                self.ray.cancel(reference, force=True)
        self.close()

    def close(self) -> None:
        if self.started_here and self.ray.is_initialized():
            self.ray.shutdown()


class _InProcess:
    def __init__(self, run: RowFunction) -> None:
        self.run = run

    def results(self, tasks: Sequence[Task], check: Callable[[], None]) -> Iterator[dict]:
        for task in tasks:
            check()
            row = run_task(task, self.run)
            # a signal during the task interrupted it somewhere inside: never record its row
            check()
            yield row

    def kill(self) -> None:
        pass

    def close(self) -> None:
        pass


class _SignalGuard:
    """While active, SIGINT and SIGTERM stop the run; a second one calls ``on_second`` and
    exits the process at once. Outside the main thread (where Python cannot install
    handlers) nothing changes.

    With ``raise_at_once`` (tasks run in this process) the handler raises ``Interrupted``
    where the main thread is; otherwise it only records the signal, and the scheduling loop
    raises at its next ``check``: raising inside a library's native wait (Ray's) would
    corrupt its state. ``install`` again after a library that sets its own handlers (Ray's
    ``init``)."""

    def __init__(self, on_second: Callable[[], None]) -> None:
        self.on_second = on_second
        self.raise_at_once = False
        self.received: list[int] = []
        self.previous: dict[int, Any] = {}

    def _handler(self, number: int, frame: Any) -> None:
        if self.received:
            self.on_second()
            os._exit(128 + number)
        self.received.append(number)
        if self.raise_at_once:
            raise Interrupted(number)

    def check(self) -> None:
        """Raise ``Interrupted`` if a signal has arrived."""
        if self.received:
            raise Interrupted(self.received[0])

    def install(self) -> None:
        if threading.current_thread() is not threading.main_thread():
            return
        for number in (signal.SIGINT, signal.SIGTERM):
            previous = signal.signal(number, self._handler)
            self.previous.setdefault(number, previous)

    def __enter__(self) -> _SignalGuard:
        self.install()
        return self

    def __exit__(self, *exc_info: Any) -> None:
        for number, old in self.previous.items():
            signal.signal(number, old)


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
    check_choice("evaluate", "backend", backend, ("local", "ray"))
    check_integer("evaluate", "workers", workers, 1)
    keys = [task.key for task in tasks]
    if len(set(keys)) != len(keys):
        duplicates = sorted({k for k in keys if keys.count(k) > 1})
        raise ValueError(f"evaluate: task keys must be unique, got duplicates {duplicates}")
    out = Path(out_dir) if out_dir is not None else None
    recorded: dict[str, dict] = {}
    run_hash = manifest_hash(manifest) if manifest is not None else None
    if out is not None:
        recorded, run_hash = _prepare(out, manifest, overwrite)
    if retry_errors:
        recorded = {key: row for key, row in recorded.items() if row.get("error") is None}
    todo = [task for task in tasks if task.key not in recorded]
    row_file = None
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        row_file = _RowFile(out / ROWS_FILE)
    pool: _LocalWorkers | _RayWorkers | _InProcess | None = None
    finished = sum(key in recorded for key in keys)

    def kill_local_workers() -> None:
        if isinstance(pool, _LocalWorkers):
            pool.kill()

    try:
        with _SignalGuard(kill_local_workers) as guard:
            try:
                if backend == "ray":
                    pool = _RayWorkers(workers, run, address)
                    guard.install()
                elif workers > 1 and len(todo) > 1:
                    pool = _LocalWorkers(min(workers, len(todo)), run)
                else:
                    pool = _InProcess(run)
                    guard.raise_at_once = True
                for row in pool.results(todo, guard.check):
                    row["manifest_hash"] = run_hash
                    recorded[row["key"]] = row
                    finished += 1
                    if row_file is not None:
                        row_file.append(row)
                    if progress is not None:
                        progress(row)
            except Interrupted as stop:
                if pool is not None:
                    pool.kill()
                raise Interrupted(stop.signal_number, finished, len(keys)) from None
            except BaseException:
                if pool is not None:
                    pool.kill()
                raise
            pool.close()
    finally:
        if row_file is not None:
            row_file.close()
    rows = [recorded[key] for key in keys]
    if out is not None:
        wanted = set(keys)
        others = [row for key, row in recorded.items() if key not in wanted]
        _write_rows(out / ROWS_FILE, rows + others)
    return rows
