"""The highway as a SuperSuit vector env for parameter-sharing RL."""

from __future__ import annotations

import numpy as np
import pytest

import marl_highway
from marl_highway.vector import FixedRosterEnv, HoldPolicy

pytest.importorskip("supersuit")


@pytest.mark.parametrize(("agents", "per_env"), [("cars", 4), ("all", 5)])
def test_the_vector_env_steps_200_times_with_declared_shapes(agents, per_env):
    vector = marl_highway.vector_env(3, agents=agents, num_cars=4, max_cycles=25)
    assert vector.num_envs == 3 * per_env
    observations, infos = vector.reset(seed=0)
    assert observations.shape == (3 * per_env, 5, 18) and observations.dtype == np.float32
    assert vector.observation_space.shape == (5, 18) and len(infos) == vector.num_envs
    rng = np.random.default_rng(0)
    low, high = vector.action_space.low, vector.action_space.high
    ends = 0
    for _ in range(200):
        actions = rng.uniform(low, high, size=(vector.num_envs, 2)).astype(np.float32)
        observations, rewards, terminations, truncations, infos = vector.step(actions)
        assert observations.shape == (vector.num_envs, 5, 18)
        assert observations.dtype == np.float32 and rewards.dtype == np.float32
        assert rewards.shape == terminations.shape == truncations.shape == (vector.num_envs,)
        for info in infos:  # what Stable-Baselines3's rollout reads
            if "episode" in info:
                assert {"r", "l", "t"} <= info["episode"].keys()
            ends += "episode_summary" in info
    assert ends > 0  # episodes ended and reset themselves, and their summaries came through
    vector.close()


def test_the_cars_only_env_drives_the_truck_and_keeps_its_roster():
    class Counting(HoldPolicy):
        def __init__(self):
            self.calls, self.seeds = 0, []

        def reset(self, seed=None):
            self.seeds.append(seed)

        def act(self, observation):
            self.calls += 1
            assert observation[0, 2] == 1.0  # the truck's own row
            return np.array([0.0, 1.0])

    truck = Counting()
    env = FixedRosterEnv(marl_highway.parallel_env(num_cars=3, max_cycles=6), truck)
    observations, _ = env.reset(seed=5)
    assert env.possible_agents == ["car_0", "car_1", "car_2"] == list(observations)
    assert truck.seeds == [5]
    steps = 0
    while env.agents:
        observations, _, terminations, truncations, _ = env.step(
            {a: np.zeros(2) for a in env.agents}
        )
        steps += 1
        assert list(observations) == ["car_0", "car_1", "car_2"]
    assert steps == 6 == truck.calls and all(truncations.values())
    assert not any(terminations.values())  # the episode ran out of time
    assert env.env.world.controls[0, 1] == pytest.approx(1.0)  # the truck's own action
    with pytest.raises(RuntimeError, match="call reset"):
        env.step({})


def test_bad_vector_env_arguments_are_named():
    with pytest.raises(ValueError, match="num_envs = 0"):
        marl_highway.vector_env(0)
    with pytest.raises(ValueError, match="agents = 'trucks'"):
        marl_highway.vector_env(1, agents="trucks")
    with pytest.raises(ValueError, match="truck_policy is not allowed"):
        marl_highway.vector_env(1, agents="all", truck_policy=HoldPolicy())
