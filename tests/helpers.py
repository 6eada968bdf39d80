"""Helpers shared by the tests (a plain module: import it, it defines no fixtures)."""

from __future__ import annotations

from dataclasses import replace

import marl_highway
from marl_highway.runner import act_all
from policies import CooperativeIDMPolicy, keep_lane_truck_policy


def idm_policies(env: marl_highway.HighwayEnv) -> dict:
    """Cars on one shared cooperative IDM, the truck on the keep-lane baseline."""
    cars = CooperativeIDMPolicy(road=env.config.road)
    policies = dict.fromkeys(env.possible_agents, cars)
    policies[marl_highway.TRUCK_AGENT] = keep_lane_truck_policy(
        env.config.road, env.config.truck.reference_speed
    )
    return policies


def place(env: marl_highway.HighwayEnv, rows: dict[int, list[float]]) -> None:
    """Put vehicles by hand (a test's setup): ``rows`` maps a roster slot to its state
    ``[p_x, p_y, v_x, theta_1, theta_2]``, or to ``{column: value}``."""
    state = env.world.state.copy()
    for slot, row in rows.items():
        if isinstance(row, dict):
            for column, value in row.items():
                state[slot, column] = value
        else:
            state[slot] = row
    env._world = replace(env.world, state=state)


def steps_with(policies: dict, env: marl_highway.HighwayEnv, seed: int, steps: int) -> dict:
    """Reset ``env`` with ``seed`` and run ``steps`` steps with ``policies``; the last
    observations."""
    observations, _ = env.reset(seed=seed)
    for _ in range(steps):
        observations, *_ = env.step(act_all(policies, observations))
    return observations
