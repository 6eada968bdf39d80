"""The multi-ego table: several PP-DMPC trucks on one road, per way of predicting the others.

The aggregates (``docs/metrics.md``, "Several trucks"), per controller, sigma and exchange
(``coupling.TRUCK_PREDICTIONS``), over the episodes that did not raise:

* all trucks succeed (%): episodes in which every truck reached the exit lane;
* trucks succeeded (%): the share of all trucks that did;
* truck-truck / truck-car collisions (%): episodes in which a truck hit another truck / a car;
* closest truck approach (m), median over the episodes, and near misses (%): episodes whose
  closest approach between two trucks (the shortest distance between their footprints) was
  under ``NEAR_MISS_M``, collisions included;
* mean cost per truck: the trucks' total cost (paper eq. 13 summed over the steps each truck
  drove) averaged over trucks and episodes, and the same over the *paired* seeds on which
  every truck succeeded under every exchange (so the comparison is not skewed by which
  episodes failed);
* step compute per truck, median and p90 (ms): per truck of the medians / p90s of its
  control-step wall times, averaged;
* exchange fallbacks per truck and episode: ``broadcast`` reads that found no plan;
* solver failures: IPOPT solves of all trucks that failed and fell back to the shifted plan.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from coupling.experiment.episodes import SweepTask
from coupling.experiment.schema import MultiEgoRow, blank, columns, write_csv
from coupling.experiment.statistics import mean, median
from coupling.experiment.summary import CONTROLLER_NAMES

MULTI_EGO_COLUMNS = columns(MultiEgoRow)
"""The columns of a multi-ego ``episodes.csv``."""

NEAR_MISS_M = 0.5
"""m; two trucks closer than this count as a near miss (two trucks centred in adjacent
3.75 m lanes are 1.21 m apart)."""


def multi_ego_rows(tasks: Sequence[SweepTask], rows: Sequence[dict]) -> list[dict]:
    """The harness's rows of ``tasks`` (same order), named by their task; error rows get
    ``outcome = "error"``."""
    complete = []
    for task, row in zip(tasks, rows, strict=True):
        full: dict[str, Any] = blank(MultiEgoRow)
        full.update(row)
        full.update(
            controller=task.controller, sigma=task.sigma, seed=task.seed, exchange=task.exchange
        )
        if row.get("error") is not None:
            full["outcome"] = "error"
        complete.append(full)
    return complete


def group_aggregates(group: Sequence[dict], paired: set) -> dict[str, Any]:
    """The module docstring's aggregates of one controller, sigma and exchange; ``paired``
    are the seeds on which every truck succeeded under every exchange."""
    trucks = [t for r in group for t in r["trucks"]]
    clearances = [
        r["min_truck_clearance_m"] for r in group if r.get("min_truck_clearance_m") is not None
    ]
    return {
        "episodes": len(group),
        "trucks_per_episode": len(group[0]["trucks"]),
        "all_success_pct": 100.0 * float(np.mean([r["all_success"] for r in group])),
        "truck_success_pct": 100.0 * float(np.mean([t["success"] for t in trucks])),
        "truck_truck_collision_pct": 100.0
        * float(np.mean([r["truck_truck_collision"] for r in group])),
        "truck_car_collision_pct": 100.0
        * float(np.mean([r["truck_car_collision"] for r in group])),
        "median_min_truck_clearance_m": median(clearances),
        "near_miss_pct": (
            100.0 * float(np.mean([c < NEAR_MISS_M for c in clearances])) if clearances else None
        ),
        "mean_truck_cost": mean([t["total_cost"] for t in trucks]),
        "paired_seeds": len(paired),
        "paired_mean_truck_cost": mean(
            [t["total_cost"] for r in group if r["seed"] in paired for t in r["trucks"]]
        ),
        "step_compute_ms_median": mean(
            [t["step_compute_ms_median"] for t in trucks if t["step_compute_ms_median"]]
        ),
        "step_compute_ms_p90": mean(
            [t["step_compute_ms_p90"] for t in trucks if t["step_compute_ms_p90"]]
        ),
        "mean_iterations": mean(
            [t["mean_iterations"] for t in trucks if t["mean_iterations"] is not None]
        ),
        "exchange_fallbacks_per_truck": mean([t["exchange_fallbacks"] or 0 for t in trucks]),
        "solver_failures": int(sum(t["solver_failures"] or 0 for t in trucks)),
    }


def summarize_multi_ego(rows: Sequence[dict]) -> dict[str, Any]:
    """The aggregates of the module docstring, keyed ``controller/sigma/exchange``."""
    valid = [r for r in rows if r["outcome"] != "error"]
    errors = [{"key": r.get("key"), "error": r.get("error")} for r in rows if r not in valid]
    groups: dict[tuple, list[dict]] = {}
    for row in valid:
        groups.setdefault((row["controller"], row["sigma"], row["exchange"]), []).append(row)
    exchanges_of: dict[tuple, set] = {}
    for controller, sigma, exchange in groups:
        exchanges_of.setdefault((controller, sigma), set()).add(exchange)
    results = {}
    for (controller, sigma, exchange), group in groups.items():
        # seeds on which every truck succeeded under every exchange of this controller/sigma
        paired: set | None = None
        for other in exchanges_of[controller, sigma]:
            seeds = {r["seed"] for r in groups[controller, sigma, other] if r["all_success"]}
            paired = seeds if paired is None else paired & seeds
        key = f"{controller}/{'-' if sigma is None else repr(float(sigma))}/{exchange}"
        results[key] = {
            "controller": controller,
            "sigma": sigma,
            "exchange": exchange,
            **group_aggregates(group, paired or set()),
        }
    return {
        "experiment": "multi-ego",
        "errors": len(errors),
        "error_rows": errors,
        "results": dict(sorted(results.items())),
    }


MULTI_EGO_TABLE = (
    ("All trucks succeed (%)", "all_success_pct", 0),
    ("Trucks succeeded (%)", "truck_success_pct", 0),
    ("Truck-truck collisions (%)", "truck_truck_collision_pct", 0),
    ("Truck-car collisions (%)", "truck_car_collision_pct", 0),
    ("Closest truck approach, median (m)", "median_min_truck_clearance_m", 2),
    (f"Near misses < {NEAR_MISS_M:g} m (%)", "near_miss_pct", 0),
    ("Mean cost per truck", "mean_truck_cost", 0),
    ("Mean cost per truck, paired seeds", "paired_mean_truck_cost", 0),
    ("Step compute per truck, median / p90 (ms)", None, 0),
    ("Avg. Nr. of Iterations (p)", "mean_iterations", 2),
    ("Exchange fallbacks per truck", "exchange_fallbacks_per_truck", 2),
    ("Solver failures", "solver_failures", 0),
)


def format_multi_ego_table(summary: dict[str, Any]) -> str:
    """The multi-ego table as Markdown, one row per controller, sigma and exchange."""
    header = "| Controller | sigma_a | Other trucks | " + " | ".join(
        title for title, _, _ in MULTI_EGO_TABLE
    )
    lines = [header + " |", "|" + "---|" * (len(MULTI_EGO_TABLE) + 3)]
    paired = set()
    for result in summary["results"].values():
        cells = []
        for _, key, digits in MULTI_EGO_TABLE:
            if key is None:
                median, p90 = result["step_compute_ms_median"], result["step_compute_ms_p90"]
                cells.append("---" if median is None else f"{median:.0f} / {p90:.0f}")
                continue
            value = result[key]
            cells.append("---" if value is None else f"{value:.{digits}f}")
        sigma = "-" if result["sigma"] is None else f"{result['sigma']:g}"
        name = CONTROLLER_NAMES.get(result["controller"], result["controller"])
        lines.append(f"| {name} | {sigma} | {result['exchange']} | " + " | ".join(cells) + " |")
        paired.add(result["paired_seeds"])
    episodes = sorted({r["episodes"] for r in summary["results"].values()})
    lines += [
        "",
        f"{'/'.join(map(str, episodes))} episode(s) per row; paired seeds (every truck "
        f"succeeded under every exchange): {'/'.join(map(str, sorted(paired)))}.",
    ]
    if summary.get("errors"):
        lines += ["", f"{summary['errors']} episode(s) raised and are left out of the table:"]
        lines += [f"- {r['key']}: {r['error']}" for r in summary.get("error_rows", [])]
    return "\n".join(lines) + "\n"


def write_multi_ego_csv(rows: Sequence[dict], path: str | Path) -> Path:
    """One line per episode with ``MULTI_EGO_COLUMNS`` and each truck's outcome and cost."""
    num_trucks = max((len(r.get("trucks") or ()) for r in rows), default=0)

    def truck_cell(k: int, name: str):
        return lambda row: ((row.get("trucks") or [])[k : k + 1] or [{}])[0].get(name)

    extra = [
        (f"truck_{k}_{label}", truck_cell(k, name))
        for k in range(num_trucks)
        for label, name in (("outcome", "outcome"), ("cost", "total_cost"))
    ]
    ordered = sorted(rows, key=lambda r: (r["controller"], r["exchange"], r["seed"]))
    return write_csv(ordered, path, MultiEgoRow, extra)
