"""Where the harness's tasks run: in this process, in spawned worker processes, or as Ray
tasks (a local Ray instance of our own, or an existing cluster by address); and the signal
guard that stops them cleanly. ``marl_highway.evaluation`` schedules and stores."""

from __future__ import annotations

import contextlib
import logging
import os
import signal
import socket
import threading
import time
import traceback
from collections.abc import Callable, Iterator, Sequence
from multiprocessing import get_context
from multiprocessing.connection import Connection, wait
from typing import Any, Protocol

logger = logging.getLogger(__name__)

RAY_CONNECT_TIMEOUT_S = 3.0
"""s to wait for a Ray cluster's address to accept a connection before giving up."""


class Task(Protocol):
    """What the harness needs of a task: a unique, stable ``key``."""

    @property
    def key(self) -> str: ...


RowFunction = Callable[[Any], dict]
"""``run(task) -> row``: a picklable callable returning a JSON-ready dict."""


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


def check_ray_address(address: str, timeout: float = RAY_CONNECT_TIMEOUT_S) -> None:
    """Raise ``ValueError`` naming ``address`` unless it is ``HOST:PORT`` and accepts a TCP
    connection within ``timeout`` s (``ray.init`` would otherwise retry for minutes)."""
    host, _, port = str(address).rpartition(":")
    if not host or not port.isdigit():
        raise ValueError(
            f"address = {address!r} is not allowed; expected HOST:PORT of a Ray cluster's "
            "head (e.g. 10.0.0.5:6379)"
        )
    try:
        with socket.create_connection((host, int(port)), timeout=timeout):
            pass
    except OSError as error:
        raise ValueError(
            f"address = {address!r} is not allowed; no Ray cluster answers there within "
            f"{timeout:g} s ({error.strerror or error})"
        ) from None


class _RayWorkers:
    """Ray tasks, one per harness task. Without ``address`` a local Ray instance of our own
    is started (``address="local"``: never a cluster Ray would otherwise discover on the
    machine) and shut down at the end; with one, that cluster is joined after
    ``check_ray_address``."""

    def __init__(self, count: int, run: RowFunction, address: str | None) -> None:
        try:
            import ray
        except ImportError as error:
            raise ValueError("backend 'ray' needs Ray: pip install 'marl-highway[ray]'") from error
        if address is not None:
            check_ray_address(address)
        self.ray = ray
        self.started_here = not ray.is_initialized()
        if self.started_here:
            options: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False}
            if address is None:
                options.update(address="local", num_cpus=count)
            else:
                options["address"] = address
            ray.init(**options)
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
