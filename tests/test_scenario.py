"""The forced-lane-change scenario: placement, density and feasibility."""

from __future__ import annotations

import numpy as np
import pytest

from marl_highway.config import EnvConfig, RoadConfig, ScenarioConfig
from marl_highway.drivers import DRIVER
from marl_highway.geometry import colliding_vehicles
from marl_highway.scenario import sample_scenario
from marl_highway.world import TRUCK


def scenario(seed: int, num_cars: int = 10, num_lanes: int = 3):
    config = EnvConfig(
        road=RoadConfig(num_lanes=num_lanes), scenario=ScenarioConfig(num_cars=num_cars)
    )
    return config, sample_scenario(config, np.random.default_rng(seed))


@pytest.mark.parametrize("num_lanes", [2, 3, 4, 6])
@pytest.mark.parametrize("num_cars", [0, 1, 10, 30])
def test_nothing_overlaps_or_leaves_the_road_at_the_start(num_lanes, num_cars):
    for seed in range(20):
        config, world = scenario(seed, num_cars, num_lanes)
        hit = colliding_vehicles(world.footprint(), world.alive)
        assert not hit.any(), seed
        _, _, y_min, y_max = world.extents()
        assert (y_min >= 0).all() and (y_max <= config.road.width).all()


def test_truck_starts_in_the_middle_lane_at_reference_speed():
    _config, world = scenario(0)
    np.testing.assert_allclose(world.state[TRUCK], [0.0, 1.5 * 3.75, 30 / 3.6, 0.0, 0.0])
    assert world.lanes()[TRUCK] == 1


def test_adjacent_lane_gaps_are_shorter_than_the_truck_and_a_yielder_exists():
    truck_length = EnvConfig().truck.length
    for seed in range(50):
        config, world = scenario(seed, num_cars=10)
        lanes = world.lanes()
        x_min, x_max, _, _ = world.extents()
        for lane in (0, 2):
            members = np.flatnonzero((lanes == lane) & (np.arange(world.num_vehicles) > 0))
            order = members[np.argsort(x_min[members])]
            gaps = x_min[order[1:]] - x_max[order[:-1]]
            assert (gaps < truck_length).all()
        # the truck overlaps a target-lane car at t = 0: it cannot change lanes at once
        target = np.flatnonzero((lanes == 0) & (np.arange(world.num_vehicles) > 0))
        assert target.size == 5
        overlaps = (x_max[target] > x_min[TRUCK]) & (x_min[target] < x_max[TRUCK])
        assert overlaps.any()
        # feasibility rule: a cooperative enough car within reach that is not the one beside
        middle = 0.5 * (x_min[TRUCK] + x_max[TRUCK])
        centres = world.state[target, 0]
        beside = target[np.argmin(np.abs(centres - middle))]
        within = target[(np.abs(centres - middle) <= config.scenario.reach) & (target != beside)]
        cooperativeness = world.driver[within, DRIVER["cooperativeness"]]
        assert (cooperativeness >= config.scenario.feasible_cooperativeness).any(), seed


def test_platoons_move_near_the_truck_speed():
    config, world = scenario(3, num_cars=10)
    v_ref = config.truck.reference_speed
    speeds = world.state[1:, 2]
    assert np.all(np.abs(speeds / v_ref - 1.0) <= 0.05 + 1e-12)


def test_same_seed_same_scenario_other_seed_other_scenario():
    _, a = scenario(7, num_cars=20)
    _, b = scenario(7, num_cars=20)
    _, c = scenario(8, num_cars=20)
    assert np.array_equal(a.state, b.state) and np.array_equal(a.driver, b.driver)
    assert not np.array_equal(a.state, c.state)


def test_driver_parameters_stay_in_their_documented_ranges():
    config, world = scenario(1, num_cars=400, num_lanes=6)
    drivers = world.driver[1:]
    v_ref = config.truck.reference_speed
    assert (drivers[:, 0] >= 0.95 * v_ref).all() and (drivers[:, 0] <= 1.1 * v_ref).all()
    assert (drivers[:, 1] >= 0.8).all() and (drivers[:, 1] <= 2.0).all()
    assert (drivers[:, 5] >= 0).all() and (drivers[:, 5] <= 1).all()
    assert drivers[:, 5].std() > 0.2
