"""Steps per second of the world (dynamics + collisions) with batched cooperative IDM, and of
the full PettingZoo parallel step with its dicts, at growing traffic sizes.

    python benchmarks/env_step.py [--steps 400] [--repeats 3]

When ``highway_env`` is installed, its ``highway-fast-v0`` simulation step is timed at the
same vehicle counts in the same run and the ratio printed. Ends with the speed targets
(``benchmarks/targets.py``) beside this run's figures. Run it on one core (``taskset -c 0``)
for numbers comparable with the targets.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import marl_highway
from marl_highway.world import step_world
from policies import CooperativeIDMPolicy, keep_lane_truck_policy

from targets import GROWTH_50_400, HIGHWAY_ENV_RATIO_50, WORLD_RATE_50, print_targets

SIZES = (10, 25, 50, 100, 200, 400)


def make_env(vehicles: int) -> marl_highway.HighwayEnv:
    lanes = 3 if vehicles <= 50 else 4 if vehicles <= 100 else 6
    return marl_highway.parallel_env(
        num_cars=vehicles - 1, num_lanes=lanes, max_time=1e4, exit_position=1e6
    )


def best_rate(function, steps: int, repeats: int) -> float:
    """Best of ``repeats`` runs of ``function(steps)``, in steps per second."""
    best = np.inf
    for _ in range(repeats):
        start = time.perf_counter()
        function(steps)
        best = min(best, time.perf_counter() - start)
    return steps / best


def world_rate(vehicles: int, steps: int, repeats: int) -> float:
    """World step plus one batched cooperative-IDM call for every vehicle (the truck on the
    keep-lane baseline's parameters)."""
    env = make_env(vehicles)
    env.reset(seed=0)
    initial = env.world
    truck = keep_lane_truck_policy(initial.road, env.config.truck.reference_speed)
    drivers = initial.driver.copy()
    drivers[0] = truck.driver.as_array()
    everyone = np.arange(vehicles)
    dt = env.config.dt
    policy = CooperativeIDMPolicy(road=initial.road)  # built once, as the env's cars have it

    def run(count: int) -> None:
        world = initial
        for _ in range(count):
            world = step_world(world, policy.act_world(world, everyone, drivers), dt)

    return best_rate(run, steps, repeats)


def env_rate(vehicles: int, steps: int, repeats: int) -> float:
    env = make_env(vehicles)
    observations, _ = env.reset(seed=0)
    cars = CooperativeIDMPolicy(road=env.config.road)
    truck = keep_lane_truck_policy(env.config.road, env.config.truck.reference_speed)

    def run(count: int) -> None:
        nonlocal observations
        for _ in range(count):
            car_agents = env.agents[1:]
            batch = cars.act_batch(np.stack([observations[a] for a in car_agents]))
            actions = dict(zip(car_agents, batch, strict=True))
            actions["truck"] = truck.act(observations["truck"])
            observations, *_ = env.step(actions)

    return best_rate(run, steps, repeats)


def highway_env_rate(vehicles: int, steps: int, repeats: int) -> float | None:
    try:
        import gymnasium
        import highway_env  # noqa: F401
    except ImportError:
        return None
    env = gymnasium.make(
        "highway-fast-v0",
        config={"vehicles_count": vehicles - 1, "duration": 10**6, "lanes_count": 3},
    )
    env.reset(seed=0)
    unwrapped = env.unwrapped

    def run(count: int) -> None:
        for _ in range(count):
            unwrapped.road.act()
            unwrapped.road.step(1 / unwrapped.config["simulation_frequency"])

    return best_rate(run, steps, repeats)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=400)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    print(
        f"{'vehicles':>8} {'world+IDM /s':>13} {'growth':>7} {'env step /s':>12} "
        f"{'highway-env /s':>15} {'ratio':>6}"
    )
    previous = None
    rates: dict[int, float] = {}
    peers: dict[int, float | None] = {}
    for vehicles in SIZES:
        world = world_rate(vehicles, args.steps, args.repeats)
        full = env_rate(vehicles, max(args.steps // 4, 20), args.repeats)
        peer = highway_env_rate(vehicles, max(args.steps // 4, 20), args.repeats)
        growth = "" if previous is None else f"{previous / world:.2f}x"
        peer_text = "n/a" if peer is None else f"{peer:.0f}"
        ratio = "n/a" if peer is None else f"{world / peer:.1f}"
        print(f"{vehicles:>8} {world:>13.0f} {growth:>7} {full:>12.0f} {peer_text:>15} {ratio:>6}")
        previous = world
        rates[vehicles], peers[vehicles] = world, peer
    growths = [rates[n] / rates[2 * n] for n in (50, 100, 200)]
    measured = [(WORLD_RATE_50, rates[50]), (GROWTH_50_400, max(growths))]
    if peers[50] is not None:
        measured.insert(1, (HIGHWAY_ENV_RATIO_50, rates[50] / peers[50]))
    print_targets(measured)


if __name__ == "__main__":
    main()
