"""Some cars on a user-written policy, which the truck then uses as its predictor.

    python examples/custom_policy.py

``Hesitant`` is a stubborn driver: it keeps its speed and only brakes when the truck's
trailer is right ahead of it. Every even-numbered car drives it; the others drive
cooperative IDM. The truck's ``PolicyPredictor`` rolls exactly these policies forward (the
non-cooperative DMPC view: the other agents' own policies are the predictor).
"""

import numpy as np

import marl_highway
from coupling import PolicyPredictor, PPDMPCPolicy
from marl_highway import OBS
from policies import CooperativeIDMPolicy


class Hesitant:
    """Keep speed and lane; brake at 3 m/s^2 when a vehicle overlaps our lane just ahead."""

    def __init__(self, lane_width: float = 3.75) -> None:
        self.lane_width = lane_width

    def reset(self, seed=None):
        pass

    def act(self, observation: np.ndarray) -> np.ndarray:
        me, others = observation[0], observation[1:]
        others = others[others[:, OBS["present"]] > 0]
        lane = np.floor(me[OBS["p_y"]] / self.lane_width)
        ahead = others[:, OBS["p_x"]] - me[OBS["p_x"]]
        near_lane = np.abs(others[:, OBS["p_y"]] - (lane + 0.5) * self.lane_width) < 2.5
        blocked = np.any(near_lane & (ahead > 0) & (ahead < 12.0 + others[:, OBS["rear_length"]]))
        heading_error = -me[OBS["theta_1"]] - 0.1 * (
            me[OBS["p_y"]] - (lane + 0.5) * self.lane_width
        )
        return np.array([heading_error, -3.0 if blocked else 0.0])


env = marl_highway.parallel_env(num_cars=10)
idm = CooperativeIDMPolicy(road=env.config.road)
hesitant = Hesitant(env.config.road.lane_width)
policies = {
    marl_highway.agent_name(i + 1): hesitant if i % 2 == 0 else idm
    for i in range(env.config.scenario.num_cars)
}
policies["truck"] = PPDMPCPolicy(PolicyPredictor(env.config, policies), env.config)
result = marl_highway.run_episode(env, policies, seed=1)
print(
    f"outcome: {result.outcome} after {result.time_s:.1f} s, cost {result.total_cost:.1f}, "
    f"{policies['truck'].solver_failures} solver failures"
)
