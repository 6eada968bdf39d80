"""Sampling of the dense forced-lane-change scenario (paper Sec. VI-B) from one generator."""

from __future__ import annotations

import numpy as np

from marl_highway.config import EnvConfig, ScenarioConfig
from marl_highway.drivers import DRIVER, DRIVER_FIELDS, sample_drivers
from marl_highway.validation import check_integer, require
from marl_highway.world import TRUCK, World

RESET_OPTIONS = ("scenario_attempt",)
"""The keys ``HighwayEnv.reset(options=...)`` reads."""


def scenario_attempt(options: dict | None) -> int:
    """``options["scenario_attempt"]`` (default 0), checked: which of the seed's samples to
    draw. Attempt 0 is the seed's own; a verifier that rejects a sample asks for the next
    (``coupling.experiment.feasibility``). Other keys are ignored, as PettingZoo expects of
    ``reset``."""
    options = {} if options is None else options
    require(
        isinstance(options, dict),
        "reset",
        "options",
        options,
        f"expected None or a dict (keys used: {', '.join(RESET_OPTIONS)})",
    )
    attempt = options.get("scenario_attempt", 0)
    check_integer("reset", "options['scenario_attempt']", attempt, 0)
    return attempt


def check_seed(seed: object) -> None:
    """``seed`` is None or an integer >= 0 (numpy's own message would not name it)."""
    ok = seed is None or (
        isinstance(seed, (int, np.integer)) and not isinstance(seed, bool) and seed >= 0
    )
    require(ok, "reset", "seed", seed, "expected None or an integer >= 0")


def scenario_generator(seed: int | None, attempt: int = 0) -> np.random.Generator:
    """The generator of one episode: ``default_rng(seed)`` for attempt 0 (the seed's own
    sample), ``default_rng([seed, attempt])`` for a resample; everything random in the
    episode comes from it. ``seed`` is checked first."""
    check_seed(seed)
    if attempt == 0 or seed is None:
        return np.random.default_rng(seed)
    return np.random.default_rng([seed, attempt])


def _platoon_centres(length: float, gaps: np.ndarray, anchor: float, middle: int) -> np.ndarray:
    """Centres of ``len(gaps) + 1`` cars in a row with bumper gaps ``gaps``, car ``middle``
    centred on ``anchor``; index 0 is the front car."""
    spacing = np.concatenate([[0.0], np.cumsum(length + gaps)])
    return anchor - (spacing - spacing[middle])


def truck_placement(config: EnvConfig) -> tuple[np.ndarray, np.ndarray]:
    """Initial lanes ``(K,)`` int and joint positions ``(K,)`` m of the ``K`` trucks; no
    randomness. The first truck is in ``config.truck_lane`` at ``x = 0``; truck ``k`` is
    ``k * truck_offset`` behind it, in lane ``truck_lane + k`` counted cyclically over the
    lanes from ``truck_lane`` to the leftmost. Two trucks on three lanes: the middle lane at
    0 m and the left lane 25 m behind; both must reach lane 0, through the same gaps."""
    lanes_for_trucks = config.road.num_lanes - config.truck_lane
    index = np.arange(config.num_trucks)
    lanes = config.truck_lane + index % lanes_for_trucks
    return lanes, 0.0 - config.scenario.truck_offset * index


def lane_counts(config: EnvConfig) -> np.ndarray:
    """Cars per lane ``(L,)`` int: ``target_lane_share`` of them in the target lane (the next
    lane towards the goal lane), ``own_lane_share`` in the truck's, the rest spread as
    evenly as possible over the other lanes (nearest first)."""
    road, scen = config.road, config.scenario
    truck_lane = config.truck_lane
    target = truck_lane + road.towards_goal(truck_lane)
    counts = np.zeros(road.num_lanes, dtype=np.int64)
    counts[target] = round(scen.target_lane_share * scen.num_cars)
    counts[truck_lane] = min(
        round(scen.own_lane_share * scen.num_cars), scen.num_cars - counts[target]
    )
    rest = scen.num_cars - counts[target] - counts[truck_lane]
    others = [lane for lane in range(road.num_lanes) if lane not in (target, truck_lane)]
    others.sort(key=lambda lane: (abs(lane - truck_lane), lane))
    if not others:  # two lanes: the rest joins the target platoon
        counts[target] += rest
        return counts
    for index in range(rest):
        counts[others[index % len(others)]] += 1
    return counts


def lanes_to_cross(config: EnvConfig) -> list[int]:
    """The lanes the truck must merge into, in order, from its start to the goal lane."""
    road, lane = config.road, config.truck_lane
    step = road.towards_goal(lane)
    return list(range(lane + step, road.goal_lane + step, step))


def platoon_gaps(
    scenario: ScenarioConfig, speeds: np.ndarray, rng: np.random.Generator
) -> np.ndarray:
    """Bumper gaps in m ahead of the cars of a platoon with ``speeds (P,)`` m/s (all but its
    front car): ``platoon_gap`` directly, or ``platoon_headway`` in s times each speed."""
    if scenario.platoon_headway is None:
        return rng.uniform(*scenario.platoon_gap, size=speeds.size)
    return speeds * rng.uniform(*scenario.platoon_headway, size=speeds.size)


def make_a_car_cooperative(
    drivers: np.ndarray,
    centres: np.ndarray,
    in_lane: np.ndarray,
    truck_middle: float,
    scenario: ScenarioConfig,
    rng: np.random.Generator,
) -> None:
    """The feasibility rule for one lane (``sample_scenario``): among the cars ``in_lane``
    within ``reach`` of the truck's middle, less the one nearest it, one at least has
    ``c >= feasible_cooperativeness``; if none has, one drawn at random gets
    ``c ~ U(feasible_cooperativeness, 1)``. ``drivers (M, 6)`` is changed in place."""
    members = np.flatnonzero(in_lane)
    distance = np.abs(centres[members] - truck_middle)
    within = members[distance <= scenario.reach]
    if within.size <= 1:
        return
    beside = members[np.argmin(distance)]
    candidates = within[within != beside]
    cooperativeness = DRIVER["cooperativeness"]
    if not np.any(drivers[candidates, cooperativeness] >= scenario.feasible_cooperativeness):
        chosen = candidates[rng.integers(candidates.size)]
        drivers[chosen, cooperativeness] = rng.uniform(scenario.feasible_cooperativeness, 1.0)


def sample_scenario(config: EnvConfig, rng: np.random.Generator) -> World:
    """Sample the initial ``World`` of one blocking episode; every random number comes from
    ``rng``.

    The truck starts in ``config.truck_lane`` at ``x = 0`` with its reference speed and zero
    angles (several trucks: ``truck_placement``). ``lane_counts`` says how many cars go in
    each lane. Cars in a lane with a truck alternate ahead of its first truck and behind its
    last with ``own_lane_gap`` gaps; cars in any other lane form a platoon around the first
    truck with ``platoon_gap`` bumper gaps (shorter than the truck, so that it cannot change
    lanes at t = 0), its middle car ``platoon_offset`` from that truck's middle. Cars start
    centred in their lanes, heading straight, at ``initial_speed_factor`` times the reference
    speed; drivers are drawn from ``config.drivers`` (cooperativeness ``c ~ U(0, 1)`` by
    default). Nothing overlaps at t = 0.

    Feasibility rule: among the target-lane cars within ``reach`` of the truck's middle,
    leaving out the one nearest the truck's middle (the car beside it), at least one has
    ``c >= feasible_cooperativeness``; when none has, one of them, drawn at random, gets
    ``c ~ U(feasible_cooperativeness, 1)``. So a lane change is possible if the truck lines
    up with that car and gauges it, but it is not by construction the car beside the truck.
    """
    # Long by design: the order of the generator's draws is the seed contract (same seed,
    # same scenario, bit for bit); kept as one sequence so that the order stays in view.
    road, truck, car, scen = config.road, config.truck, config.car, config.scenario
    num_cars = scen.num_cars
    num_trucks = config.num_trucks
    num = num_trucks + num_cars
    v_ref = truck.reference_speed
    truck_lanes, truck_x = truck_placement(config)

    counts = lane_counts(config)
    car_lanes = np.repeat(np.arange(road.num_lanes), counts)
    drivers = sample_drivers(config.drivers, v_ref, num_cars, rng)
    speeds = v_ref * rng.uniform(*scen.initial_speed_factor, size=num_cars)

    centres = np.zeros(num_cars)
    truck_front, truck_rear = truck.l1, -truck.l2
    truck_middle = 0.5 * (truck_front + truck_rear)
    for lane in range(road.num_lanes):
        members = np.flatnonzero(car_lanes == lane)
        if members.size == 0:
            continue
        if lane in truck_lanes:
            in_lane = truck_x[truck_lanes == lane]
            gaps = rng.uniform(*scen.own_lane_gap, size=members.size)
            ahead = members[0::2]
            behind = members[1::2]
            front_step = np.cumsum(gaps[: ahead.size] + car.length) - car.length
            centres[ahead] = in_lane.max() + truck_front + front_step + 0.5 * car.length
            back_step = np.cumsum(gaps[ahead.size :] + car.length) - car.length
            centres[behind] = in_lane.min() + truck_rear - back_step - 0.5 * car.length
        else:
            gaps = platoon_gaps(scen, speeds[members[1:]], rng)
            anchor = truck_middle + rng.uniform(*scen.platoon_offset)
            centres[members] = _platoon_centres(car.length, gaps, anchor, members.size // 2)

    for lane in lanes_to_cross(config):
        make_a_car_cooperative(drivers, centres, car_lanes == lane, truck_middle, scen, rng)

    state = np.zeros((num, 5))
    trucks = slice(TRUCK, num_trucks)
    state[trucks, 0] = truck_x
    state[trucks, 1] = road.lane_centre(truck_lanes)
    state[trucks, 2] = v_ref
    state[num_trucks:, 0] = centres
    state[num_trucks:, 1] = (car_lanes + 0.5) * road.lane_width
    state[num_trucks:, 2] = speeds
    driver_table = np.zeros((num, len(DRIVER_FIELDS)))
    driver_table[trucks, DRIVER["desired_speed"]] = v_ref
    driver_table[num_trucks:] = drivers

    def per_vehicle(truck_value: float, car_value: float) -> np.ndarray:
        values = np.full(num, car_value, dtype=np.float64)
        values[trucks] = truck_value
        return values

    return World(
        road=road,
        state=state,
        front_length=per_vehicle(truck.l1, 0.5 * car.length),
        rear_length=per_vehicle(truck.l2, 0.5 * car.length),
        width=per_vehicle(truck.width, car.width),
        wheelbase=per_vehicle(truck.l1, car.wheelbase),
        max_steer=per_vehicle(truck.max_steer, car.max_steer),
        max_accel=per_vehicle(truck.max_accel, car.max_accel),
        driver=driver_table,
        alive=np.ones(num, dtype=bool),
        collided=np.zeros(num, dtype=bool),
        off_road=np.zeros(num, dtype=bool),
        controls=np.zeros((num, 2)),
        num_trucks=num_trucks,
    )
