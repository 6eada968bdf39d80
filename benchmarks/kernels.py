"""The compiled traffic kernels beside their numpy references, in one run.

    taskset -c 0 python benchmarks/kernels.py [--repeats 2000]

Times, on the blocking scenario with 10 cars: one RK4 step of every vehicle
(``rk4_vehicles`` against ``rk4_step`` on the numpy model), the cooperative IDM law for every
car (``cooperative_idm_controls`` against ``reference=True``), a 30-step truck rollout for the
warm start (``rk4_rollout`` against a Python loop of ``rk4_step``) and one model prediction of
the 10 cars over N = 30 (the compiled horizon against the step-by-step reference loop).
"""

from __future__ import annotations

import numpy as np

from coupling import ModelPredictor
from marl_highway.dynamics import rk4_rollout, rk4_step, rk4_vehicles, truck_ode
from marl_highway.world import observation_table
from policies import IDMConfig, cooperative_idm_controls, keep_lane_plan

from targets import per_call, repeats_and_env


def main() -> None:
    repeats, env, observations = repeats_and_env(__doc__)
    world = env.world
    truck = env.config.truck
    controls = np.zeros((world.num_vehicles, 2))
    slots = np.arange(1, world.num_vehicles)
    table = observation_table(world)[None]
    driver = world.driver[slots]
    inputs = np.zeros((30, 2))
    plan = keep_lane_plan(world.state[0], 30, env.config.dt)
    compiled = ModelPredictor(env.config, 0.5)
    reference = ModelPredictor(env.config, 0.5, reference=True)
    history = observations["truck"][None]

    def numpy_rollout() -> None:
        state = world.state[0]
        for u in inputs:
            state = rk4_step(lambda x, c: truck_ode(x, c, truck.l1, truck.l2), state, u, 0.2)

    pairs = {
        "world RK4 step (11 vehicles)": (
            lambda: rk4_vehicles(
                world.state, controls, world.wheelbase, world.rear_length, 0.2, world.num_trucks
            ),
            lambda: rk4_step(
                lambda x, c: truck_ode(x, c, world.wheelbase, world.rear_length),
                world.state,
                controls,
                0.2,
            ),
        ),
        "cooperative IDM (10 cars)": (
            lambda: cooperative_idm_controls(table, slots, driver, world.road, IDMConfig()),
            lambda: cooperative_idm_controls(
                table, slots, driver, world.road, IDMConfig(), reference=True
            ),
        ),
        "truck rollout (N = 30)": (
            lambda: rk4_rollout(world.state[0], inputs, truck.l1, truck.l2, 0.2),
            numpy_rollout,
        ),
        "model prediction (10 cars, N = 30)": (
            lambda: compiled(history, plan),
            lambda: reference(history, plan),
        ),
    }
    print(f"{'what':<36} {'compiled us':>12} {'reference us':>13} {'ratio':>7}")
    for name, (fast, slow) in pairs.items():
        repeats = repeats if "prediction" not in name else max(repeats // 20, 10)
        fast_s, slow_s = per_call(fast, repeats), per_call(slow, repeats)
        print(f"{name:<36} {1e6 * fast_s:>12.1f} {1e6 * slow_s:>13.1f} {slow_s / fast_s:>6.1f}x")


if __name__ == "__main__":
    main()
