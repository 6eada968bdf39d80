"""marl-highway: a multi-agent highway where a tractor-trailer merges through cooperative cars.

The world layer: road, vehicles, dynamics, scenarios, observations, collisions, rendering, the
PettingZoo env and the episode runner. It imports nothing from ``policies`` or ``coupling``.
"""

from marl_highway.config import (
    CarConfig,
    CostWeights,
    DriverDistribution,
    EnvConfig,
    RewardConfig,
    RoadConfig,
    ScenarioConfig,
    TruckConfig,
    make_config,
)
from marl_highway.costs import stage_cost
from marl_highway.env import TRUCK_AGENT, HighwayEnv, car_agent, env, parallel_env
from marl_highway.render import render_frame, save_gif
from marl_highway.runner import EpisodeResult, run_episode
from marl_highway.scenario import DriverParams, sample_scenario
from marl_highway.world import (
    OBS,
    OBSERVATION_FIELDS,
    TRUCK,
    World,
    observe,
    observe_all,
    step_world,
    world_from_observation,
)

__version__ = "0.1.0"

__all__ = [
    "OBS",
    "OBSERVATION_FIELDS",
    "TRUCK",
    "TRUCK_AGENT",
    "CarConfig",
    "CostWeights",
    "DriverDistribution",
    "DriverParams",
    "EnvConfig",
    "EpisodeResult",
    "HighwayEnv",
    "RewardConfig",
    "RoadConfig",
    "ScenarioConfig",
    "TruckConfig",
    "World",
    "car_agent",
    "env",
    "make_config",
    "observe",
    "observe_all",
    "parallel_env",
    "render_frame",
    "run_episode",
    "sample_scenario",
    "save_gif",
    "stage_cost",
    "step_world",
    "world_from_observation",
]


def _register() -> None:
    """Make ``pettingzoo.make`` know the env, on pettingzoo versions that have a registry."""
    import pettingzoo

    register = getattr(pettingzoo, "register", None)
    if register is None:
        return
    register("parallel", "marl_highway/Highway-v0", entry_point="marl_highway:parallel_env")
    register("aec", "marl_highway/Highway-v0", entry_point="marl_highway:env")


_register()
