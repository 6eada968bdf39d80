"""The env's own behaviour: determinism, pickling, bad input, terminations, rewards, infos."""

from __future__ import annotations

import pickle
from dataclasses import replace

import numpy as np
import pytest

import marl_highway
from marl_highway.config import EnvConfig
from marl_highway.runner import act_all
from tests.helpers import idm_policies, place


def action_sequence(env, seed, steps):
    rng = np.random.default_rng(seed)
    return [
        {a: rng.uniform([-0.05, -3.0], [0.05, 2.0]) for a in env.possible_agents}
        for _ in range(steps)
    ]


def rollout(seed, actions, **config):
    env = marl_highway.parallel_env(**config)
    observations, infos = env.reset(seed=seed)
    record = [(observations, infos)]
    for step_actions in actions:
        if not env.agents:
            break
        output = env.step({a: step_actions[a] for a in env.agents})
        record.append(output)
    return record


def assert_same(a, b):
    if isinstance(a, dict):
        assert a.keys() == b.keys()
        for key in a:
            assert_same(a[key], b[key])
    elif isinstance(a, (tuple, list)):
        assert len(a) == len(b)
        for x, y in zip(a, b, strict=True):
            assert_same(x, y)
    elif isinstance(a, np.ndarray):
        assert a.dtype == b.dtype and np.array_equal(a, b)
    else:
        assert a == b


def test_same_seed_and_actions_give_exactly_the_same_episode():
    env = marl_highway.parallel_env()
    actions = action_sequence(env, 0, 100)
    first = rollout(5, actions)
    second = rollout(5, actions)
    assert len(first) > 10
    assert_same(first, second)
    other = rollout(6, actions)
    assert not np.array_equal(first[0][0]["truck"], other[0][0]["truck"])


def test_policy_driven_episodes_repeat_across_processes():
    import subprocess
    import sys

    code = (
        "import marl_highway, json, sys\n"
        "from tests.helpers import idm_policies, place\n"
        "env = marl_highway.parallel_env(num_cars=10)\n"
        "r = marl_highway.run_episode(env, idm_policies(env), seed=11)\n"
        "sys.stdout.write(r.states.tobytes().hex()[:20000] + str(r.total_cost))\n"
    )
    outputs = {
        subprocess.run(
            [sys.executable, "-c", code], capture_output=True, text=True, check=True
        ).stdout
        for _ in range(2)
    }
    env = marl_highway.parallel_env(num_cars=10)
    here = marl_highway.run_episode(env, idm_policies(env), seed=11)
    outputs.add(here.states.tobytes().hex()[:20000] + str(here.total_cost))
    assert len(outputs) == 1


def test_pickle_round_trip_mid_episode_continues_identically():
    env = marl_highway.parallel_env(num_cars=8)
    policies = idm_policies(env)
    observations, _ = env.reset(seed=2)
    for _ in range(20):
        observations, *_ = env.step(act_all(policies, observations))
    clone_env, clone_policies = pickle.loads(pickle.dumps((env, policies)))
    clone_observations = observations
    for _ in range(30):
        if not env.agents:
            break
        step = env.step(act_all(policies, observations))
        clone_step = clone_env.step(act_all(clone_policies, clone_observations))
        assert_same(step, clone_step)
        observations, clone_observations = step[0], clone_step[0]
    # and the RNG travelled with it: the next reset without a seed is the same scenario
    np.testing.assert_array_equal(env.reset()[0]["truck"], clone_env.reset()[0]["truck"])


@pytest.mark.parametrize(
    "action, message",
    [
        (np.array([np.nan, 0.0]), "finite"),
        (np.array([0.0, np.inf]), "finite"),
        (np.array([0.0, 0.0, 0.0]), "shape"),
        ("fast", "numbers"),
    ],
)
def test_bad_actions_raise_and_leave_the_env_usable(action, message):
    env = marl_highway.parallel_env(num_cars=3)
    env.reset(seed=0)
    before = env.world.state.copy()
    actions = {a: np.zeros(2) for a in env.agents}
    actions["car_1"] = action
    with pytest.raises(ValueError, match="car_1") as error:
        env.step(actions)
    assert any(word in str(error.value) for word in message.split("|"))
    np.testing.assert_array_equal(env.world.state, before)
    assert env.world.time == 0.0
    good = {a: np.zeros(2) for a in env.agents}
    _observations, _rewards, *_ = env.step(good)
    assert env.world.time == pytest.approx(0.2)


def test_unknown_agent_raises():
    env = marl_highway.parallel_env(num_cars=2)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="'bus'"):
        env.step({"bus": np.zeros(2)})
    env.step({a: np.zeros(2) for a in env.agents})


@pytest.mark.parametrize(
    "keywords, name",
    [
        ({"num_lanes": 1}, "num_lanes"),
        ({"num_lanes": 7}, "num_lanes"),
        ({"lane_width": -3.0}, "lane_width"),
        ({"dt": 0.0}, "dt"),
        ({"num_cars": -1}, "num_cars"),
        ({"max_time": float("nan")}, "max_time"),
        ({"render_mode": "ascii"}, "render_mode"),
        ({"truck_lane": 3}, "truck_lane"),
        ({"lanes": 3}, "lanes"),
        ({"exit_position": 3.0}, "exit_position"),
    ],
)
def test_invalid_config_names_the_argument_and_what_is_allowed(keywords, name):
    with pytest.raises(ValueError, match=name) as error:
        marl_highway.parallel_env(**keywords)
    assert "allowed" in str(error.value) or "expected" in str(error.value)


def test_clipping_beyond_limits():
    env = marl_highway.parallel_env(num_cars=0)
    env.reset(seed=0)
    env.step({"truck": np.array([0.0, 100.0])})
    assert env.world.state[0, 2] == pytest.approx(30 / 3.6 + 4.0 * 0.2)


def test_success_when_the_truck_reaches_the_right_lane():
    env = marl_highway.parallel_env(num_cars=0)
    env.reset(seed=0)
    place(env, {0: {1: env.world.road.lane_centre(0) + 0.1}})  # the truck, by hand
    _, rewards, terminations, _, infos = env.step({"truck": np.zeros(2)})
    assert terminations["truck"] and infos["truck"]["success"]
    assert infos["truck"]["episode_summary"]["outcome"] == "success"
    assert rewards["truck"] > 50
    assert env.agents == []


def test_truck_collision_ends_the_episode_for_everyone_and_is_penalised():
    env = marl_highway.parallel_env(num_cars=3)
    env.reset(seed=0)
    right = env.world.road.lane_centre(0)
    place(env, {1: [0.0, right, 8.0, 0.0, 0.0], 0: {1: right + 2.0}})  # the truck's side hits car_0
    _, rewards, terminations, _, infos = env.step({a: np.zeros(2) for a in env.agents})
    assert all(terminations.values())
    assert infos["car_2"]["episode_summary"]["outcome"] == "collision"
    assert rewards["truck"] < -50 and rewards["car_0"] < -50


def test_a_car_car_collision_removes_only_those_cars():
    env = marl_highway.parallel_env(num_cars=3)
    env.reset(seed=0)
    left = env.world.road.lane_centre(2)
    place(env, {1: [100.0, left, 8.0, 0.0, 0.0], 2: [103.0, left, 8.0, 0.0, 0.0]})
    observations, _, terminations, _, infos = env.step({a: np.zeros(2) for a in env.agents})
    assert terminations["car_0"] and terminations["car_1"]
    assert not terminations["truck"] and not terminations["car_2"]
    assert set(env.agents) == {"truck", "car_2"}
    assert infos["car_0"]["collision"]
    # the crashed cars are gone from everyone's view
    slots = observations["truck"][:, marl_highway.OBS["slot"]]
    present = observations["truck"][:, marl_highway.OBS["present"]]
    assert set(slots[present > 0].astype(int)) == {0, 3}


def test_truncation_at_max_time_and_episode_summary():
    env = marl_highway.parallel_env(num_cars=2, max_time=1.0)
    result = marl_highway.run_episode(env, idm_policies(env), seed=0)
    assert result.steps == 5 and result.outcome == "timeout"
    assert result.states.shape == (6, 3, 5) and result.actions.shape == (5, 3, 2)
    assert result.total_cost > 0


def test_truck_reward_is_the_negative_stage_cost():
    env = marl_highway.parallel_env(num_cars=0)
    env.reset(seed=0)
    config: EnvConfig = env.config
    _, rewards, _, _, infos = env.step({"truck": np.array([0.01, 0.5])})
    state = env.world.state[0]
    expected = marl_highway.stage_cost(
        state[1],
        state[2],
        state[3],
        state[4],
        0.01,
        0.5,
        0.0,
        0.0,
        config.road.lane_centre(0),
        config.truck.reference_speed,
        config.cost,
    )
    assert rewards["truck"] == pytest.approx(-expected)
    assert infos["truck"]["stage_cost"] == pytest.approx(expected)


def test_nearest_neighbour_observations_are_sorted_and_padded():
    env = marl_highway.parallel_env(num_cars=3, observation_neighbours=5)
    observations, _ = env.reset(seed=0)
    obs = observations["truck"]
    assert obs.shape == (6, len(marl_highway.OBSERVATION_FIELDS))
    present = obs[:, marl_highway.OBS["present"]]
    assert present.tolist() == [1, 1, 1, 1, 0, 0]
    xy = obs[1:4, [marl_highway.OBS["p_x"], marl_highway.OBS["p_y"]]]
    distance = np.hypot(*(xy - obs[0, [marl_highway.OBS["p_x"], marl_highway.OBS["p_y"]]]).T)
    assert np.all(np.diff(distance) >= 0)


def test_world_rebuilt_from_the_truck_observation_matches_the_world():
    env = marl_highway.parallel_env(num_cars=6)
    observations, _ = env.reset(seed=4)
    rebuilt = marl_highway.world_from_observation(observations["truck"], env.config)
    world = env.world
    np.testing.assert_allclose(rebuilt.state, world.state, rtol=1e-6, atol=1e-5)
    np.testing.assert_allclose(rebuilt.driver, world.driver, rtol=1e-6)
    np.testing.assert_allclose(rebuilt.front_length, world.front_length, rtol=1e-6)
    assert rebuilt.alive.all()


class Swerve:
    """A car that steers left as hard as it can: it hits the car beside it."""

    def reset(self, seed=None):
        pass

    def act(self, observation):
        return np.array([0.5, 0.0])


def test_an_episode_with_a_car_car_crash_runs_to_its_end():
    env = marl_highway.parallel_env(num_cars=10, max_time=4.0)
    policies = idm_policies(env)
    policies["car_0"] = Swerve()  # car_0 is in lane 0, beside the platoon of lane 1's...
    result = marl_highway.run_episode(env, policies, seed=0)
    crashed_at = np.flatnonzero(~result.alive[:, 1])
    assert crashed_at.size and crashed_at[0] < result.steps  # car_0 crashed mid-episode
    assert result.outcome == "timeout" and result.steps == env.config.max_steps
    assert result.alive[-1, 0]  # the truck drove on


def test_a_car_crash_ends_the_episode_only_when_asked():
    from dataclasses import replace

    def crash_two_cars(env):
        env.reset(seed=0)
        world = env.world
        state = world.state.copy()
        state[2, :2] = state[1, :2] + [1.0, 0.0]  # car_1 inside car_0, far from the truck
        state[1, 0] = state[2, 0] = world.state[0, 0] + 60.0
        env._world = replace(world, state=state)
        return env.step({a: np.zeros(2) for a in env.agents})

    _, _, terminations, _, infos = crash_two_cars(marl_highway.parallel_env(num_cars=4))
    assert terminations["car_0"] and terminations["car_1"] and not terminations["truck"]
    assert "episode_summary" not in infos["truck"]

    ends_all = marl_highway.parallel_env(num_cars=4, collision_ends_episode=True)
    _, _, terminations, _, infos = crash_two_cars(ends_all)
    assert all(terminations.values()) and not ends_all.agents
    assert infos["truck"]["episode_summary"]["outcome"] == "car_crash"
    assert "episode" not in infos["truck"]  # the key Gymnasium and SB3 wrappers own
    with pytest.raises(ValueError, match="collision_ends_episode"):
        marl_highway.parallel_env(collision_ends_episode="yes")


def test_the_observation_table_holds_each_live_vehicle_and_zero_rows_for_the_rest():
    from marl_highway.world import OBS, evolve, observation_table

    env = marl_highway.parallel_env(num_cars=7, num_trucks=2)
    env.reset(seed=3)
    alive = env.world.alive.copy()
    alive[[1, 4]] = False
    world = evolve(env.world, alive=alive)
    table = observation_table(world)
    live = np.flatnonzero(alive)
    np.testing.assert_array_equal(table[[1, 4]], 0.0)
    np.testing.assert_array_equal(table[live, OBS["slot"]], live)
    np.testing.assert_array_equal(table[live, OBS["is_truck"]], live < 2)
    np.testing.assert_array_equal(table[live, OBS["p_x"] : OBS["theta_2"] + 1], world.state[live])
    np.testing.assert_array_equal(table[live, OBS["desired_speed"] :], world.driver[live])
    np.testing.assert_array_equal(table[live, OBS["rear_length"]], world.rear_length[live])
    assert env.world.alive[1]  # evolve copied, the env's world is untouched
    with pytest.raises(TypeError, match="no field"):
        evolve(world, speed=3.0)


def test_the_rewards_equal_eq_13_and_the_speed_tracking_written_out_by_hand():
    env = marl_highway.parallel_env(num_cars=1)
    env.reset(seed=0)
    first = {"truck": np.array([0.01, 0.5]), "car_0": np.array([0.0, -1.0])}
    env.step(first)
    _, rewards, _, _, _ = env.step({"truck": np.array([-0.005, 0.2]), "car_0": np.zeros(2)})
    x = env.world.state[0]  # p_x, p_y, v_x, theta_1, theta_2 after the step
    y_ref, v_ref = 0.5 * 3.75, 30 / 3.6  # the exit lane's centre, 30 km/h
    by_hand = (
        120.0 * (x[1] - y_ref) ** 2  # q_y
        + 300.0 * (x[2] - v_ref) ** 2  # q_v
        + 5.0 * (x[3] ** 2 + x[4] ** 2)  # heading weights
        + 5.0 * 0.2**2  # q_a a^2
        + 5.0 * 0.005**2  # q_delta delta^2
        + 2.0 * (0.2 - 0.5) ** 2  # q_da (a - a_prev)^2
        + 200.0 * (-0.005 - 0.01) ** 2  # q_ddelta (delta - delta_prev)^2
    )
    assert rewards["truck"] == pytest.approx(-by_hand, rel=1e-12)
    v, v0 = env.world.state[1, 2], env.world.driver[1, 0]  # the car's speed and desired speed
    assert rewards["car_0"] == pytest.approx(-(((v - v0) / v0) ** 2), rel=1e-12)
    assert rewards["car_0"] < -1e-4  # it braked away from its desired speed


def test_passing_the_exit_without_changing_lane_is_a_missed_exit():
    env = marl_highway.parallel_env(num_cars=0)
    env.reset(seed=0)
    state = env.world.state.copy()
    state[0, 0] = 250.0 - env.config.truck.l1 - 0.5  # the front 0.5 m before the exit
    env._world = replace(env.world, state=state)
    _, rewards, terminations, truncations, infos = env.step({"truck": np.zeros(2)})
    summary = infos["truck"]["episode_summary"]
    assert summary["outcome"] == "missed_exit" and summary["missed_exit"]
    assert terminations["truck"] and not truncations["truck"] and env.agents == []
    assert rewards["truck"] < 0 and not summary["success"]


def test_steering_off_the_carriageway_is_off_road():
    env = marl_highway.parallel_env(num_cars=0)
    env.reset(seed=0)
    state = env.world.state.copy()
    state[0, 1] = env.config.road.width - 1.25  # the left edge 0.02 m inside the road
    state[0, 3] = state[0, 4] = 0.02  # heading left
    env._world = replace(env.world, state=state)
    _, rewards, terminations, _, infos = env.step({"truck": np.zeros(2)})
    summary = infos["truck"]["episode_summary"]
    assert summary["outcome"] == "off_road" and summary["off_road"]
    assert terminations["truck"] and rewards["truck"] < -50  # the collision penalty
