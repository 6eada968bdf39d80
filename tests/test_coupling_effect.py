"""Crafted scenarios for the two claims of the fidelity issue: a truck gauged by a car that
never yields still merges through the gap behind it, and PP-DMPC's prediction along its plan
has a car making room that DC-MPC's does not, so PP-DMPC merges earlier."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

import marl_highway
from coupling import ModelPredictor, make_policies
from marl_highway.drivers import DriverParams
from marl_highway.runner import act_all, reset_policies
from policies import EgoPlan, Maneuver, keep_lane_plan


def crafted(env: marl_highway.HighwayEnv, cars: list[tuple[float, float]]) -> None:
    """Put ``cars`` (``(x, c)``: position in m relative to the truck's joint and
    cooperativeness) in the exit lane at the truck's speed; the truck in the middle lane."""
    env.reset(seed=0)
    world = env.world
    state, driver = world.state.copy(), world.driver.copy()
    speed = env.config.truck.reference_speed
    for slot, (x, c) in enumerate(cars, start=1):
        state[slot] = [x, env.config.road.lane_centre(0), speed, 0.0, 0.0]
        driver[slot] = DriverParams(1.03 * speed, 1.2, 2.0, 1.5, 2.0, c).as_array()
    env._world = replace(world, state=state, driver=driver)


def drive(controller: str, cars, watch=None):
    """The truck's summary with ``controller`` from the crafted scene (sigma 0.1); ``watch``
    is called with the env, the truck's policy and the observation it just acted on, before
    the step."""
    env = marl_highway.parallel_env(num_cars=len(cars))
    policies = make_policies(env.config, controller, "model", 0.1)
    reset_policies(env, policies, 0)
    crafted(env, cars)
    observations = env._observations()
    while env.agents:
        actions = act_all(policies, observations)
        if watch is not None:
            watch(env, policies["truck"], observations["truck"])
        observations, _, _, _, infos = env.step(actions)
    return infos["truck"]["episode_summary"]


@pytest.mark.parametrize("controller", ["dc-mpc", "pp-dmpc"])
def test_beside_a_car_that_never_yields_the_truck_drops_back_and_merges(controller):
    # c = 0 beside the tractor; the next cars 45 m ahead and behind, also c = 0: only the gap
    # behind the car beside is open, and reaching it takes a slowdown
    speeds = []
    cars = [(2.0, 0.0), (45.0, 0.0), (-45.0, 0.0)]
    summary = drive(controller, cars, lambda env, truck, obs: speeds.append(env.world.state[0, 2]))
    assert summary["outcome"] == "success" and summary["time_s"] < 20.0
    assert min(speeds) < marl_highway.TruckConfig().reference_speed - 1.0  # it dropped back


SCENE = [(0.0, 0.3), (11.0, 0.0), (-11.0, 0.0), (22.0, 0.0), (-22.0, 0.0)]
"""A car of cooperativeness 0.3 beside the truck in a platoon of selfish cars."""


def test_pp_dmpc_sees_the_car_make_room_along_its_plan_and_merges_earlier():
    dc, pp = drive("dc-mpc", SCENE), drive("pp-dmpc", SCENE)
    assert dc["outcome"] == pp["outcome"] == "success"
    earlier = dc["time_s"] - pp["time_s"]
    assert earlier >= 0.8, f"PP-DMPC {pp['time_s']} s, DC-MPC {dc['time_s']} s"


def test_the_prediction_along_the_plan_has_the_car_further_back_than_the_decoupled_one():
    """At PP-DMPC's steps while the truck leans beside the car, the exact model predictor
    conditioned on PP-DMPC's right-change plan puts the car further back at the horizon's
    end than the same predictor conditioned on DC-MPC's keep-lane extrapolation."""
    gaps = []

    def compare(env, truck, observation):
        report = truck.diagnostics.controllers.get(Maneuver.RIGHT.value)
        plan = None if report is None else report.plan
        if plan is None or env.world.state[0, 1] < env.config.road.width / 3 + 0.2:
            return  # not leaning yet, or already across the marker
        exact = ModelPredictor(env.config, sigma=0.0)
        history = observation[None]
        along_plan = exact(history, EgoPlan(plan.states, plan.inputs))
        decoupled = exact(history, keep_lane_plan(env.world.state[0], 30, env.config.dt))
        row = int(np.flatnonzero(along_plan.slots == 1)[0])
        gaps.append(decoupled.states[-1, row, 0] - along_plan.states[-1, row, 0])

    drive("pp-dmpc", SCENE, compare)
    assert gaps and max(gaps) > 1.0 and np.median(gaps) > 0.0
