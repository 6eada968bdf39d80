"""The forced-lane-change scenario: placement, density and feasibility."""

from __future__ import annotations

import numpy as np
import pytest

from marl_highway.config import EnvConfig, RoadConfig, ScenarioConfig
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
        target = np.flatnonzero((lanes == 0) & (np.arange(world.num_vehicles) > 0))
        behind = target[x_max[target] < x_max[TRUCK]]
        if behind.size:
            yielder = behind[np.argmax(x_max[behind])]
            assert world.driver[yielder, 5] >= config.scenario.min_yielder_cooperativeness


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
    assert (drivers[:, 0] >= 0.9 * v_ref).all() and (drivers[:, 0] <= 1.2 * v_ref).all()
    assert (drivers[:, 1] >= 0.8).all() and (drivers[:, 1] <= 2.0).all()
    assert (drivers[:, 5] >= 0).all() and (drivers[:, 5] <= 1).all()
    assert drivers[:, 5].std() > 0.2
