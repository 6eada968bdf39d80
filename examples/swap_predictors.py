"""One scenario, five predictors behind the same PP-DMPC truck.

    python examples/swap_predictors.py

A predictor is any callable ``(history, ego_plan) -> prediction``: the paper's model-based
predictor, the cars' own policy objects, the learned predictor (a network trained on the
world's own traffic, conditioned on the plan), constant velocity, or a black-box lambda that
returns positions only.
"""

import numpy as np

import marl_highway
from coupling import ConstantVelocityPredictor, ModelPredictor, PolicyPredictor, PPDMPCPolicy
from coupling.learned import LearnedPredictor
from policies import CooperativeIDMPolicy

SEED = 3
config = marl_highway.parallel_env(num_cars=10).config
cars = CooperativeIDMPolicy(road=config.road)
car_policies = {marl_highway.agent_name(i + 1): cars for i in range(config.scenario.num_cars)}


def drifting_positions(history, ego_plan):
    """A black box: everyone keeps their speed, and drifts 5 % slower over the horizon."""
    last = history[-1]
    rows = last[1:][last[1:, marl_highway.OBS["present"]] > 0]
    time = config.dt * np.arange(ego_plan.horizon + 1)[:, None]
    x = rows[:, marl_highway.OBS["p_x"]] + 0.95 * rows[:, marl_highway.OBS["v_x"]] * time
    y = np.broadcast_to(rows[:, marl_highway.OBS["p_y"]], x.shape)
    return np.stack([x, y], axis=-1)  # (N + 1, M, 2): positions only


predictors = {
    "model (sigma 0.1)": ModelPredictor(config, sigma=0.1),
    "cars' own policies": PolicyPredictor(config, car_policies),
    "learned": LearnedPredictor(config),
    "constant velocity": ConstantVelocityPredictor(config.dt),
    "black-box lambda": drifting_positions,
}

print(f"{'predictor':<20} {'outcome':<12} {'time s':>7} {'cost':>8} {'iters':>6} {'conv %':>7}")
for name, predictor in predictors.items():
    env = marl_highway.parallel_env(num_cars=10)
    policies = dict(car_policies)
    policies["truck"] = PPDMPCPolicy(predictor, config)
    result = marl_highway.run_episode(env, policies, seed=SEED)
    runs = [run for step in result.diagnostics for run in step.iteration_reports()]
    iterations = np.mean([run.iterations for run in runs])
    converged = 100 * np.mean([run.converged for run in runs])
    print(
        f"{name:<20} {result.outcome:<12} {result.time_s:>7.1f} {result.total_cost:>8.1f} "
        f"{iterations:>6.2f} {converged:>7.1f}"
    )
