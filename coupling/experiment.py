"""The paper's Table I experiment: factories, metrics, aggregation, the table and figures.

Metric definitions (also in ``docs/metrics.md``), per episode:

* ``success``: the episode ended with the truck's joint within ``success_tolerance`` (0.3 m)
  of the right lane's centre before its front passed the exit (``HighwayEnv``).
* ``collision``: the episode ended with the truck touching a car (exact footprints).
* ``completion_time_s``: simulated time at success (empty otherwise).
* ``total_cost``: the sum over the closed-loop trajectory of the truck's stage cost (eq. 13,
  ``marl_highway.stage_cost``) towards the right lane's centre and ``v_ref``, with the applied
  inputs and their changes; the same weights as the MPC.
* ``mean_iterations``: PP-DMPC planning steps per (control step, controller) run of
  Algorithm 1, averaged over the episode (``p + 1`` at the exit).
* ``convergence_rate``: share of those runs that ended because the loss fell below epsilon.
* ``solver_failures``: controller solves that failed (and fell back) in the episode.
* ``step_compute_ms_median/p90``: wall time of the truck's control step, ms.
* ``planner_s``, ``prediction_s``, ``simulation_s``: where the episode's wall time went: the
  IPOPT solves, the rest of the truck's control steps (predictions and bookkeeping), and
  everything else (env steps, the cars' policies).

Aggregates (``summarize``), per controller and sigma over non-error episodes: success and
collision rates in %, mean completion time over successful episodes, mean total cost
relative to DC-MPC's at the largest sigma in %, mean iterations and convergence rate over
all Algorithm 1 runs of all episodes.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

import marl_highway
from coupling.registry import make_policies
from marl_highway.evaluation import EpisodeTask


@dataclass(frozen=True)
class TableIEnv:
    """Env factory of the sweep (picklable): the forced lane change with ``num_cars`` cars."""

    options: dict[str, Any] = field(default_factory=lambda: {"num_cars": 10})

    def __call__(self, task: EpisodeTask) -> marl_highway.HighwayEnv:
        return marl_highway.parallel_env(**self.options)


@dataclass(frozen=True)
class TableIPolicies:
    """Policy factory of the sweep (picklable): IDM cars, the task's truck controller on the
    model predictor at the task's sigma, its noise seeded by the scenario seed."""

    predictor: str = "model"

    def __call__(self, env: marl_highway.HighwayEnv, task: EpisodeTask) -> dict:
        return make_policies(env.config, task.controller, self.predictor, task.sigma, task.seed)


def planner_metrics(result: marl_highway.EpisodeResult, policies: dict) -> dict:
    """The planner's per-episode metrics (see the module docstring); lists go to details."""
    truck_policy = policies.get(marl_highway.TRUCK_AGENT)
    diagnostics = [d for d in result.diagnostics if hasattr(d, "step_time")]
    if not diagnostics:
        return {}
    step_times = np.array([d.step_time for d in diagnostics])
    solve_times = np.array([d.solve_time for d in diagnostics])
    metrics: dict[str, Any] = {
        "solver_failures": int(getattr(truck_policy, "solver_failures", 0)),
        "step_compute_ms_median": float(1000 * np.median(step_times)),
        "step_compute_ms_p90": float(1000 * np.percentile(step_times, 90)),
        "planner_s": float(solve_times.sum()),
        "prediction_s": float(max(step_times.sum() - solve_times.sum(), 0.0)),
    }
    runs = [run for d in diagnostics for run in d.extra.values() if "termination" in run]
    if runs:
        metrics["mean_iterations"] = float(np.mean([run["iterations"] for run in runs]))
        metrics["convergence_rate"] = float(
            np.mean([run["termination"] == "converged" for run in runs])
        )
        metrics["iterations"] = [int(run["iterations"]) for run in runs]
        metrics["converged"] = [run["termination"] == "converged" for run in runs]
        metrics["losses"] = [float(v) for run in runs for v in run["losses"]]
        metrics["loss_changes"] = [
            float(b - a)
            for run in runs
            for a, b in zip(run["losses"][:-1], run["losses"][1:], strict=True)
        ]
    return metrics


def _mean(values: list[float]) -> float | None:
    return float(np.mean(values)) if values else None


def summarize(
    rows: Sequence[dict], details: Sequence[dict] = (), reference: str = "dc-mpc"
) -> dict:
    """Table I aggregates per controller and sigma (see the module docstring).

    ``details`` (records of ``details.jsonl``) make the iteration statistics exact over all
    Algorithm 1 runs; without them they average the per-episode means.
    """
    valid = [r for r in rows if r["outcome"] != "error"]
    sigmas = sorted({r["sigma"] for r in valid})
    controllers = sorted({r["controller"] for r in valid})
    runs: dict[tuple[str, float], dict[str, list]] = defaultdict(lambda: defaultdict(list))
    for record in details:
        group = runs[record["controller"], float(record["sigma"])]
        group["iterations"] += record.get("iterations", [])
        group["converged"] += record.get("converged", [])
    reference_cost = None
    if reference in controllers and sigmas:
        costs = [
            r["total_cost"]
            for r in valid
            if (r["controller"], r["sigma"]) == (reference, sigmas[-1])
        ]
        reference_cost = _mean(costs)
    summary: dict[str, Any] = {
        "sigmas": sigmas,
        "controllers": controllers,
        "reference": {"controller": reference, "sigma": sigmas[-1] if sigmas else None},
        "errors": sum(1 for r in rows if r["outcome"] == "error"),
        "results": {},
    }
    for controller in controllers:
        per_sigma = {}
        for sigma in sigmas:
            group = [r for r in valid if (r["controller"], r["sigma"]) == (controller, sigma)]
            if not group:
                continue
            cost = _mean([r["total_cost"] for r in group])
            iterations = runs[controller, sigma]["iterations"]
            converged = runs[controller, sigma]["converged"]
            episode_iterations = [
                r["mean_iterations"] for r in group if r["mean_iterations"] is not None
            ]
            episode_convergence = [
                r["convergence_rate"] for r in group if r["convergence_rate"] is not None
            ]
            per_sigma[repr(sigma)] = {
                "episodes": len(group),
                "success_pct": 100.0 * np.mean([r["success"] for r in group]),
                "collision_pct": 100.0 * np.mean([r["collision"] for r in group]),
                "time_s": _mean([r["completion_time_s"] for r in group if r["success"]]),
                "total_cost": cost,
                "total_cost_pct": (
                    100.0 * cost / reference_cost if reference_cost and cost is not None else None
                ),
                "mean_iterations": _mean(iterations) if iterations else _mean(episode_iterations),
                "convergence_pct": (
                    100.0 * float(np.mean(converged))
                    if converged
                    else (100.0 * _mean(episode_convergence) if episode_convergence else None)
                ),
                "step_compute_ms_median": _mean(
                    [
                        r["step_compute_ms_median"]
                        for r in group
                        if r["step_compute_ms_median"] is not None
                    ]
                ),
                "solver_failures": int(sum(r["solver_failures"] or 0 for r in group)),
            }
        summary["results"][controller] = per_sigma
    return summary


def _joined(values: list[Any], digits: int) -> str:
    if all(v is None for v in values):
        return "---"
    return "/".join("---" if v is None else f"{v:.{digits}f}" for v in values)


TABLE_COLUMNS = (
    ("Success (%)", "success_pct", 0),
    ("Collision (%)", "collision_pct", 0),
    ("Time (s)", "time_s", 1),
    ("Total Cost (%)", "total_cost_pct", 1),
    ("Avg. Nr. of Iterations (p)", "mean_iterations", 2),
    ("Convergence Rate (%)", "convergence_pct", 1),
)


def format_table(summary: dict, order: Sequence[str] = ("dc-mpc", "pp-dmpc")) -> str:
    """Table I as Markdown: one row per controller, each cell ``a/b/c`` over the sigmas."""
    sigmas = summary["sigmas"]
    controllers = [c for c in order if c in summary["results"]]
    controllers += [c for c in summary["controllers"] if c not in controllers]
    names = {"dc-mpc": "DC-MPC", "pp-dmpc": "PP-DMPC", "mpc": "MPC", "keep-lane": "Keep lane"}
    header = "| Controller | " + " | ".join(title for title, _, _ in TABLE_COLUMNS) + " |"
    lines = [
        f"Results per predictor noise sigma_a = {'/'.join(f'{s:g}' for s in sigmas)} m/s^2; "
        f"total cost relative to {summary['reference']['controller']} at sigma_a = "
        f"{summary['reference']['sigma']:g}.",
        "",
        header,
        "|" + "---|" * (len(TABLE_COLUMNS) + 1),
    ]
    for controller in controllers:
        cells = []
        for _, key, digits in TABLE_COLUMNS:
            values = [summary["results"][controller].get(repr(s), {}).get(key) for s in sigmas]
            cells.append(_joined(values, digits))
        lines.append(f"| {names.get(controller, controller)} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"
