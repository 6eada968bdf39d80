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

import csv
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from coupling.experiment.episodes import SweepTask
from coupling.experiment.metrics import MULTI_TRUCK_FIELDS
from coupling.experiment.summary import CONTROLLER_NAMES, csv_cell

MULTI_EGO_COLUMNS = (
    "controller",
    "sigma",
    *MULTI_TRUCK_FIELDS,
    "seed",
    "outcome",
    "time_s",
    "steps",
)
"""The columns of a multi-ego ``episodes.csv``."""

NEAR_MISS_M = 0.5
"""m; two trucks closer than this count as a near miss (two trucks centred in adjacent
3.75 m lanes are 1.21 m apart)."""


def multi_ego_rows(tasks: Sequence[SweepTask], rows: Sequence[dict]) -> list[dict]:
    """The harness's rows of ``tasks`` (same order), named by their task; error rows get
    ``outcome = "error"``."""
    complete = []
    for task, row in zip(tasks, rows, strict=True):
        full: dict[str, Any] = dict.fromkeys(MULTI_EGO_COLUMNS)
        full.update(row)
        full.update(
            controller=task.controller, sigma=task.sigma, seed=task.seed, exchange=task.exchange
        )
        if row.get("error") is not None:
            full["outcome"] = "error"
        complete.append(full)
    return complete


def _mean(values: Sequence[float]) -> float | None:
    return float(np.mean(values)) if len(values) else None


def _median(values: Sequence[float]) -> float | None:
    return float(np.median(values)) if len(values) else None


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
        paired = None
        for other in exchanges_of[controller, sigma]:
            seeds = {r["seed"] for r in groups[controller, sigma, other] if r["all_success"]}
            paired = seeds if paired is None else paired & seeds
        trucks = [t for r in group for t in r["trucks"]]
        clearances = [
            r["min_truck_clearance_m"] for r in group if r.get("min_truck_clearance_m") is not None
        ]
        key = f"{controller}/{'-' if sigma is None else repr(float(sigma))}/{exchange}"
        results[key] = {
            "controller": controller,
            "sigma": sigma,
            "exchange": exchange,
            "episodes": len(group),
            "trucks_per_episode": len(group[0]["trucks"]),
            "all_success_pct": 100.0 * float(np.mean([r["all_success"] for r in group])),
            "truck_success_pct": 100.0 * float(np.mean([t["success"] for t in trucks])),
            "truck_truck_collision_pct": 100.0
            * float(np.mean([r["truck_truck_collision"] for r in group])),
            "truck_car_collision_pct": 100.0
            * float(np.mean([r["truck_car_collision"] for r in group])),
            "median_min_truck_clearance_m": _median(clearances),
            "near_miss_pct": (
                100.0 * float(np.mean([c < NEAR_MISS_M for c in clearances]))
                if clearances
                else None
            ),
            "mean_truck_cost": _mean([t["total_cost"] for t in trucks]),
            "paired_seeds": len(paired or ()),
            "paired_mean_truck_cost": _mean(
                [t["total_cost"] for r in group if r["seed"] in (paired or ()) for t in r["trucks"]]
            ),
            "step_compute_ms_median": _mean(
                [t["step_compute_ms_median"] for t in trucks if t["step_compute_ms_median"]]
            ),
            "step_compute_ms_p90": _mean(
                [t["step_compute_ms_p90"] for t in trucks if t["step_compute_ms_p90"]]
            ),
            "mean_iterations": _mean(
                [t["mean_iterations"] for t in trucks if t["mean_iterations"] is not None]
            ),
            "exchange_fallbacks_per_truck": _mean([t["exchange_fallbacks"] or 0 for t in trucks]),
            "solver_failures": int(sum(t["solver_failures"] or 0 for t in trucks)),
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
    path = Path(path)
    num_trucks = max((len(r.get("trucks") or ()) for r in rows), default=0)
    truck_columns = [f"truck_{k}_{f}" for k in range(num_trucks) for f in ("outcome", "cost")]
    ordered = sorted(rows, key=lambda r: (r["controller"], r["exchange"], r["seed"]))
    with path.open("w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow([*MULTI_EGO_COLUMNS, *truck_columns])
        for row in ordered:
            trucks = row.get("trucks") or []
            per_truck = []
            for k in range(num_trucks):
                truck = trucks[k] if k < len(trucks) else {}
                per_truck += [csv_cell(truck.get("outcome")), csv_cell(truck.get("total_cost"))]
            writer.writerow([csv_cell(row.get(name)) for name in MULTI_EGO_COLUMNS] + per_truck)
    return path
