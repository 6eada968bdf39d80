"""The generic evaluation harness on toy tasks: backends agree, resume, error rows, bad input."""

from __future__ import annotations

import json
from dataclasses import dataclass

import numpy as np
import pytest

from marl_highway.evaluation import ROWS_FILE, evaluate, read_rows


@dataclass(frozen=True)
class Draw:
    """A toy task: numbers drawn from its seed (what an episode does, in miniature)."""

    seed: int

    @property
    def key(self) -> str:
        return f"draw/{self.seed}"


def draw(task: Draw) -> dict:
    if task.seed == 13:
        raise RuntimeError("unlucky seed")
    values = np.random.default_rng(task.seed).normal(size=5)
    return {"seed": task.seed, "total": float(values.sum()), "values": values.tolist()}


def measured(rows):
    """Everything but the harness's wall time."""
    return [{k: v for k, v in row.items() if k != "wall_s"} for row in rows]


TASKS = [Draw(seed) for seed in range(8)]


def test_rows_come_back_in_task_order_with_key_and_error():
    rows = evaluate(TASKS[::-1], draw)
    assert [row["seed"] for row in rows] == list(range(7, -1, -1))
    assert all(row["key"] == f"draw/{row['seed']}" and row["error"] is None for row in rows)
    assert all(row["wall_s"] >= 0 for row in rows)


def test_two_workers_give_the_rows_of_one(tmp_path):
    alone = evaluate(TASKS, draw)
    together = evaluate(TASKS, draw, out_dir=tmp_path, workers=2)
    assert measured(together) == measured(alone)
    assert measured(read_rows(tmp_path)) == measured(alone)


def test_ray_gives_the_rows_of_one():
    pytest.importorskip("ray")
    assert measured(evaluate(TASKS, draw, workers=2, backend="ray")) == measured(
        evaluate(TASKS, draw)
    )


def test_resume_runs_only_what_is_missing(tmp_path):
    evaluate(TASKS[:5], draw, out_dir=tmp_path)
    ran = []
    rows = evaluate(TASKS, draw, out_dir=tmp_path, progress=ran.append)
    assert [row["seed"] for row in ran] == [5, 6, 7]
    assert measured(rows) == measured(evaluate(TASKS, draw))
    ran.clear()
    evaluate(TASKS, draw, out_dir=tmp_path, progress=ran.append)
    assert ran == []


def test_a_half_written_row_is_dropped_and_rerun(tmp_path, caplog):
    evaluate(TASKS[:3], draw, out_dir=tmp_path)
    path = tmp_path / ROWS_FILE
    lines = path.read_text().splitlines()
    path.write_text("\n".join([*lines[:2], lines[2][: len(lines[2]) // 2]]))
    ran = []
    rows = evaluate(TASKS[:3], draw, out_dir=tmp_path, progress=ran.append)
    assert [row["seed"] for row in ran] == [2]
    assert "not a complete row" in caplog.text
    assert measured(rows) == measured(evaluate(TASKS[:3], draw))
    assert all(json.loads(line) for line in path.read_text().splitlines())


def test_a_raising_task_becomes_an_error_row_and_the_rest_completes(tmp_path):
    tasks = [Draw(12), Draw(13), Draw(14)]
    rows = evaluate(tasks, draw, out_dir=tmp_path, workers=2)
    assert rows[1]["error"] == "RuntimeError: unlucky seed" and rows[1]["key"] == "draw/13"
    assert rows[0]["error"] is None and rows[2]["error"] is None


def test_bad_arguments_are_named():
    with pytest.raises(ValueError, match="backend = 'slurm'"):
        evaluate(TASKS[:1], draw, backend="slurm")
    with pytest.raises(ValueError, match="workers = 0"):
        evaluate(TASKS[:1], draw, workers=0)
    with pytest.raises(ValueError, match="draw/1"):
        evaluate([Draw(1), Draw(1)], draw)


def test_a_run_is_its_manifest(tmp_path):
    from marl_highway.evaluation import SettingsMismatch

    evaluate(TASKS[:2], draw, out_dir=tmp_path, manifest={"noise": {"scale": 1.0}})
    ran = []
    with pytest.raises(SettingsMismatch, match=r"noise.scale: 1.0 -> 2.0") as error:
        evaluate(
            TASKS, draw, out_dir=tmp_path, manifest={"noise": {"scale": 2.0}}, progress=ran.append
        )
    assert ran == [] and error.value.differences == ["noise.scale: 1.0 -> 2.0"]
    rows = evaluate(
        TASKS[:3], draw, out_dir=tmp_path, manifest={"noise": {"scale": 1.0}}, progress=ran.append
    )
    assert [row["seed"] for row in ran] == [2]
    assert len({row["manifest_hash"] for row in rows}) == 1
    with pytest.raises(SettingsMismatch, match="rows recorded under other settings"):
        evaluate(TASKS[:3], draw, out_dir=tmp_path)  # rows of a manifest, asked without one
    rows = evaluate(TASKS[:1], draw, out_dir=tmp_path, manifest={"x": 1}, overwrite=True)
    assert [row["key"] for row in read_rows(tmp_path)] == ["draw/0"]


def test_a_worker_that_dies_becomes_an_error_row(tmp_path):
    rows = evaluate([Draw(0), Draw(99), Draw(2)], die_on_99, out_dir=tmp_path, workers=2)
    assert rows[1]["error"].startswith("WorkerDied") and rows[1]["key"] == "draw/99"
    assert rows[0]["error"] is None and rows[2]["error"] is None


def die_on_99(task: Draw) -> dict:
    if task.seed == 99:
        import os

        os._exit(3)  # a crash inside native code looks like this to the parent
    return draw(task)
