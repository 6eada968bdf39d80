"""The ``marl-highway`` command line."""

from __future__ import annotations

import argparse
import json
import logging
import sys
from collections.abc import Sequence

import numpy as np

import marl_highway
from coupling.registry import CONTROLLERS, PREDICTORS, make_policies


def planner_metrics(truck_policy, result: marl_highway.EpisodeResult) -> dict:
    """Solver failures and planner time per control step (ms), for planners that report them."""
    steps = [d.step_time for d in result.diagnostics if hasattr(d, "step_time")]
    if not steps:
        return {}
    milliseconds = 1000.0 * np.asarray(steps)
    metrics = {
        "solver_failures": int(getattr(truck_policy, "solver_failures", 0)),
        "step_compute_ms_median": float(np.median(milliseconds)),
        "step_compute_ms_p90": float(np.percentile(milliseconds, 90)),
    }
    runs = [run for d in result.diagnostics for run in d.extra.values() if "termination" in run]
    if runs:
        metrics["mean_iterations"] = float(np.mean([run["iterations"] for run in runs]))
        metrics["convergence_rate"] = float(
            np.mean([run["termination"] == "converged" for run in runs])
        )
    return metrics


def _run(args: argparse.Namespace) -> int:
    env = marl_highway.parallel_env(
        num_cars=args.cars,
        num_lanes=args.lanes,
        max_time=args.max_time,
        render_mode="rgb_array" if args.gif else None,
    )
    policies = make_policies(env.config, args.controller, args.predictor, args.sigma, args.seed)
    result = marl_highway.run_episode(env, policies, seed=args.seed, record_frames=bool(args.gif))
    summary = result.summary()
    summary["controller"] = args.controller
    summary.update(planner_metrics(policies[marl_highway.TRUCK_AGENT], result))
    if args.gif:
        marl_highway.save_gif(result.frames, args.gif, fps=env.metadata["render_fps"])
        summary["gif"] = args.gif
    if args.json:
        print(json.dumps(summary))
    else:
        print(
            f"seed {result.seed}: {result.outcome} after {result.time_s:.1f} s "
            f"({result.steps} steps), truck total cost {result.total_cost:.1f}"
            + (f", GIF written to {args.gif}" if args.gif else "")
        )
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="marl-highway",
        description="Multi-agent highway: a truck-trailer among cooperative IDM cars.",
    )
    commands = parser.add_subparsers(dest="command", required=True)
    run = commands.add_parser("run", help="run one episode and print a summary")
    run.add_argument("--seed", type=int, default=0, help="scenario seed (default 0)")
    run.add_argument("--cars", type=int, default=10, help="number of cars (default 10)")
    run.add_argument("--lanes", type=int, default=3, help="number of lanes (default 3)")
    run.add_argument("--max-time", type=float, default=30.0, help="episode length in s")
    run.add_argument(
        "--controller", default="pp-dmpc", choices=CONTROLLERS, help="the truck's policy"
    )
    run.add_argument(
        "--predictor", default="model", choices=PREDICTORS, help="what the truck predicts with"
    )
    run.add_argument(
        "--sigma", type=float, default=0.1, help="model predictor noise, m/s^2 (default 0.1)"
    )
    run.add_argument("--gif", default=None, help="write the episode to this GIF file")
    run.add_argument("--json", action="store_true", help="print one JSON object instead")
    run.set_defaults(handler=_run)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.handler(args)
    except ValueError as error:
        print(f"marl-highway: error: {error}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
