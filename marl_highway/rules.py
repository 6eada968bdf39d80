"""The episode's rules as pure functions over ``World``: the truck's stage cost, success,
termination, truncation, rewards and the outcome. ``HighwayEnv.step`` calls them in order.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from marl_highway.config import EnvConfig
from marl_highway.costs import stage_cost
from marl_highway.drivers import DRIVER
from marl_highway.world import TRUCK, World

OUTCOMES = ("success", "collision", "off_road", "missed_exit", "car_crash", "timeout")
"""How an episode can end, as ``outcome`` reports it."""


@dataclass(frozen=True, eq=False)
class StepJudgement:
    """What one step means for the episode.

    Attributes:
        cost: the truck's stage cost of the step (paper eq. 13).
        crashed: ``(V,)`` bool, collided or left the road on this step.
        success: the truck completed the lane change on this step.
        missed_exit: the truck's front passed the exit without success.
        over: the episode ends for every agent (success, missed exit, the truck crashed, or
            any car crashed with ``collision_ends_episode``).
        timeout: ``max_time`` reached without the episode being over.
        outcome: one of ``OUTCOMES`` when the episode ends on this step, else None.
    """

    cost: float
    crashed: np.ndarray
    success: bool
    missed_exit: bool
    over: bool
    timeout: bool
    outcome: str | None


def truck_stage_cost(world: World, previous_controls: np.ndarray, config: EnvConfig) -> float:
    """The truck's stage cost for reaching ``world`` with ``world.controls`` after
    ``previous_controls (V, 2)``: towards the right lane's centre and ``v_ref``."""
    state, control, previous = world.state[TRUCK], world.controls[TRUCK], previous_controls[TRUCK]
    return float(
        stage_cost(
            state[1],
            state[2],
            state[3],
            state[4],
            control[0],
            control[1],
            previous[0],
            previous[1],
            config.road.lane_centre(0),
            config.truck.reference_speed,
            config.cost,
        )
    )


def truck_front(world: World) -> float:
    """Longitudinal position in m of the tractor's front axle point (``p_x + l_1 cos``)."""
    state = world.state[TRUCK]
    return float(state[0] + world.front_length[TRUCK] * np.cos(state[3]))


def judge_step(
    world: World, previous_controls: np.ndarray, steps: int, config: EnvConfig
) -> StepJudgement:
    """Judge the step that produced ``world`` (the ``steps``-th of the episode)."""
    road = config.road
    crashed = world.collided | world.off_road
    front = truck_front(world)
    state = world.state[TRUCK]
    success = bool(
        not crashed[TRUCK]
        and abs(state[1] - road.lane_centre(0)) <= config.success_tolerance
        and front <= road.exit_position
    )
    missed_exit = bool(not success and not crashed[TRUCK] and front > road.exit_position)
    car_crash = bool(config.collision_ends_episode and crashed[1:].any())
    over = success or missed_exit or bool(crashed[TRUCK]) or car_crash
    timeout = steps >= config.max_steps and not over
    outcome = None
    if success:
        outcome = "success"
    elif world.collided[TRUCK]:
        outcome = "collision"
    elif world.off_road[TRUCK]:
        outcome = "off_road"
    elif missed_exit:
        outcome = "missed_exit"
    elif car_crash:
        outcome = "car_crash"
    elif timeout:
        outcome = "timeout"
    return StepJudgement(
        cost=truck_stage_cost(world, previous_controls, config),
        crashed=crashed,
        success=success,
        missed_exit=missed_exit,
        over=over,
        timeout=timeout,
        outcome=outcome,
    )


def step_rewards(world: World, judgement: StepJudgement, config: EnvConfig) -> np.ndarray:
    """Every vehicle's reward ``(V,)`` for the step (see ``HighwayEnv``)."""
    crashed = judgement.crashed
    penalty = config.reward.collision_penalty
    v0 = np.maximum(world.driver[:, DRIVER["desired_speed"]], 1e-3)
    rewards = -(((world.state[:, 2] - v0) / v0) ** 2) - penalty * crashed
    rewards[TRUCK] = (
        -judgement.cost
        - penalty * float(crashed[TRUCK])
        + config.reward.success_bonus * float(judgement.success)
    )
    return rewards


def step_terminations(judgement: StepJudgement) -> np.ndarray:
    """``(V,)`` bool: every vehicle when the episode is over, else the crashed ones."""
    return judgement.crashed | judgement.over
