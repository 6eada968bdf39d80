"""A plain PettingZoo parallel loop: every vehicle is an agent with its own policy.

    python examples/parallel_loop.py

The cars drive cooperative IDM (their driver parameters arrive in their own observation);
the truck drives PP-DMPC with the paper's model-based predictor.
"""

import numpy as np

import marl_highway
from coupling import ModelPredictor, PPDMPCPolicy
from policies import CooperativeIDMPolicy

env = marl_highway.parallel_env(num_cars=10, num_lanes=3)
cars = CooperativeIDMPolicy(road=env.config.road)
truck = PPDMPCPolicy(ModelPredictor(env.config, sigma=0.1), env.config)

truck.reset(seed=0)  # every policy is reset per episode (this also seeds the predictor)
observations, infos = env.reset(seed=0)
total_reward = dict.fromkeys(env.possible_agents, 0.0)
while env.agents:
    # only the agents still in the episode act (a car that crashed is gone)
    actions = {
        agent: truck.act(observations[agent]) if agent == "truck" else cars.act(observations[agent])
        for agent in env.agents
    }
    observations, rewards, terminations, truncations, infos = env.step(actions)
    for agent, reward in rewards.items():
        total_reward[agent] += reward

episode = infos["truck"]["episode_summary"]
print(f"outcome: {episode['outcome']} after {episode['time_s']:.1f} s")
print(
    f"truck return {total_reward['truck']:.1f}, mean car return "
    f"{np.mean([r for a, r in total_reward.items() if a != 'truck']):.2f}"
)
