"""PP-DMPC control-step time beside DC-MPC's, and the predictors' speed, in one run.

    taskset -c 0 python benchmarks/ppdmpc_step.py [--seeds 3] [--sigma 0.5] [--reference]
    taskset -c 0 python benchmarks/ppdmpc_step.py --against REV [--seeds 3] [--sigma 0.5]
        [--set mpc.lane_change_solver=ipopt ...] [--against-set decision.skip_losing=False ...]

Drives the blocking forced-lane-change scenario (10 cars, N = 30) with each truck controller
on the model predictor and reports the truck's control step (all three controllers, their
Algorithm 1 iterations and predictions, and the decision manager): median and p90 in ms,
with the share spent in IPOPT. With ``--reference`` each controller also runs with the NLP
functions interpreted (``MPCConfig(nlp_functions="interpreted")``), seed by seed before the
compiled default, and the ratio is printed; the two must drive identically. An untimed
control step per controller and mode first builds the solvers. Then times one prediction of
10 cars over 30 steps for each predictor, the compiled model predictor beside its
step-by-step reference loop, and ends with the speed targets (``benchmarks/targets.py``)
beside this run's figures.

With ``--against REV`` it instead builds the git revision ``REV`` in a scratch folder and
times DC-MPC's and PP-DMPC's control steps on this tree and on ``REV`` in one run, seed by
seed and alternating (a fresh process per episode, each tree's code on its ``PYTHONPATH``),
and prints both and their ratio. ``--set SECTION.FIELD=VALUE`` (repeatable, as
``marl-highway evaluate --set``) tunes this tree's trucks, ``--against-set`` REV's (REV must
know the fields), so that one tree can also be timed against itself with one setting changed
(``--against HEAD --against-set mpc.keep_lane_solver=ipopt --against-set
mpc.lane_change_solver=ipopt`` times the SQP against IPOPT).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

import marl_highway
from coupling import ConstantVelocityPredictor, ModelPredictor, PolicyPredictor, make_policies
from coupling.cli.arguments import add_settings_argument, setting
from coupling.tuning import Tuning
from policies import EgoPlan, MPCConfig

from targets import DC_MPC_MEDIAN, PP_DMPC_MEDIAN, PP_DMPC_P90, PREDICTION, print_targets


def episode_steps(controller: str, seed: int, sigma: float, nlp_functions: str):
    """Step and IPOPT times (s) of every control step of one episode, and its actions."""
    env = marl_highway.parallel_env(num_cars=10)
    mpc = MPCConfig(nlp_functions=nlp_functions)
    policies = make_policies(env.config, controller, "model", sigma, tuning=Tuning(mpc=mpc))
    result = marl_highway.run_episode(env, policies, seed=seed)
    steps = [d.step_time for d in result.diagnostics]
    return steps, [d.solve_time for d in result.diagnostics], result.actions


def warm_up(controller: str, sigma: float, nlp_functions: str) -> None:
    """One untimed control step, so that no timed step pays for building the solvers (or
    loading their compiled functions) and the kernels' first compilation."""
    env = marl_highway.parallel_env(num_cars=10)
    truck = make_policies(
        env.config,
        controller,
        "model",
        sigma,
        tuning=Tuning(mpc=MPCConfig(nlp_functions=nlp_functions)),
    )["truck"]
    observations, _ = env.reset(seed=0)
    truck.reset(seed=0)
    truck.act(observations["truck"])


def control_steps(controller: str, seeds: int, sigma: float, reference: bool) -> dict:
    """Per NLP-function mode: step and IPOPT times (s) of every control step and every
    episode's actions. With ``reference`` each seed runs interpreted, then compiled, so that
    the machine's drift falls on both alike."""
    modes = ("interpreted", "compiled") if reference else ("compiled",)
    for mode in modes:
        warm_up(controller, sigma, mode)
    runs = {mode: ([], [], []) for mode in modes}
    for seed in range(seeds):
        for mode in modes:
            steps, solves, actions = episode_steps(controller, seed, sigma, mode)
            runs[mode][0].extend(steps)
            runs[mode][1].extend(solves)
            runs[mode][2].append(actions)
    return {mode: (np.array(a), np.array(b), c) for mode, (a, b, c) in runs.items()}


def prediction_time(predictor, history: np.ndarray, plan: EgoPlan, repeats: int = 50) -> float:
    predictor(history, plan)
    start = time.perf_counter()
    for _ in range(repeats):
        predictor(history, plan)
    return (time.perf_counter() - start) / repeats


ROOT = Path(__file__).resolve().parent.parent


def measure_one(controller: str, seed: int, sigma: float, settings: dict[str, str]) -> None:
    """Print one episode's step and IPOPT times (s) as JSON, after an untimed step; only
    the API every revision has (``make_policies``, ``run_episode``, the reports' times), and
    ``Tuning().with_settings`` where ``settings`` are given."""
    env = marl_highway.parallel_env(num_cars=10)
    options = {"tuning": Tuning().with_settings(settings)} if settings else {}
    truck = make_policies(env.config, controller, "model", sigma, **options)["truck"]
    observations, _ = env.reset(seed=0)
    truck.reset(seed=0)
    truck.act(observations["truck"])  # builds the solvers and compiles the kernels
    policies = make_policies(env.config, controller, "model", sigma, **options)
    result = marl_highway.run_episode(env, policies, seed=seed)
    steps = [d.step_time for d in result.diagnostics]
    print(json.dumps({"steps": steps, "solves": [d.solve_time for d in result.diagnostics]}))


def against(
    revision: str,
    seeds: int,
    sigma: float,
    settings: dict[str, str],
    revision_settings: dict[str, str],
) -> None:
    """This tree's control steps beside ``revision``'s (module docstring), each tree's
    trucks tuned by its ``settings``."""
    scratch = Path(tempfile.mkdtemp(prefix="marl-highway-against-"))
    archive = subprocess.run(
        ["git", "-C", str(ROOT), "archive", revision], check=True, capture_output=True
    )
    subprocess.run(["tar", "-x", "-C", str(scratch)], input=archive.stdout, check=True)
    trees = {"this tree": (ROOT, settings), revision: (scratch, revision_settings)}
    times = {(tree, c): [] for tree in trees for c in ("dc-mpc", "pp-dmpc")}
    for seed in range(seeds):
        for controller in ("dc-mpc", "pp-dmpc"):
            for tree, (folder, tree_settings) in trees.items():
                command = [sys.executable, __file__, "--measure", controller, str(seed),
                           str(sigma), json.dumps(tree_settings)]  # fmt: skip
                environment = {**os.environ, "PYTHONPATH": str(folder)}
                run = subprocess.run(
                    command, cwd=folder, env=environment, check=True, capture_output=True,
                    text=True,
                )  # fmt: skip
                times[tree, controller] += json.loads(run.stdout.splitlines()[-1])["steps"]
    print(f"{'controller':<10} {'tree':<16} {'steps':>6} {'median ms':>10} {'p90 ms':>8}")
    for controller in ("dc-mpc", "pp-dmpc"):
        figures = {}
        for tree in trees:
            steps = 1e3 * np.array(times[tree, controller])
            figures[tree] = (np.median(steps), np.percentile(steps, 90))
            print(f"{controller:<10} {tree:<16} {steps.size:>6} {figures[tree][0]:>10.1f} "
                  f"{figures[tree][1]:>8.1f}")  # fmt: skip
        old, new = figures[revision], figures["this tree"]
        print(f"{controller:<10} {'speed-up':<16} {'':>6} {old[0] / new[0]:>9.2f}x "
              f"{old[1] / new[1]:>7.2f}x")  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--sigma", type=float, default=0.5)
    parser.add_argument(
        "--reference", action="store_true", help="also run with interpreted NLP functions"
    )
    parser.add_argument("--against", metavar="REV", help="time this tree beside revision REV")
    add_settings_argument(parser)  # with --against: this tree's trucks
    parser.add_argument(
        "--against-set",
        dest="revision_settings",
        type=setting,
        action="append",
        default=[],
        metavar="SECTION.FIELD=VALUE",
        help="with --against: a tuning of REV's trucks",
    )
    parser.add_argument("--measure", nargs=4, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.measure:
        controller, seed, sigma, settings = args.measure
        return measure_one(controller, int(seed), float(sigma), json.loads(settings))
    if args.against:
        return against(
            args.against,
            args.seeds,
            args.sigma,
            dict(args.settings),
            dict(args.revision_settings),
        )
    header = f"{'controller':<20} {'steps':>6} {'median ms':>10} {'p90 ms':>8} {'IPOPT share':>12}"
    if args.reference:
        header += f" {'interpreted median / p90':>25} {'ratio':>6} {'same actions':>13}"
    print(header)
    medians, p90s = {}, {}
    for controller in ("dc-mpc", "dc-mpc-previous-plan", "pp-dmpc"):
        runs = control_steps(controller, args.seeds, args.sigma, args.reference)
        steps, solves, actions = runs["compiled"]
        medians[controller] = 1e3 * np.median(steps)
        p90s[controller] = 1e3 * np.percentile(steps, 90)
        line = (
            f"{controller:<20} {steps.size:>6} {medians[controller]:>10.1f} "
            f"{p90s[controller]:>8.1f} {solves.sum() / steps.sum():>11.0%}"
        )
        if args.reference:
            ref_steps, _, ref_actions = runs["interpreted"]
            ref_median = 1e3 * np.median(ref_steps)
            same = all(np.array_equal(a, b) for a, b in zip(actions, ref_actions, strict=True))
            line += (
                f" {ref_median:>14.1f} / {1e3 * np.percentile(ref_steps, 90):>8.1f}"
                f" {ref_median / medians[controller]:>6.2f} {same!s:>13}"
            )
        print(line)
    print(f"ratio pp-dmpc / dc-mpc (median): {medians['pp-dmpc'] / medians['dc-mpc']:.2f}")

    env = marl_highway.parallel_env(num_cars=10)
    observations, _ = env.reset(seed=0)
    history = observations["truck"][None]
    state = env.world.state[0]
    plan = EgoPlan(np.tile(state, (31, 1)), np.zeros((30, 2)))
    plan.states[:, 0] += state[2] * 0.2 * np.arange(31)
    predictors = {
        "model (sigma 0.5)": ModelPredictor(env.config, sigma=0.5),
        "model, reference loop": ModelPredictor(env.config, sigma=0.5, reference=True),
        "policy (IDM objects)": PolicyPredictor(env.config),
        "constant velocity": ConstantVelocityPredictor(env.config.dt),
    }
    print(f"\n{'predictor':<22} {'ms per prediction (10 cars, N = 30)':>36}")
    times = {name: prediction_time(p, history, plan) for name, p in predictors.items()}
    for name, seconds in times.items():
        print(f"{name:<22} {1e3 * seconds:>36.2f}")
    ratio = times["model, reference loop"] / times["model (sigma 0.5)"]
    print(f"reference loop / compiled: {ratio:.1f}x")
    print_targets(
        [
            (PP_DMPC_MEDIAN, medians["pp-dmpc"]),
            (PP_DMPC_P90, p90s["pp-dmpc"]),
            (DC_MPC_MEDIAN, medians["dc-mpc"]),
            (PREDICTION, 1e3 * times["model (sigma 0.5)"]),
        ]
    )


if __name__ == "__main__":
    main()
