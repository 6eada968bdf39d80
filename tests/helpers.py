"""Helpers shared by the tests (a plain module: import it, it defines no fixtures)."""

from __future__ import annotations

import marl_highway
from policies import CooperativeIDMPolicy, keep_lane_truck_policy


def idm_policies(env: marl_highway.HighwayEnv) -> dict:
    """Cars on one shared cooperative IDM, the truck on the keep-lane baseline."""
    cars = CooperativeIDMPolicy(road=env.config.road)
    policies = dict.fromkeys(env.possible_agents, cars)
    policies[marl_highway.TRUCK_AGENT] = keep_lane_truck_policy(
        env.config.road, env.config.truck.reference_speed
    )
    return policies
