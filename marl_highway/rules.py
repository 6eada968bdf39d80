"""The episode's rules as pure functions over ``World``: the truck's stage cost, success,
termination, truncation, rewards and the outcome. ``HighwayEnv.step`` calls them in order.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from marl_highway.config import EnvConfig
from marl_highway.costs import stage_cost
from marl_highway.drivers import DRIVER
from marl_highway.geometry import colliding_vehicles, vehicle_clearances
from marl_highway.world import World

OUTCOMES = ("success", "collision", "off_road", "missed_exit", "car_crash", "timeout")
"""How an episode can end, as ``outcome`` reports it."""


@dataclass(frozen=True, eq=False)
class StepJudgement:
    """What one step means for the episode, for its ``K`` trucks and everyone.

    Attributes:
        truck_costs: ``(K,)`` each truck's stage cost of the step (paper eq. 13); 0 for a
            truck that was no longer driving.
        crashed: ``(V,)`` bool, collided or left the road on this step.
        truck_success: ``(K,)`` bool, the truck completed the lane change on this step.
        truck_missed_exit: ``(K,)`` bool, its front passed the exit without success.
        truck_outcomes: ``(K,)`` the outcome (one of ``OUTCOMES``) of each truck that
            finished on this step, None for the others.
        truck_hit_truck: ``(K,)`` bool, the truck collided with another truck on this step.
        truck_hit_car: ``(K,)`` bool, the truck collided with a car on this step.
        truck_clearance: ``(K,)`` m from the truck to the nearest other truck after this
            step (``truck_clearances``), among the trucks that drove on it; ``inf`` for a
            truck that did not drive or had no other truck on the road, and always with one
            truck.
        over: the episode ends for every agent (every truck has finished, or any vehicle
            crashed with ``collision_ends_episode``).
        timeout: ``max_time`` reached without the episode being over.
        outcome: one of ``OUTCOMES`` when the episode ends on this step, else None:
            ``"success"`` when every truck succeeded, else the outcome of the first truck (in
            roster order) that did not.
    """

    truck_costs: np.ndarray
    crashed: np.ndarray
    truck_success: np.ndarray
    truck_missed_exit: np.ndarray
    truck_outcomes: tuple[str | None, ...]
    truck_hit_truck: np.ndarray
    truck_hit_car: np.ndarray
    truck_clearance: np.ndarray
    over: bool
    timeout: bool
    outcome: str | None

    @property
    def cost(self) -> float:
        """The trucks' summed stage cost of the step (one truck: its cost)."""
        return float(self.truck_costs.sum())

    @property
    def success(self) -> bool:
        """Some truck completed the lane change on this step."""
        return bool(self.truck_success.any())


def truck_stage_costs(world: World, previous_controls: np.ndarray, config: EnvConfig) -> np.ndarray:
    """Each truck's stage cost ``(K,)`` for reaching ``world`` with ``world.controls`` after
    ``previous_controls (V, 2)``: towards the right lane's centre and ``v_ref``."""
    trucks = slice(0, world.num_trucks)
    state, control, previous = (
        world.state[trucks],
        world.controls[trucks],
        previous_controls[trucks],
    )
    return stage_cost(
        state[:, 1],
        state[:, 2],
        state[:, 3],
        state[:, 4],
        control[:, 0],
        control[:, 1],
        previous[:, 0],
        previous[:, 1],
        config.road.goal_centre,
        config.truck.reference_speed,
        config.cost,
    )


def truck_fronts(world: World) -> np.ndarray:
    """Longitudinal positions ``(K,)`` in m of the tractors' front axle points
    (``p_x + l_1 cos theta_1``)."""
    trucks = slice(0, world.num_trucks)
    state = world.state[trucks]
    return state[:, 0] + world.front_length[trucks] * np.cos(state[:, 3])


def collision_partners(
    world: World, active: np.ndarray, collided: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """``(hit_truck, hit_car)``, ``(K,)`` bool each: which trucks among the ``collided`` ones
    touch another truck, which a car, at ``world.state`` among the ``active`` vehicles (those
    alive before the step). Runs the exact contact test again, only when a truck collided."""
    num_trucks = world.num_trucks
    hit_truck = np.zeros(num_trucks, dtype=bool)
    hit_car = np.zeros(num_trucks, dtype=bool)
    if not collided[:num_trucks].any():
        return hit_truck, hit_car
    footprint = world.footprint()
    is_truck = world.is_truck
    if num_trucks > 1:
        hit_truck = colliding_vehicles(footprint, active & is_truck)[:num_trucks]
    for truck in np.flatnonzero(collided[:num_trucks]):
        with_cars = active & (~is_truck | (np.arange(world.num_vehicles) == truck))
        hit_car[truck] = colliding_vehicles(footprint, with_cars)[truck]
    return hit_truck & collided[:num_trucks], hit_car


def truck_clearances(world: World, on_road: np.ndarray) -> np.ndarray:
    """``(K,)`` m from each truck to the nearest other truck among those ``on_road (K,)``
    bool: the shortest distance between their footprints (tractor and trailer) at the
    world's state, 0 when they touch (``geometry.vehicle_clearances``); ``inf`` for a truck
    not ``on_road`` or alone on it. The trucks' closest approach, a near-miss measure where
    collisions are rare."""
    clearance = np.full(world.num_trucks, np.inf)
    trucks = np.flatnonzero(on_road)
    if trucks.size < 2:
        return clearance
    first, second = np.triu_indices(trucks.size, 1)
    pairs = np.stack([trucks[first], trucks[second]], axis=1)
    distances = vehicle_clearances(world.footprint(), pairs)
    np.minimum.at(clearance, pairs[:, 0], distances)
    np.minimum.at(clearance, pairs[:, 1], distances)
    return clearance


def truck_outcome(
    success: bool,
    missed_exit: bool,
    collided: bool,
    off_road: bool,
    car_crash: bool,
    timed_out: bool,
) -> str | None:
    """A driving truck's outcome on this step, the first that holds in this order (None: it
    drives on)."""
    named = (
        ("success", success),
        ("collision", collided),
        ("off_road", off_road),
        ("missed_exit", missed_exit),
        ("car_crash", car_crash),
        ("timeout", timed_out),
    )
    return next((name for name, holds in named if holds), None)


def episode_outcome_of(outcomes: Sequence[str | None], earlier: Sequence[str | None]) -> str:
    """The episode's outcome once it is over: ``"success"`` when every truck succeeded (now
    or on an earlier step), else the first failing truck's outcome."""
    final = [
        now if now is not None else before for now, before in zip(outcomes, earlier, strict=True)
    ]
    failed = [outcome for outcome in final if outcome != "success"]
    return failed[0] if failed else "success"


def judge_step(
    world: World,
    previous: World,
    steps: int,
    config: EnvConfig,
    earlier_outcomes: Sequence[str | None] | None = None,
) -> StepJudgement:
    """Judge the step from ``previous`` to ``world`` (the ``steps``-th of the episode);
    ``earlier_outcomes (K,)`` holds the outcome of each truck that finished on an earlier
    step and None for those still driving (default: all driving).

    A truck finishes on success (its joint within ``success_tolerance`` of lane 0's centre
    before its front passes the exit), a collision, leaving the road, or missing the exit.
    """
    road = config.road
    num_trucks = world.num_trucks
    earlier = [None] * num_trucks if earlier_outcomes is None else list(earlier_outcomes)
    driving = np.array([outcome is None for outcome in earlier])
    crashed = world.collided | world.off_road
    truck_crashed = crashed[:num_trucks]
    fronts = truck_fronts(world)
    lateral = np.abs(world.state[:num_trucks, 1] - road.goal_centre)
    success = driving & ~truck_crashed & (lateral <= config.success_tolerance)
    success &= fronts <= road.exit_position
    missed_exit = driving & ~success & ~truck_crashed & (fronts > road.exit_position)
    finished = success | missed_exit | (driving & truck_crashed)
    car_crash = bool(config.collision_ends_episode and crashed.any())
    over = bool(np.all(finished | ~driving)) or car_crash
    timeout = steps >= config.max_steps and not over
    outcomes = [
        truck_outcome(
            bool(success[k]),
            bool(missed_exit[k]),
            bool(driving[k]) and bool(world.collided[k]),
            bool(driving[k]) and bool(world.off_road[k]),
            bool(driving[k]) and car_crash,
            bool(driving[k]) and timeout,
        )
        for k in range(num_trucks)
    ]
    episode_outcome = episode_outcome_of(outcomes, earlier) if over or timeout else None
    hit_truck, hit_car = collision_partners(world, previous.alive, world.collided)
    costs = np.where(driving, truck_stage_costs(world, previous.controls, config), 0.0)
    clearance = truck_clearances(world, driving & previous.alive[:num_trucks])
    return StepJudgement(
        truck_costs=costs,
        crashed=crashed,
        truck_success=success,
        truck_missed_exit=missed_exit,
        truck_outcomes=tuple(outcomes),
        truck_hit_truck=hit_truck & driving,
        truck_hit_car=hit_car & driving,
        truck_clearance=clearance,
        over=over,
        timeout=timeout,
        outcome=episode_outcome,
    )


def step_rewards(world: World, judgement: StepJudgement, config: EnvConfig) -> np.ndarray:
    """Every vehicle's reward ``(V,)`` for the step (see ``HighwayEnv``)."""
    crashed = judgement.crashed
    penalty = config.reward.collision_penalty
    v0 = np.maximum(world.driver[:, DRIVER["desired_speed"]], 1e-3)
    rewards = -(((world.state[:, 2] - v0) / v0) ** 2) - penalty * crashed
    trucks = slice(0, world.num_trucks)
    rewards[trucks] = (
        -judgement.truck_costs
        - penalty * crashed[trucks].astype(np.float64)
        + config.reward.success_bonus * judgement.truck_success.astype(np.float64)
    )
    return rewards


def step_terminations(judgement: StepJudgement) -> np.ndarray:
    """``(V,)`` bool: every vehicle when the episode is over, else the crashed ones and the
    trucks that finished."""
    terminated = judgement.crashed | judgement.over
    num_trucks = judgement.truck_success.shape[0]
    terminated[:num_trucks] |= judgement.truck_success | judgement.truck_missed_exit
    return terminated


def truck_record(
    agent: str,
    outcome: str,
    judgement: StepJudgement,
    truck: int,
    time_s: float,
    steps: int,
    total_cost: float,
    clearance: float,
) -> dict[str, Any]:
    """One truck's result on the step it finished (``HighwayEnv``'s ``trucks`` list):
    ``clearance`` is its closest approach to another truck in m (inf: none shared its road,
    reported as None)."""
    return {
        "agent": agent,
        "outcome": outcome,
        "success": outcome == "success",
        "collision": outcome == "collision",
        "off_road": outcome == "off_road",
        "missed_exit": outcome == "missed_exit",
        "hit_truck": bool(judgement.truck_hit_truck[truck]),
        "hit_car": bool(judgement.truck_hit_car[truck]),
        "time_s": float(time_s),
        "steps": int(steps),
        "total_cost": float(total_cost),
        "min_truck_clearance_m": float(clearance) if np.isfinite(clearance) else None,
    }


def agent_infos(
    world: World,
    agents: Sequence[str],
    slots: Mapping[str, int],
    trucks: Sequence[str],
    config: EnvConfig,
    judgement: StepJudgement | None,
) -> dict[str, dict]:
    """Each live agent's step info (``HighwayEnv``'s docstring): lane, collision, off road,
    time; a truck's also success, distance to the exit and stage cost."""
    lanes = world.lanes()
    infos: dict[str, dict] = {}
    for agent in agents:
        slot = slots[agent]
        infos[agent] = {
            "lane": int(lanes[slot]),
            "collision": bool(world.collided[slot]),
            "off_road": bool(world.off_road[slot]),
            "time_s": float(world.time),
        }
    for truck, agent in enumerate(trucks):
        if agent not in infos:
            continue
        infos[agent]["success"] = bool(judgement is not None and judgement.truck_success[truck])
        infos[agent]["distance_to_exit"] = float(config.road.exit_position - world.state[truck, 0])
        infos[agent]["stage_cost"] = (
            0.0 if judgement is None else float(judgement.truck_costs[truck])
        )
    return infos


def episode_summary(
    outcome: str, records: list[dict], time_s: float, steps: int, truck_costs: np.ndarray
) -> dict[str, Any]:
    """The episode's summary from its ``outcome`` and the trucks' ``records``
    (``truck_record``); with several trucks ``collision`` is any truck's and ``trucks``
    lists them."""
    summary: dict[str, Any] = {
        "outcome": outcome,
        "success": outcome == "success",
        "collision": outcome == "collision",
        "off_road": outcome == "off_road",
        "missed_exit": outcome == "missed_exit",
        "time_s": float(time_s),
        "steps": int(steps),
        "total_cost": float(np.sum(truck_costs)),
    }
    if len(truck_costs) > 1:
        summary["collision"] = any(record["collision"] for record in records)
        summary["trucks"] = records
    return summary
