"""Shared fixtures: configurations and policy sets used across the tests."""

from __future__ import annotations

import pytest

import marl_highway
from policies import CooperativeIDMPolicy, keep_lane_truck_policy


def idm_policies(env: marl_highway.HighwayEnv) -> dict:
    """Cars on one shared cooperative IDM, the truck on the keep-lane baseline."""
    cars = CooperativeIDMPolicy(road=env.config.road)
    policies = dict.fromkeys(env.possible_agents, cars)
    policies["truck"] = keep_lane_truck_policy(env.config.road, env.config.truck.reference_speed)
    return policies


@pytest.fixture
def default_env() -> marl_highway.HighwayEnv:
    return marl_highway.parallel_env()
