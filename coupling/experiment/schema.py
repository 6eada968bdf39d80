"""The row schemas of the experiments, each written once as a dataclass.

A schema's fields, in order, are the columns of its ``episodes.csv``; their annotations say
how a cell is written and read back (``write_csv`` / ``read_csv``), so the header, the
writer and the parser cannot drift apart. A row itself travels as a plain dict (the
harness stores JSON lines); ``blank`` gives one with every column of a schema.
"""

from __future__ import annotations

import csv
import dataclasses
import math
import typing
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any


@dataclass(frozen=True)
class TableIRow:
    """One episode of a Table I sweep (``docs/metrics.md`` defines every column; the
    ``first_loss_*`` columns follow ``coupling.dmpc.LOSS_COMPONENTS``). The lists
    ``iterations``, ``converged``, ``losses`` and ``loss_changes`` ride along in
    ``rows.jsonl`` only."""

    controller: str
    sigma: float | None
    seed: int
    outcome: str
    success: bool
    collision: bool
    completion_time_s: float | None
    time_s: float
    steps: int
    scenario_attempt: int | None
    scenario_rejected: int | None
    total_cost: float
    mean_iterations: float | None
    convergence_rate: float | None
    solver_failures: int | None
    prediction_failures: int | None
    objective_total: float | None
    objective_missing_steps: int | None
    first_loss_prediction_states: float | None
    first_loss_prediction_inputs: float | None
    first_loss_plan_states: float | None
    first_loss_plan_inputs: float | None
    first_loss_max: float | None
    noise_floor: float | None
    wall_s: float | None
    planner_s: float | None
    prediction_s: float | None
    simulation_s: float | None
    step_compute_ms_median: float | None
    step_compute_ms_p90: float | None
    error: str | None
    min_ttc_s: float | None = None
    min_thw_s: float | None = None
    min_clearance_m: float | None = None
    near_miss_steps: int | None = None
    max_abs_jerk: float | None = None
    max_abs_steer_rate: float | None = None
    time_beside_unyielding_s: float | None = None
    sqp_fallbacks: int | None = None


@dataclass(frozen=True)
class TruckRow:
    """One truck of an episode with several (its list ``trucks``); its safety columns,
    ``marl_highway.safety.SAFETY_FIELDS``, follow (``metrics.TRUCK_FIELDS``)."""

    agent: str
    outcome: str
    success: bool
    collision: bool
    hit_truck: bool
    hit_car: bool
    time_s: float
    total_cost: float
    min_truck_clearance_m: float | None
    mean_iterations: float | None
    solver_failures: int | None
    step_compute_ms_median: float | None
    step_compute_ms_p90: float | None
    exchange_fallbacks: int | None
    other_truck_policy_s: float | None


@dataclass(frozen=True)
class MultiEgoRow:
    """One episode of the multi-ego sweep: whole-episode columns from its trucks' results;
    the per-truck list ``trucks`` (``TruckRow``) rides along, and the CSV adds each truck's
    outcome and cost."""

    controller: str
    sigma: float | None
    exchange: str
    all_success: bool
    trucks_succeeded: int
    truck_truck_collision: bool
    truck_car_collision: bool
    min_truck_clearance_m: float | None
    mean_truck_cost: float
    seed: int
    outcome: str
    time_s: float
    steps: int


def columns(schema: type) -> tuple[str, ...]:
    """The schema's column names, in order."""
    return tuple(f.name for f in dataclasses.fields(schema))


def blank(schema: type) -> dict[str, Any]:
    """A row with every column of ``schema``, all None."""
    return dict.fromkeys(columns(schema))


def _base_type(annotation: Any) -> type:
    """``int`` of ``int | None``, and so on."""
    options = [a for a in typing.get_args(annotation) if a is not type(None)]
    return options[0] if options else annotation


def column_types(schema: type) -> dict[str, type]:
    """Each column's type, without None."""
    hints = typing.get_type_hints(schema)
    return {name: _base_type(hints[name]) for name in columns(schema)}


def write_cell(value: Any) -> str:
    """A cell as the CSV holds it: empty for None or NaN, ``true`` / ``false``, floats by
    ``repr`` (so that they read back bit for bit)."""
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return "" if math.isnan(value) else repr(value)
    return str(value)


def read_cell(kind: type, text: str) -> Any:
    """The typed value of a cell written by ``write_cell``."""
    if text == "":
        return None
    if kind is bool:
        return text == "true"
    if kind in (int, float):
        return kind(text)
    return text


def write_csv(
    rows: Iterable[dict],
    path: str | Path,
    schema: type,
    extra: Sequence[tuple[str, typing.Callable[[dict], Any]]] = (),
) -> Path:
    """One line per row with ``schema``'s columns, then the ``extra`` columns (name, cell
    of a row)."""
    path = Path(path)
    names = columns(schema)
    with path.open("w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow([*names, *(name for name, _ in extra)])
        for row in rows:
            cells = [write_cell(row.get(name)) for name in names]
            writer.writerow(cells + [write_cell(cell(row)) for _, cell in extra])
    return path


def read_csv(path: str | Path, schema: type) -> list[dict]:
    """The typed rows of a CSV written by ``write_csv`` (``schema``'s columns only)."""
    kinds = column_types(schema)
    with Path(path).open(newline="") as handle:
        return [
            {name: read_cell(kind, record.get(name, "") or "") for name, kind in kinds.items()}
            for record in csv.DictReader(handle)
        ]
