"""The evaluation harness: backends agree row for row, resume, error rows, the Table I text."""

from __future__ import annotations

import csv
from pathlib import Path

import pytest

from coupling.experiment import TableIEnv, TableIPolicies, format_table, planner_metrics, summarize
from marl_highway.evaluation import (
    EPISODES_FILE,
    TIMING_FIELDS,
    EpisodeTask,
    evaluate,
    read_rows,
    sweep_tasks,
)

SMALL = sweep_tasks(["dc-mpc", "pp-dmpc"], [0.1, 1.0], range(3))
FAST_ENV = TableIEnv({"num_cars": 6, "max_time": 3.0})


def comparable(rows):
    return [{k: v for k, v in row.items() if k not in TIMING_FIELDS} for row in rows]


@pytest.fixture(scope="module")
def one_worker(tmp_path_factory):
    out = tmp_path_factory.mktemp("one")
    return out, evaluate(SMALL, FAST_ENV, TableIPolicies(), planner_metrics, out_dir=out)


def test_small_sweep_has_every_paired_episode(one_worker):
    _, rows = one_worker
    assert len(rows) == 12
    assert {(r["controller"], r["sigma"], r["seed"]) for r in rows} == {
        (t.controller, t.sigma, t.seed) for t in SMALL
    }
    assert all(r["outcome"] in {"success", "timeout", "collision", "missed_exit"} for r in rows)
    pp = [r for r in rows if r["controller"] == "pp-dmpc"]
    assert all(r["mean_iterations"] >= 1 for r in pp)
    assert all(r["mean_iterations"] is None for r in rows if r["controller"] == "dc-mpc")


def test_two_workers_give_identical_rows(one_worker, tmp_path):
    _, rows = one_worker
    parallel = evaluate(
        SMALL, FAST_ENV, TableIPolicies(), planner_metrics, out_dir=tmp_path, workers=2
    )
    assert comparable(parallel) == comparable(rows)
    # and the files themselves agree but for the timing columns
    assert comparable(read_rows(tmp_path)) == comparable(read_rows(one_worker[0]))


def test_ray_gives_identical_rows(one_worker, tmp_path):
    pytest.importorskip("ray")
    _, rows = one_worker
    on_ray = evaluate(
        SMALL, FAST_ENV, TableIPolicies(), planner_metrics, out_dir=tmp_path, workers=2,
        backend="ray",
    )  # fmt: skip
    assert comparable(on_ray) == comparable(rows)


def test_resume_runs_nothing_new_and_reruns_deleted_rows(one_worker, tmp_path):
    out, rows = one_worker
    copy = tmp_path / EPISODES_FILE
    copy.write_text((out / EPISODES_FILE).read_text())
    ran = []
    again = evaluate(
        SMALL, FAST_ENV, TableIPolicies(), planner_metrics, out_dir=tmp_path, progress=ran.append
    )
    assert ran == [] and comparable(again) == comparable(rows)

    with copy.open(newline="") as handle:
        records = list(csv.reader(handle))
    header, body = records[0], records[1:]
    deleted = [body[1], body[7]]
    with copy.open("w", newline="") as handle:
        csv.writer(handle).writerows([header] + [r for r in body if r not in deleted])
    evaluate(
        SMALL, FAST_ENV, TableIPolicies(), planner_metrics, out_dir=tmp_path, progress=ran.append
    )
    seed, controller = header.index("seed"), header.index("controller")
    assert sorted((r["controller"], r["seed"]) for r in ran) == sorted(
        (d[controller], int(d[seed])) for d in deleted
    )
    assert comparable(read_rows(tmp_path)) == comparable(rows)


class ExplodingEnv:
    """Raises for seed 1, else the small env."""

    def __call__(self, task: EpisodeTask):
        if task.seed == 1:
            raise RuntimeError("scenario generator exploded")
        return FAST_ENV(task)


def test_a_raising_factory_gives_an_error_row_and_the_rest_completes(tmp_path):
    tasks = sweep_tasks(["dc-mpc"], [0.1], range(3))
    rows = evaluate(
        tasks, ExplodingEnv(), TableIPolicies(), planner_metrics, out_dir=tmp_path, workers=2
    )
    by_seed = {r["seed"]: r for r in rows}
    assert by_seed[1]["outcome"] == "error"
    assert "RuntimeError: scenario generator exploded" in by_seed[1]["error"]
    assert by_seed[0]["outcome"] != "error" and by_seed[2]["outcome"] != "error"
    assert summarize(rows)["errors"] == 1


def test_bad_backend_and_workers_are_named():
    with pytest.raises(ValueError, match="backend"):
        evaluate(SMALL[:1], FAST_ENV, TableIPolicies(), backend="slurm")
    with pytest.raises(ValueError, match="workers"):
        evaluate(SMALL[:1], FAST_ENV, TableIPolicies(), workers=0)


def hand_row(controller, sigma, seed, success, cost, time_s=20.0, iterations=None, conv=None):
    return {
        "controller": controller, "sigma": sigma, "seed": seed,
        "outcome": "success" if success else "collision", "success": success,
        "collision": not success, "completion_time_s": time_s if success else None,
        "time_s": time_s, "steps": 100, "total_cost": cost, "mean_iterations": iterations,
        "convergence_rate": conv, "solver_failures": 0, "step_compute_ms_median": 10.0,
        "step_compute_ms_p90": 12.0, "wall_s": 1.0, "planner_s": 0.5, "prediction_s": 0.3,
        "simulation_s": 0.2, "error": None,
    }  # fmt: skip


def test_table_one_formatter_on_hand_made_rows():
    rows = [
        hand_row("dc-mpc", 0.1, 0, True, 90.0, 22.0),
        hand_row("dc-mpc", 0.1, 1, True, 110.0, 22.2),
        hand_row("dc-mpc", 1.0, 0, True, 100.0, 21.0),
        hand_row("dc-mpc", 1.0, 1, False, 300.0),
        hand_row("pp-dmpc", 0.1, 0, True, 60.0, 21.0, 2.0, 1.0),
        hand_row("pp-dmpc", 0.1, 1, True, 72.0, 21.2, 3.0, 0.5),
        hand_row("pp-dmpc", 1.0, 0, True, 80.0, 21.5, 2.5, 0.25),
        hand_row("pp-dmpc", 1.0, 1, True, 80.0, 21.5, 2.5, 0.25),
    ]

    def runs(sigma, seed, iterations, converged):
        record = {"controller": "pp-dmpc", "sigma": sigma, "seed": seed}
        return {**record, "iterations": iterations, "converged": converged}

    details = [
        runs(0.1, 0, [2, 2], [True, True]),
        runs(0.1, 1, [3, 3], [True, False]),
        runs(1.0, 0, [2, 3], [False, True]),
        runs(1.0, 1, [2, 3], [False, False]),
    ]
    expected = (
        "Results per predictor noise sigma_a = 0.1/1 m/s^2; total cost relative to dc-mpc at "
        "sigma_a = 1.\n"
        "\n"
        "| Controller | Success (%) | Collision (%) | Time (s) | Total Cost (%) "
        "| Avg. Nr. of Iterations (p) | Convergence Rate (%) |\n"
        "|---|---|---|---|---|---|---|\n"
        "| DC-MPC | 100/50 | 0/50 | 22.1/21.0 | 50.0/100.0 | --- | --- |\n"
        "| PP-DMPC | 100/100 | 0/0 | 21.1/21.5 | 33.0/40.0 | 2.50/2.50 | 75.0/25.0 |\n"
    )
    assert format_table(summarize(rows, details)) == expected


def test_table_md_and_summary_from_the_command_line(tmp_path):
    from coupling.cli import main

    out = tmp_path / "sweep"
    argv = ["evaluate", "--scenarios", "1", "--sigmas", "0.5", "--controllers", "dc-mpc",
            "--cars", "4", "--max-time", "2", "--out", str(out)]  # fmt: skip
    assert main(argv) == 0
    assert (out / "table.md").read_text().startswith("Results per predictor noise")
    assert Path(out / "summary.json").exists()
    with pytest.raises(SystemExit) as exit_info:
        main([*argv, "--controllers", "warp-drive"])
    assert exit_info.value.code == 2


def test_unknown_controller_is_named(capsys):
    from coupling.cli import main

    with pytest.raises(SystemExit):
        main(["evaluate", "--controllers", "dc-mpc,warp-drive"])
    assert "warp-drive" in capsys.readouterr().err


def test_the_committed_table_one_run_is_reproduced_by_this_code():
    """One row of docs/results, rerun: if this fails, the code changed the episodes and the
    committed Table I run (README) is stale; rerun the command in docs/results/summary.json."""
    from marl_highway.evaluation import run_task

    results = Path(__file__).resolve().parent.parent / "docs" / "results"
    recorded = {(r["controller"], r["sigma"], r["seed"]): r for r in read_rows(results)}
    assert len(recorded) == 600
    task = EpisodeTask("pp-dmpc", 1.0, 37)
    row, _ = run_task(task, TableIEnv(), TableIPolicies(), planner_metrics)
    old = recorded[task.controller, task.sigma, task.seed]
    assert comparable([row]) == comparable([old])
