"""The learned predictor beside the model predictor, one prediction at a time.

    taskset -c 0 python benchmarks/learned_predict.py [--repeats 2000]

Times one prediction of the 10 cars of a blocking scenario over N = 30 along a keep-lane
plan: ``LearnedPredictor`` (features, the numpy network, the cars' model) against
``ModelPredictor`` (the compiled rollout of the cars' true law), and splits the learned one
into its parts. Algorithm 1 calls a predictor up to 3 x 16 times a control step.
"""

from __future__ import annotations

from coupling import ModelPredictor
from coupling.learned import LearnedPredictor
from coupling.learned.features import car_features, integrate
from policies import keep_lane_plan

from targets import LEARNED_PREDICTION, per_call, print_targets, repeats_and_env


def main() -> None:
    repeats, env, observations = repeats_and_env(__doc__)
    history = observations["truck"][None]
    plan = keep_lane_plan(env.world.state[0], 30, env.config.dt)
    learned, model = LearnedPredictor(env.config), ModelPredictor(env.config, sigma=0.1)
    features, rows = car_features(history[-1], plan, env.config.road, env.config.dt)
    accelerations = learned.network(features).T
    timings = {
        "learned prediction": per_call(lambda: learned(history, plan), repeats),
        "  features": per_call(
            lambda: car_features(history[-1], plan, env.config.road, env.config.dt), repeats
        ),
        "  network": per_call(lambda: learned.network(features), repeats),
        "  integration": per_call(lambda: integrate(rows, accelerations, 0.2), repeats),
        "model prediction": per_call(lambda: model(history, plan), repeats),
    }
    for name, seconds in timings.items():
        print(f"{name:<22} {1e3 * seconds:8.3f} ms")
    ratio = timings["learned prediction"] / timings["model prediction"]
    print(f"learned / model        {ratio:8.2f} x")
    print_targets([(LEARNED_PREDICTION, 1e3 * timings["learned prediction"])])


if __name__ == "__main__":
    main()
