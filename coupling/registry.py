"""Named controllers and predictors, as the command line and the evaluation use them."""

from __future__ import annotations

from typing import Any

from coupling.predictors import ConstantVelocityPredictor, ModelPredictor, PolicyPredictor
from coupling.trucks import DCMPCPolicy, PPDMPCPolicy
from marl_highway.config import EnvConfig
from marl_highway.validation import check_choice
from marl_highway.world import TRUCK_AGENT, agent_name
from policies import CooperativeIDMPolicy, MPCTruckPolicy, keep_lane_truck_policy

CONTROLLERS = ("pp-dmpc", "dc-mpc", "dc-mpc-previous-plan", "mpc", "keep-lane")
"""``pp-dmpc``: Algorithm 1 around the three MPCs; ``dc-mpc``: the same planner and
predictor, decoupled: one prediction per step conditioned on a keep-lane extrapolation of
the truck; ``dc-mpc-previous-plan``: DC-MPC with each controller's prediction conditioned on
its shifted previous plan (Algorithm 1 stopped after its first plan); ``mpc``: the planner
with constant-velocity predictions; ``keep-lane``: IDM in the truck's lane (never changes
lane)."""

USES_PREDICTOR = ("pp-dmpc", "dc-mpc", "dc-mpc-previous-plan")
"""The controllers that take ``predictor`` and ``sigma``."""

PREDICTORS = ("model", "policy", "constant-velocity")
"""``model``: the cars' true cooperative IDM plus ``N(0, sigma)`` acceleration noise;
``policy``: the cars' own policy objects rolled forward; ``constant-velocity``."""


def make_predictor(
    name: str,
    config: EnvConfig,
    sigma: float = 0.1,
    car_policies: dict[str, Any] | None = None,
):
    """The predictor called ``name`` (see ``PREDICTORS``) for the env ``config``."""
    check_choice("", "predictor", name, PREDICTORS)
    if name == "model":
        return ModelPredictor(config, sigma=sigma)
    if name == "policy":
        return PolicyPredictor(config, car_policies)
    return ConstantVelocityPredictor(config.dt)


def make_truck_policy(
    name: str,
    config: EnvConfig,
    predictor: str = "model",
    sigma: float = 0.1,
    car_policies: dict[str, Any] | None = None,
):
    """The truck's policy called ``name`` (see ``CONTROLLERS``) for the env ``config``;
    every planner and predictor takes ``dt``, limits and costs from ``config``."""
    check_choice("", "controller", name, CONTROLLERS)
    if name == "keep-lane":
        return keep_lane_truck_policy(config.road, config.truck.reference_speed)
    if name == "mpc":
        return MPCTruckPolicy(config)
    chosen = make_predictor(predictor, config, sigma, car_policies)
    if name == "dc-mpc":
        return DCMPCPolicy(chosen, config)
    if name == "dc-mpc-previous-plan":
        return DCMPCPolicy(chosen, config, conditioning="previous-plan")
    return PPDMPCPolicy(chosen, config)


def make_policies(
    config: EnvConfig,
    controller: str = "pp-dmpc",
    predictor: str = "model",
    sigma: float = 0.1,
) -> dict[str, Any]:
    """Every agent's policy: all cars on one shared cooperative IDM, the truck on
    ``controller`` (whose ``policy`` predictor, if chosen, rolls that very car policy)."""
    cars = CooperativeIDMPolicy(road=config.road)
    policies: dict[str, Any] = {agent_name(slot): cars for slot in range(1, config.num_vehicles)}
    policies[TRUCK_AGENT] = make_truck_policy(controller, config, predictor, sigma, policies)
    return policies
