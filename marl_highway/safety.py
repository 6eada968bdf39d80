"""Safety and comfort of the trucks over an episode, from its recorded arrays (pure functions,
vectorised over steps and vehicles). Each figure is defined in ``docs/metrics.md``:

* time to collision (s) and time headway (s) to the vehicles ahead in the truck's lane and in
  its target lane (the next lane towards the goal): ``gap / (v - v_ahead)`` while closing in,
  and ``gap / v``, with ``gap`` from the tractor's front to the other vehicle's rear;
* clearance (m): the shortest distance between the truck's footprint (tractor and trailer)
  and any other vehicle's, 0 when they touch; a near miss is a step under ``NEAR_MISS_M``;
* jerk (m/s^3) and steering rate (rad/s): the applied controls' change over a step;
* time beside a car that never yields (s): steps with a car of cooperativeness 0 in a lane
  next to the truck's, overlapping it along the road.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from marl_highway.config import EnvConfig
from marl_highway.drivers import DRIVER
from marl_highway.geometry import Footprint, vehicle_clearances

NEAR_MISS_M = 0.5
"""m: a step whose clearance is below this is a near miss (collisions included)."""

SAFETY_FIELDS = (
    "min_ttc_s",
    "min_thw_s",
    "min_clearance_m",
    "near_miss_steps",
    "max_abs_jerk",
    "max_abs_steer_rate",
    "time_beside_unyielding_s",
)
"""The per-truck episode figures ``episode_safety`` returns."""


def _per_step_footprint(states: np.ndarray, sizes: tuple[np.ndarray, ...]) -> Footprint:
    """One ``Footprint`` of ``(T + 1) V`` vehicles: every vehicle at every step."""
    steps = states.shape[0]
    front, rear, width = (np.tile(size, steps) for size in sizes)
    flat = states.reshape(-1, 5)
    return Footprint(flat[:, 0], flat[:, 1], flat[:, 3], flat[:, 4], front, rear, width)


def _headways(states, alive, truck, front_length, rear_length, config) -> tuple:
    """``(ttc (T + 1,), thw (T + 1,))`` s of ``truck`` to the vehicles ahead in its lane and
    target lane at every step (inf without one)."""
    road = config.road
    x, y, v = states[:, :, 0], states[:, :, 1], states[:, :, 2]
    front = x[:, truck] + front_length[truck] * np.cos(states[:, truck, 3])
    lanes = road.lane_of(y)
    own = lanes[:, truck]
    towards = np.sign(road.goal_lane - own)
    in_lanes = (lanes == own[:, None]) | (
        (lanes == (own + towards)[:, None]) & (towards != 0)[:, None]
    )
    others = np.ones(states.shape[1], dtype=bool)
    others[truck] = False
    gap = x - rear_length[None, :] - front[:, None]
    ahead = alive & others[None, :] & in_lanes & (gap > 0)
    closing = v[:, truck, None] - v
    ttc = np.where(ahead & (closing > 1e-6), gap / np.maximum(closing, 1e-6), np.inf)
    thw = np.where(ahead, gap / np.maximum(v[:, truck, None], 0.1), np.inf)
    return ttc.min(axis=1), thw.min(axis=1)


def _least(values: np.ndarray, kept: np.ndarray) -> float | None:
    """The smallest finite value where ``kept``, or None."""
    values = values[kept & np.isfinite(values)]
    return float(values.min()) if values.size else None


def episode_safety(
    states: np.ndarray,
    alive: np.ndarray,
    controls: np.ndarray,
    sizes: tuple[np.ndarray, np.ndarray, np.ndarray],
    driver: np.ndarray,
    config: EnvConfig,
) -> list[dict[str, Any]]:
    """Per truck, the figures of ``SAFETY_FIELDS`` over the steps it drove (module
    docstring): ``states (T + 1, V, 5)``, ``alive (T + 1, V)``, applied ``controls (T, V,
    2)``, ``sizes = (front_length, rear_length, width)`` each ``(V,)`` m, ``driver (V, 6)``.
    None where a figure had nothing to measure (no vehicle ahead)."""
    num_trucks, num = config.num_trucks, states.shape[1]
    front_length, rear_length, _ = sizes
    footprint = _per_step_footprint(states, sizes)
    lanes = config.road.lane_of(states[:, :, 1])
    unyielding = np.zeros(num, dtype=bool)
    unyielding[num_trucks:] = driver[num_trucks:, DRIVER["cooperativeness"]] == 0.0
    rates = np.diff(np.concatenate([np.zeros((1, num, 2)), controls]), axis=0) / config.dt
    results = []
    for truck in range(num_trucks):  # one to four trucks: the steps and vehicles are arrays
        driving = alive[:, truck]
        others = np.flatnonzero(np.arange(num) != truck)
        both = driving[:, None] & alive[:, others]
        t, j = np.nonzero(both)
        pairs = np.stack([t * num + truck, t * num + others[j]], axis=1)
        clearance = np.full(states.shape[0], np.inf)
        if pairs.size:
            np.minimum.at(clearance, t, vehicle_clearances(footprint, pairs))
        ttc, thw = _headways(states, alive, truck, front_length, rear_length, config)
        own_x = states[:, truck, 0]
        reach = (
            (states[:, :, 0] - rear_length < (own_x + front_length[truck])[:, None])
            & (states[:, :, 0] + front_length > (own_x - rear_length[truck])[:, None])
            & (np.abs(lanes - lanes[:, truck, None]) == 1)
        )
        beside = (reach & alive & unyielding[None, :]).any(axis=1) & driving
        acted = driving[:-1]  # the steps the truck started on the road

        results.append(
            {
                "min_ttc_s": _least(ttc, driving),
                "min_thw_s": _least(thw, driving),
                "min_clearance_m": _least(clearance, driving),
                "near_miss_steps": int(np.sum(driving & (clearance < NEAR_MISS_M))),
                "max_abs_jerk": float(np.abs(rates[acted, truck, 1]).max(initial=0.0)),
                "max_abs_steer_rate": float(np.abs(rates[acted, truck, 0]).max(initial=0.0)),
                "time_beside_unyielding_s": float(config.dt * np.sum(beside[1:])),
            }
        )
    return results
