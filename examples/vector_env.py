"""Parameter-sharing RL in one call: every car of 4 highways is an entry of one vector env.

    pip install 'marl-highway[rl]' && python examples/vector_env.py

One shared policy acts for all entries at once; here the cars' own cooperative IDM stands in
for a learner (swap in your algorithm's policy). The truck is not trained: the keep-lane
controller drives it inside the wrapper. Episode ends show up in the infos under
``episode_summary``; ``episode`` is left to wrappers such as Stable-Baselines3's
``VecMonitor``.
"""

import numpy as np

import marl_highway
from coupling import make_truck_policy
from policies import CooperativeIDMPolicy

config = marl_highway.make_config(num_cars=6, max_cycles=50)
vector = marl_highway.vector_env(
    4, agents="cars", truck_policy=make_truck_policy("keep-lane", config), num_cars=6, max_cycles=50
)
shared_policy = CooperativeIDMPolicy(road=config.road)

observations, infos = vector.reset(seed=0)
returns = np.zeros(vector.num_envs)
episode_ends = []
for _ in range(200):
    actions = shared_policy.act_batch(observations)  # (entries, 2) for (entries, R, 18)
    observations, rewards, terminations, truncations, infos = vector.step(actions)
    returns += rewards
    episode_ends += [
        info["episode_summary"]["outcome"] for info in infos if "episode_summary" in info
    ]

print(f"{vector.num_envs} entries, observations {observations.shape} {observations.dtype}")
print(f"mean return per entry over 200 steps: {returns.mean():.2f}")
print(f"episode ends seen by the cars: {sorted(set(episode_ends))}")
