"""``marl-highway evaluate`` as a researcher runs it, in real processes: interrupted by
SIGINT or SIGTERM and resumed it gives exactly the rows of an uninterrupted run and leaves
no process behind; other settings in the same folder are refused; bad arguments are named
and write nothing."""

from __future__ import annotations

import json
import os
import select
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from coupling.cli import main
from coupling.experiment import MEASURED_FIELDS
from marl_highway.evaluation import MANIFEST_FILE, ROWS_FILE, read_rows

SWEEP = ["evaluate", "--scenarios", "4", "--controllers", "mpc,keep-lane", "--cars", "3",
         "--max-time", "2", "--workers", "2", "--no-record-command"]  # fmt: skip
"""Eight quick episodes (``mpc`` solves IPOPT, ``keep-lane`` does not; neither uses a
predictor, so each runs once per seed) on two workers."""


def comparable(out: Path) -> list[dict]:
    """The rows of ``out`` without what differs between runs of the same episode."""
    skipped = {*MEASURED_FIELDS, "wall_s"}
    return [{k: v for k, v in row.items() if k not in skipped} for row in read_rows(out)]


def command(out: Path, *extra: str) -> list[str]:
    return [sys.executable, "-m", "coupling.cli", *SWEEP, "--out", str(out), *extra]


def descendants(pid: int) -> set[int]:
    """Every live descendant of ``pid``, from ``/proc``."""
    children: dict[int, list[int]] = {}
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        children.setdefault(int(fields[1]), []).append(int(entry.name))
    found, frontier = set(), [pid]
    while frontier:
        for child in children.get(frontier.pop(), []):
            if child not in found:
                found.add(child)
                frontier.append(child)
    return found


def alive(pid: int) -> bool:
    try:
        state = (Path("/proc") / str(pid) / "stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def command_line(pid: int) -> str:
    try:
        return (Path("/proc") / str(pid) / "cmdline").read_bytes().replace(b"\0", b" ").decode()
    except OSError:
        return "?"


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory) -> list[dict]:
    out = tmp_path_factory.mktemp("uninterrupted")
    subprocess.run(command(out), check=True, capture_output=True, timeout=300)
    return comparable(out)


def interrupt(
    out: Path, number: int, *extra: str, grace: float = 10.0
) -> tuple[subprocess.CompletedProcess, float]:
    """Start the sweep, send ``number`` once its first rows are on disk and return the
    finished process and the seconds from the signal to its exit; every process the sweep
    started must be gone ``grace`` s after it exits."""
    process = subprocess.Popen(
        command(out, *extra), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    rows = out / ROWS_FILE
    deadline = time.monotonic() + 240
    while not (rows.exists() and rows.read_text().count("\n") >= 2):
        assert process.poll() is None, process.communicate()
        assert time.monotonic() < deadline, "no rows within 240 s"
        time.sleep(0.05)
    family = descendants(process.pid)
    sent = time.monotonic()
    process.send_signal(number)
    stdout, stderr = process.communicate(timeout=60)
    elapsed = time.monotonic() - sent
    deadline = time.monotonic() + grace
    while any(alive(pid) for pid in family) and time.monotonic() < deadline:
        time.sleep(0.1)
    left = {pid: command_line(pid) for pid in family if alive(pid)}
    assert not left, f"processes left behind: {left}"
    assert family or "--workers" in extra, "the sweep started no worker processes"
    return subprocess.CompletedProcess(process.args, process.returncode, stdout, stderr), elapsed


@pytest.mark.parametrize(
    ("number", "code", "extra"),
    [
        (signal.SIGINT, 130, ()),
        (signal.SIGTERM, 143, ()),
        (signal.SIGINT, 130, ("--workers", "1")),  # the episodes run in the main process
    ],
)
def test_an_interrupted_sweep_resumes_to_the_rows_of_an_uninterrupted_one(
    tmp_path, uninterrupted, number, code, extra
):
    finished, _ = interrupt(tmp_path, number, *extra)  # its timeouts guard against hangs
    assert finished.returncode == code, finished.stderr
    message = finished.stderr.strip().splitlines()[-1]
    recorded = read_rows(tmp_path)
    assert f"{len(recorded)} of 8 episodes recorded in {tmp_path}" in message
    assert "resume with: marl-highway evaluate" in message and "Traceback" not in finished.stderr
    assert 2 <= len(recorded) < 8, "interrupt after the first rows, before the last"
    resumed = subprocess.run(command(tmp_path), capture_output=True, text=True, timeout=300)
    assert resumed.returncode == 0, resumed.stderr
    assert comparable(tmp_path) == uninterrupted


def test_a_second_ctrl_c_exits_at_once_and_leaves_no_process(tmp_path):
    process = subprocess.Popen(
        command(tmp_path), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    rows = tmp_path / ROWS_FILE
    deadline = time.monotonic() + 240
    while not (rows.exists() and rows.read_text().count("\n") >= 1):
        assert process.poll() is None and time.monotonic() < deadline
        time.sleep(0.05)
    family = descendants(process.pid)
    process.send_signal(signal.SIGINT)
    process.send_signal(signal.SIGINT)
    process.communicate(timeout=120)  # a hang guard, not a speed test
    assert process.returncode == 130
    deadline = time.monotonic() + 60
    while [pid for pid in family if alive(pid)] and time.monotonic() < deadline:
        time.sleep(0.1)  # wait for the event (every worker gone), up to the guard
    assert not [pid for pid in family if alive(pid)]
    assert all(row["key"] for row in read_rows(tmp_path))


def test_ray_interrupted_and_resumed_gives_the_same_rows(tmp_path, uninterrupted):
    pytest.importorskip("ray")
    # Ray's dashboard agent fate-shares with its raylet by polling: it exits up to about
    # 10 s after ``ray.shutdown`` has stopped the raylet.
    finished, _ = interrupt(tmp_path, signal.SIGINT, "--backend", "ray", grace=30.0)
    assert finished.returncode == 130, finished.stderr
    assert "resume with:" in finished.stderr
    resumed = subprocess.run(
        command(tmp_path, "--backend", "ray"), capture_output=True, text=True, timeout=300
    )
    assert resumed.returncode == 0, resumed.stderr
    assert comparable(tmp_path) == uninterrupted


def test_other_settings_in_the_same_folder_are_refused_before_running(tmp_path, capsys):
    small = ["evaluate", "--scenarios", "1", "--controllers", "keep-lane", "--cars", "2",
             "--max-time", "1", "--out", str(tmp_path)]  # fmt: skip
    assert main(small) == 0
    rows_before = (tmp_path / ROWS_FILE).read_text()
    manifest_before = (tmp_path / MANIFEST_FILE).read_text()
    capsys.readouterr()
    assert main([*small, "--cars", "3", "--predictor", "constant-velocity"]) == 2
    error = capsys.readouterr().err
    assert "argument --out" in error and "num_cars: 2 -> 3" in error
    assert "predictor: 'model' -> 'constant-velocity'" in error and "--overwrite" in error
    assert (tmp_path / ROWS_FILE).read_text() == rows_before
    assert (tmp_path / MANIFEST_FILE).read_text() == manifest_before
    assert main(small) == 0  # the same settings resume
    assert "this run: 0" in capsys.readouterr().out
    assert main([*small, "--cars", "3", "--overwrite"]) == 0
    assert json.loads((tmp_path / MANIFEST_FILE).read_text())["settings"]["num_cars"] == 3


def test_a_stray_row_is_detected(tmp_path, capsys):
    small = ["evaluate", "--scenarios", "1", "--controllers", "keep-lane", "--cars", "2",
             "--max-time", "1", "--out", str(tmp_path)]  # fmt: skip
    assert main(small) == 0
    with (tmp_path / ROWS_FILE).open("a") as handle:
        handle.write(json.dumps({"key": "keep-lane/-/7", "manifest_hash": "0123"}) + "\n")
    capsys.readouterr()
    assert main(small) == 2
    assert "1 rows recorded under other settings (first: keep-lane/-/7)" in capsys.readouterr().err


def test_a_controller_without_predictor_runs_once_per_seed(tmp_path, capsys):
    argv = ["evaluate", "--scenarios", "2", "--controllers", "keep-lane", "--sigmas", "0.1,0.5",
            "--cars", "2", "--max-time", "1", "--out", str(tmp_path)]  # fmt: skip
    assert main(argv) == 0
    captured = capsys.readouterr()
    assert "use no predictor; --predictor/--sigmas ignored" in captured.err
    assert [r["key"] for r in read_rows(tmp_path)] == ["keep-lane/-/0", "keep-lane/-/1"]
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["results"]["keep-lane"]["0.1"]["episodes"] == 2
    assert summary["results"]["keep-lane"]["0.5"] == summary["results"]["keep-lane"]["0.1"]
    assert "ran once per seed" in (tmp_path / "table.md").read_text()
    assert len(summary["run"]["peak_memory_mb_per_worker"]) == 1
    assert summary["run"]["peak_memory_mb_per_worker"][0] > 50


@pytest.mark.parametrize(
    ("arguments", "named"),
    [
        (["evaluate", "--scenarios", "0"], "--scenarios"),
        (["evaluate", "--first-seed", "-1"], "--first-seed"),
        (["evaluate", "--sigmas", "0.1,-2"], "--sigmas"),
        (["evaluate", "--sigmas", "inf"], "--sigmas"),
        (["evaluate", "--workers", "0"], "--workers"),
        (["evaluate", "--cars", "-1"], "--cars"),
        (["evaluate", "--controllers", "dc-mpc,warp-drive"], "--controllers"),
        (["evaluate", "--predictor", "oracle"], "--predictor"),
        (["evaluate", "--out", "/proc/no-such-folder"], "--out"),
        (["evaluate", "--max-time", "0.1", "--scenarios", "1"], "--max-time"),
        (["run", "--seed", "-1"], "--seed"),
        (["run", "--gif", "/proc/no/episode.gif"], "--gif"),
        (["run", "--lanes", "9"], "--lanes"),
        (["run", "--sigma", "nan"], "--sigma"),
    ],
)
def test_a_bad_argument_is_named_with_exit_code_2_and_writes_nothing(
    tmp_path, monkeypatch, capsys, arguments, named
):
    monkeypatch.chdir(tmp_path)
    argv = [*arguments]
    if arguments[0] == "evaluate" and "--out" not in arguments:
        argv += ["--out", str(tmp_path / "out")]
    try:
        code = main(argv)
    except SystemExit as exit_info:
        code = exit_info.code
    assert code == 2
    error = capsys.readouterr().err
    assert f"argument {named}" in error and "Traceback" not in error
    assert list(tmp_path.iterdir()) == []


def test_a_lane_narrower_than_the_truck_is_refused():
    import marl_highway

    for lane_width in (1.0, 2.0, 3.0):
        with pytest.raises(ValueError, match=f"RoadConfig.lane_width = {lane_width}"):
            marl_highway.parallel_env(lane_width=lane_width)
    marl_highway.parallel_env(lane_width=3.5).reset(seed=0)


def test_run_json_names_its_controller_predictor_and_sigma(capsys):
    assert main(["run", "--cars", "2", "--max-time", "0.4", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert (summary["controller"], summary["predictor"], summary["sigma"]) == (
        "pp-dmpc",
        "model",
        0.1,
    )
    argv = ["run", "--controller", "keep-lane", "--sigma", "0.5", "--max-time", "0.4", "--json"]
    assert main(argv) == 0
    captured = capsys.readouterr()
    assert "uses no predictor; --predictor/--sigma ignored" in captured.err
    summary = json.loads(captured.out)
    assert (summary["controller"], summary["predictor"], summary["sigma"]) == (
        "keep-lane",
        None,
        None,
    )


def test_progress_off_a_terminal_is_one_line_per_tenth(tmp_path):
    from coupling.cli import Progress

    log = tmp_path / "progress.log"
    with log.open("w") as stream:
        progress = Progress(20, stream=stream)
        for index in range(20):
            progress({"key": f"task/{index}", "error": "boom" if index == 3 else None})
        progress.close()
    lines = log.read_text().splitlines()
    assert len(lines) == 10
    assert lines[0].startswith("marl-highway: 2/20 episodes (10 %), 0 errors, about")
    assert lines[-1].startswith("marl-highway: 20/20 episodes (100 %), 1 error,")
    with log.open("w") as stream:  # 2 of 12 is 17 %, not 16 %
        progress = Progress(12, stream=stream)
        for index in range(2):
            progress({"key": f"task/{index}", "error": None})
    assert log.read_text().splitlines()[0].startswith("marl-highway: 2/12 episodes (17 %)")


@pytest.mark.skipif(not hasattr(os, "openpty"), reason="needs a pseudo-terminal")
def test_progress_on_a_zero_width_terminal_draws_a_bar():
    from coupling.cli import PROGRESS_WIDTH, Progress

    leader, follower = os.openpty()  # a pseudo-terminal that reports 0 columns
    with os.fdopen(follower, "w") as stream:
        progress = Progress(4, stream=stream)
        assert progress.bar is not None and progress.bar.ncols == PROGRESS_WIDTH
        progress({"key": "task/0", "error": None})
        progress.close()
    chunks = []
    while select.select([leader], [], [], 0.2)[0]:  # a pty hands its output over in pieces
        try:
            chunk = os.read(leader, 4096)
        except OSError:  # the follower end is closed and everything was read
            break
        if not chunk:
            break
        chunks.append(chunk)
    os.close(leader)
    output = b"".join(chunks).decode()
    assert "1/4" in output


def test_ray_without_an_address_starts_its_own_instance_whatever_the_machine_says(
    tmp_path, monkeypatch
):
    """A stale ``RAY_ADDRESS`` (or a cluster file an earlier ``ray start`` left) must not be
    joined: without ``--address`` the sweep runs on a local instance of its own."""
    pytest.importorskip("ray")
    monkeypatch.setenv("RAY_ADDRESS", "127.0.0.1:1")  # nothing listens there
    argv = ["evaluate", "--backend", "ray", "--scenarios", "1", "--controllers", "keep-lane",
            "--cars", "2", "--max-time", "1", "--out", str(tmp_path / "ray")]  # fmt: skip
    assert main(argv) == 0
    assert len(read_rows(tmp_path / "ray")) == 1


def test_an_unreachable_ray_address_fails_at_once_naming_it_and_writes_nothing(tmp_path, capsys):
    out = tmp_path / "never"
    argv = ["evaluate", "--backend", "ray", "--address", "127.0.0.1:1", "--scenarios", "1",
            "--out", str(out)]  # fmt: skip
    assert main(argv) == 2
    assert "argument --address: address = '127.0.0.1:1' is not allowed" in capsys.readouterr().err
    assert not out.exists()
    assert main(["evaluate", "--address", "127.0.0.1:1", "--out", str(out)]) == 2  # local backend
    assert "is not allowed with --backend local" in capsys.readouterr().err


def test_an_interrupted_suite_says_what_it_kept_and_how_to_resume(tmp_path):
    out = tmp_path / "suite"
    suite = [sys.executable, "-m", "coupling.cli", "suite", "--families", "on-ramp",
             "--controllers", "keep-lane", "--sigmas", "0.1", "--scenarios", "40", "--out",
             str(out)]  # fmt: skip
    process = subprocess.Popen(suite, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 240
    while not read_rows(out) and time.monotonic() < deadline and process.poll() is None:
        time.sleep(0.2)
    process.send_signal(signal.SIGTERM)
    _, stderr = process.communicate(timeout=60)
    assert process.returncode == 143, stderr
    recorded = len(read_rows(out))
    assert f"interrupted by SIGTERM: {recorded} of 40 episodes recorded in {out}" in stderr
    assert "resume with: marl-highway suite --families on-ramp" in stderr
    assert "Traceback" not in stderr
