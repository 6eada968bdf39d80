"""Sampling of the dense forced-lane-change scenario (paper Sec. VI-B) from one generator."""

from __future__ import annotations

import numpy as np

from marl_highway.config import EnvConfig
from marl_highway.drivers import DRIVER, DRIVER_FIELDS, sample_drivers
from marl_highway.world import TRUCK, World


def _platoon_centres(length: float, gaps: np.ndarray, anchor: float, middle: int) -> np.ndarray:
    """Centres of ``len(gaps) + 1`` cars in a row with bumper gaps ``gaps``, car ``middle``
    centred on ``anchor``; index 0 is the front car."""
    spacing = np.concatenate([[0.0], np.cumsum(length + gaps)])
    return anchor - (spacing - spacing[middle])


def sample_scenario(config: EnvConfig, rng: np.random.Generator) -> World:
    """Sample the initial ``World`` of one episode; every random number comes from ``rng``.

    The truck starts in ``config.truck_lane`` at ``x = 0`` with its reference speed and zero
    angles. Each car is put in a lane at random, the truck's own lane with probability
    ``scenario.own_lane_share`` and the others equally; cars in the truck's lane alternate
    ahead of and behind it with ``own_lane_gap`` gaps, cars in other lanes form a platoon
    centred near the truck with ``platoon_gap`` gaps (smaller than the truck, so it must make
    a car yield). Cars start centred in their lanes, heading straight, at
    ``initial_speed_factor`` times the reference speed. Nothing overlaps at t = 0.
    """
    road, truck, car, scen = config.road, config.truck, config.car, config.scenario
    num_cars = scen.num_cars
    num = 1 + num_cars
    v_ref = truck.reference_speed
    truck_lane = config.truck_lane

    lane_weights = np.full(road.num_lanes, (1.0 - scen.own_lane_share) / (road.num_lanes - 1))
    lane_weights[truck_lane] = scen.own_lane_share
    car_lanes = rng.choice(road.num_lanes, size=num_cars, p=lane_weights)
    drivers = sample_drivers(config.drivers, v_ref, num_cars, rng)
    speeds = v_ref * rng.uniform(*scen.initial_speed_factor, size=num_cars)

    centres = np.zeros(num_cars)
    truck_front, truck_rear = truck.l1, -truck.l2
    truck_middle = 0.5 * (truck_front + truck_rear)
    for lane in range(road.num_lanes):
        members = np.flatnonzero(car_lanes == lane)
        if members.size == 0:
            continue
        if lane == truck_lane:
            gaps = rng.uniform(*scen.own_lane_gap, size=members.size)
            ahead = members[0::2]
            behind = members[1::2]
            front_step = np.cumsum(gaps[: ahead.size] + car.length) - car.length
            centres[ahead] = truck_front + front_step + 0.5 * car.length
            back_step = np.cumsum(gaps[ahead.size :] + car.length) - car.length
            centres[behind] = truck_rear - back_step - 0.5 * car.length
        else:
            gaps = rng.uniform(*scen.platoon_gap, size=members.size - 1)
            anchor = truck_middle + rng.uniform(*scen.platoon_offset)
            centres[members] = _platoon_centres(car.length, gaps, anchor, members.size // 2)

    target_lane = truck_lane - 1
    if target_lane >= 0:
        # The car the truck would merge in front of: the nearest one in the target lane whose
        # front is behind the truck's front. Make sure that driver can be persuaded to yield.
        in_target = np.flatnonzero(car_lanes == target_lane)
        car_fronts = centres[in_target] + 0.5 * car.length
        candidates = in_target[car_fronts < truck_front]
        if candidates.size:
            yielder = candidates[np.argmax(centres[candidates])]
            low = scen.min_yielder_cooperativeness
            cooperativeness = DRIVER["cooperativeness"]
            if drivers[yielder, cooperativeness] < low:
                drivers[yielder, cooperativeness] = rng.uniform(low, 1.0)

    state = np.zeros((num, 5))
    state[TRUCK] = [0.0, road.lane_centre(truck_lane), v_ref, 0.0, 0.0]
    state[1:, 0] = centres
    state[1:, 1] = (car_lanes + 0.5) * road.lane_width
    state[1:, 2] = speeds
    driver_table = np.zeros((num, len(DRIVER_FIELDS)))
    driver_table[TRUCK, DRIVER["desired_speed"]] = v_ref
    driver_table[1:] = drivers

    def per_vehicle(truck_value: float, car_value: float) -> np.ndarray:
        values = np.full(num, car_value, dtype=np.float64)
        values[TRUCK] = truck_value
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
    )
