"""Cooperative IDM: collision-free traffic, leaders, and yielding by cooperativeness."""

from __future__ import annotations

import pickle
from dataclasses import replace

import numpy as np
import pytest

import marl_highway
from marl_highway.config import EnvConfig, ScenarioConfig
from marl_highway.geometry import Footprint, vehicle_extents
from marl_highway.scenario import sample_scenario
from marl_highway.world import OBS, observe, observe_all
from policies import CooperativeIDMPolicy, DriverParams, IDMConfig, world_controls
from policies.idm import truck_intention
from tests.helpers import idm_policies

LANE = 3.75


def two_vehicle_world(
    truck_y: float,
    car_x: float,
    cooperativeness: float,
    truck_x: float = 0.0,
    truck_heading: float = -0.05,
):
    """The truck (heading slightly right by default) and one car in lane 0 (y = 1.875),
    both at 8 m/s."""
    config = EnvConfig(scenario=ScenarioConfig(num_cars=1))
    world = sample_scenario(config, np.random.default_rng(0))
    state = np.array(
        [[truck_x, truck_y, 8.0, truck_heading, truck_heading], [car_x, 0.5 * LANE, 8.0, 0.0, 0.0]]
    )
    driver = world.driver.copy()
    driver[1] = DriverParams(9.0, 1.5, 2.0, 1.5, 2.0, cooperativeness).as_array()
    return replace(world, state=state, driver=driver)


def car_accel(world) -> float:
    return float(world_controls(world, np.array([1]))[0, 1])


def free_road_accel(world) -> float:
    alone = replace(world, alive=np.array([False, True]))
    return car_accel(alone)


def truck_y_at_edge_distance(edge_distance: float, heading: float = -0.03) -> float:
    """Joint ``y`` that puts the truck's lowest corner ``edge_distance`` m above the line
    between lanes 0 and 1, with the tractor and trailer at ``heading`` (towards lane 0)."""
    truck = marl_highway.TruckConfig()
    _, _, y_min, _ = vehicle_extents(
        Footprint(
            np.array(0.0),
            np.array(0.0),
            np.array(heading),
            np.array(heading),
            np.array(truck.l1),
            np.array(truck.l2),
            np.array(truck.width),
        )
    )
    return LANE + edge_distance - float(y_min)


def yields(edge_distance, cooperativeness, truck_x=0.0, heading=-0.03) -> bool:
    """Whether the car in lane 0, its front behind the truck's, brakes for the truck whose
    near edge is ``edge_distance`` m from the marker (negative: over it)."""
    world = two_vehicle_world(
        truck_y_at_edge_distance(edge_distance, heading), truck_x - 3.0, cooperativeness, truck_x,
        heading,
    )  # fmt: skip
    accel, free = car_accel(world), free_road_accel(world)
    assert accel <= free + 1e-12
    return accel < free - 1e-9


def test_intention_grows_monotonically_with_the_lean_over_the_band():
    config = IDMConfig()
    edges = np.linspace(2.0, -2.0, 401)
    values = truck_intention(edges, config)
    assert np.all(np.diff(values) >= 0)
    assert np.all(values[edges >= config.reaction_start] == 0.0)
    assert np.all(values[edges <= config.reaction_start - config.reaction_band] == 1.0)
    inside = (edges < config.reaction_start) & (
        edges > config.reaction_start - config.reaction_band
    )
    assert np.all((values[inside] > 0) & (values[inside] < 1))


@pytest.mark.parametrize("truck_x", [0.0, 6.0])
def test_a_fully_cooperative_car_yields_at_the_start_of_the_band(truck_x):
    start = IDMConfig().reaction_start
    assert yields(start - 0.02, 1.0, truck_x)
    assert not yields(start + 0.02, 1.0, truck_x)


@pytest.mark.parametrize("truck_x", [0.0, 6.0])
def test_a_selfish_car_never_yields_to_a_lean(truck_x):
    # from centred to more than a metre over the marker, the joint still in its own lane
    for edge in np.linspace(0.6, -1.2, 19):
        assert not yields(float(edge), 0.0, truck_x), edge


def test_a_car_yields_once_the_intention_exceeds_one_minus_its_cooperativeness():
    config = IDMConfig()
    for c in (0.3, 0.6, 0.9):
        threshold = config.reaction_start - config.reaction_band * (1.0 - c)  # iota = 1 - c
        assert yields(threshold - 0.03, c), c
        assert not yields(threshold + 0.03, c), c


def test_no_yielding_to_a_centred_truck_or_to_one_behind():
    # centred in its lane and heading straight, its edge is 0.6 m from the line
    centred = two_vehicle_world(1.5 * LANE, -3.0, cooperativeness=1.0, truck_heading=0.0)
    assert car_accel(centred) == pytest.approx(free_road_accel(centred))
    half_width = marl_highway.TruckConfig().width / 2
    car_ahead = two_vehicle_world(LANE + 0.2 + half_width, 8.0, cooperativeness=1.0)
    assert car_accel(car_ahead) == pytest.approx(free_road_accel(car_ahead))


def test_a_selfish_car_follows_the_truck_once_its_joint_is_in_the_lane():
    crossed = two_vehicle_world(LANE - 0.05, -3.0, 0.0, 0.0, -0.03)
    assert car_accel(crossed) < free_road_accel(crossed) - 0.5


def test_a_truck_entirely_ahead_and_over_the_marker_leads_and_the_gap_ends_at_its_rear():
    truck = marl_highway.TruckConfig()
    # the truck straddles the marker, its trailer's rear 10 m ahead of the car's front
    car_x = -truck.l2 - 10.0 - 2.4
    world = two_vehicle_world(LANE + 0.2, car_x, cooperativeness=0.0)
    follower = two_vehicle_world(0.5 * LANE, car_x, cooperativeness=0.0)  # truck in lane 0
    assert car_accel(world) == pytest.approx(car_accel(follower))
    assert car_accel(world) < free_road_accel(world) - 0.5


def test_policy_on_observations_equals_the_world_level_law():
    env = marl_highway.parallel_env(num_cars=12)
    env.reset(seed=3)
    world = env.world
    observations = observe_all(world)
    policy = CooperativeIDMPolicy(road=world.road)
    batched = policy.act_batch(observations[1:])
    direct = world_controls(world, np.arange(1, 13))
    np.testing.assert_allclose(batched, direct, rtol=1e-5, atol=1e-5)  # float32 observations
    single = policy.act(observe(world, 5))
    np.testing.assert_array_equal(single, batched[4])


@pytest.mark.parametrize("num_trucks", [1, 2])
def test_the_world_level_call_is_the_law_on_the_world_table_bit_for_bit(num_trucks):
    from marl_highway.world import observation_table
    from policies import cooperative_idm_controls

    env = marl_highway.parallel_env(num_cars=12, num_trucks=num_trucks)
    fixed = DriverParams(8.0, 1.2, 2.0, 1.5, 2.0, 0.5)
    for seed in range(5):
        env.reset(seed=seed)
        world = env.world
        slots = np.arange(world.num_vehicles)
        for policy, driver in (
            (CooperativeIDMPolicy(road=world.road), world.driver[slots]),
            (CooperativeIDMPolicy(road=world.road, cooperative=False), world.driver[slots]),
            (
                CooperativeIDMPolicy(road=world.road, driver=fixed),
                np.tile(fixed.as_array(), (slots.size, 1)),
            ),
        ):
            table = observation_table(world)[None]
            expected = cooperative_idm_controls(
                table, slots, driver, world.road, policy.config, policy.cooperative
            )
            np.testing.assert_array_equal(policy.act_world(world, slots), expected)


def test_driver_comes_from_the_own_observation_row():
    env = marl_highway.parallel_env(num_cars=3)
    obs, _ = env.reset(seed=0)
    row = obs["car_1"][0]
    np.testing.assert_allclose(row[OBS["desired_speed"] :], env.world.driver[2], rtol=1e-6)
    # other cars do not see car_1's driver
    assert np.all(obs["car_0"][1:, OBS["desired_speed"] :] == 0)
    # the truck does, by default
    assert np.any(obs["truck"][1:, OBS["cooperativeness"]] > 0)


def test_idm_policy_pickles():
    policy = CooperativeIDMPolicy(config=IDMConfig(reaction_band=2.0))
    assert pickle.loads(pickle.dumps(policy)) == policy


def test_two_hundred_scenarios_with_the_baseline_truck_have_no_collision():
    env = marl_highway.parallel_env(num_cars=10)
    policies = idm_policies(env)
    outcomes = []
    for seed in range(200):
        result = marl_highway.run_episode(env, policies, seed=seed)
        outcomes.append(result.outcome)
        assert result.alive.all(), f"seed {seed}: a vehicle collided or left the road"
    # the baseline never changes lane: it either runs out of time or passes the exit
    assert set(outcomes) <= {"timeout", "missed_exit"}


def test_bad_idm_config_names_the_field():
    with pytest.raises(ValueError, match="reaction_band"):
        IDMConfig(reaction_band=-1.0)


def assert_kernel_is_reference(scene, index, driver, road, cooperative):
    """The compiled law gives the numpy reference's controls to 1e-9 on these arguments."""
    from policies import cooperative_idm_controls

    arguments = (scene, index, driver, road, IDMConfig(), cooperative)
    np.testing.assert_allclose(
        cooperative_idm_controls(*arguments),
        cooperative_idm_controls(*arguments, reference=True),
        rtol=0,
        atol=1e-9,
    )


def test_the_compiled_law_equals_the_numpy_reference():
    from marl_highway.world import observation_table

    env = marl_highway.parallel_env(num_cars=12)
    rng = np.random.default_rng(0)
    for seed in range(20):
        env.reset(seed=seed)
        world = env.world
        state = world.state.copy()
        state[0, 1] -= rng.uniform(0.0, 2.5)  # the truck leans over the marker, or crosses
        state[0, 3] = state[0, 4] = rng.uniform(-0.1, 0.0)
        world = replace(world, state=state)
        slots = np.arange(1, world.num_vehicles)
        shared = observation_table(world)[None]
        own = observe_all(world)[1:].astype(np.float64)  # one scene per car
        for scene, index, driver in (
            (shared, slots, world.driver[slots]),
            (own, np.zeros(slots.size, dtype=np.int64), own[:, 0, OBS["desired_speed"] :]),
        ):
            for cooperative in (True, False):
                assert_kernel_is_reference(scene, index, driver, world.road, cooperative)


def test_the_sorted_leader_search_equals_the_reference_in_dense_and_tied_traffic():
    from marl_highway.world import observation_table

    env = marl_highway.parallel_env(num_cars=59, num_lanes=4, observation_neighbours=8)
    rng = np.random.default_rng(3)
    for seed in range(30):
        env.reset(seed=seed)
        world = env.world
        state = world.state.copy()
        state[:, 0] = rng.uniform(0.0, 150.0, world.num_vehicles)
        state[rng.integers(1, world.num_vehicles, 10), 0] = state[1, 0]  # equal gaps: ties
        state[:, 1] = rng.uniform(0.8, world.road.width - 0.8, world.num_vehicles)
        state[:, 3] = rng.normal(0.0, 0.05, world.num_vehicles)
        state[1:, 4] = state[1:, 3]
        alive = rng.random(world.num_vehicles) < 0.9
        alive[0] = True
        world = replace(world, state=state, alive=alive)
        slots = np.flatnonzero(world.alive)
        shared = observation_table(world)[None]
        own = observe_all(world, 8)[slots].astype(np.float64)  # K nearest, absent rows zero
        for scene, index, driver in (
            (shared, slots, world.driver[slots]),
            (own, np.zeros(slots.size, dtype=np.int64), own[:, 0, OBS["desired_speed"] :]),
        ):
            assert_kernel_is_reference(scene, index, driver, world.road, True)
