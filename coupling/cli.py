"""The ``marl-highway`` command line."""

from __future__ import annotations

import argparse
import json
import logging
import sys
from collections.abc import Sequence

import numpy as np

import marl_highway
from coupling.experiment import TableIEnv, TableIPolicies, format_table, planner_metrics, summarize
from coupling.registry import CONTROLLERS, PREDICTORS, make_policies
from marl_highway.evaluation import DETAILS_FILE, evaluate, read_rows, row_key, sweep_tasks

RUN_METRICS = (
    "solver_failures",
    "step_compute_ms_median",
    "step_compute_ms_p90",
    "mean_iterations",
    "convergence_rate",
)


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
    summary.update({k: v for k, v in planner_metrics(result, policies).items() if k in RUN_METRICS})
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


def _numbers(text: str) -> list[float]:
    try:
        values = [float(part) for part in text.split(",") if part.strip()]
    except ValueError as error:
        raise argparse.ArgumentTypeError(
            f"expected numbers separated by commas, got {text!r}"
        ) from error
    if not values or any(not np.isfinite(v) or v < 0 for v in values):
        raise argparse.ArgumentTypeError(f"expected finite numbers >= 0, got {text!r}")
    return values


def _names(text: str) -> list[str]:
    names = [part.strip() for part in text.split(",") if part.strip()]
    unknown = [n for n in names if n not in CONTROLLERS]
    if not names or unknown:
        raise argparse.ArgumentTypeError(
            f"unknown controller(s) {unknown or text!r}; allowed: {', '.join(CONTROLLERS)}"
        )
    return names


def _progress(total: int):
    """A tqdm bar with an ETA on a terminal; nothing otherwise."""
    if not sys.stderr.isatty():
        return None, None
    try:
        from tqdm import tqdm
    except ImportError:
        return None, None
    bar = tqdm(total=total, unit="episode", dynamic_ncols=True)

    def update(row: dict) -> None:
        bar.set_postfix_str(f"{row['controller']} sigma={row['sigma']:g} seed={row['seed']}")
        bar.update(1)

    return bar, update


def _evaluate(args: argparse.Namespace) -> int:
    import time
    from pathlib import Path

    out = Path(args.out)
    tasks = sweep_tasks(
        args.controllers, args.sigmas, range(args.first_seed, args.first_seed + args.scenarios)
    )
    env_options = {"num_cars": args.cars, "max_time": args.max_time}
    recorded = {row_key(row) for row in read_rows(out)}
    bar, update = _progress(sum(task.key not in recorded for task in tasks))
    finished: list[dict] = []

    def progress(row: dict) -> None:
        finished.append(row)
        if update is not None:
            update(row)

    start = time.perf_counter()
    rows = evaluate(
        tasks,
        TableIEnv(env_options),
        TableIPolicies(args.predictor),
        planner_metrics,
        out_dir=out,
        workers=args.workers,
        backend=args.backend,
        address=args.address,
        progress=progress,
    )
    if bar is not None:
        bar.close()
    wall = time.perf_counter() - start
    details_path = out / DETAILS_FILE
    details = (
        [json.loads(line) for line in details_path.read_text().splitlines()]
        if details_path.exists()
        else []
    )
    wanted = {task.key for task in tasks}
    rows = [r for r in rows if row_key(r) in wanted]
    details = [d for d in details if row_key(d) in wanted]
    summary = summarize(rows, details)
    ran = len(finished)
    timings = {
        name: float(sum(r[name] or 0.0 for r in rows))
        for name in ("wall_s", "planner_s", "prediction_s", "simulation_s")
    }
    summary["run"] = {
        "command": " ".join(["marl-highway", *sys.argv[1:]]) if args.record_command else None,
        "episodes": len(rows),
        "episodes_run_now": ran,
        "wall_time_s": wall,
        "episodes_per_minute": 60.0 * ran / wall if wall > 0 else None,
        "workers": args.workers,
        "backend": args.backend,
        "episode_time_s": timings,
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    table = format_table(summary)
    (out / "table.md").write_text(table)
    if args.figures:
        from coupling.figures import episode_gif, iterates_figure, loss_figure

        figures = out / "figures"
        loss_figure(details, figures / "loss_distribution.png")
        iterates_figure(figures / "dmpc_iterates.png", seed=args.first_seed, sigma=max(args.sigmas))
        episode_gif(figures / "episode.gif", seed=args.first_seed, sigma=min(args.sigmas))
    print(table, end="")
    print(f"{len(rows)} episodes in {out}; this run: {ran} in {wall:.1f} s")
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

    sweep = commands.add_parser(
        "evaluate", help="run a paired sweep of episodes and write Table I (resumable)"
    )
    sweep.add_argument("--scenarios", type=int, default=100, help="scenario seeds (default 100)")
    sweep.add_argument("--first-seed", type=int, default=0, help="first scenario seed")
    sweep.add_argument(
        "--sigmas", type=_numbers, default=[0.1, 0.5, 1.0], help="predictor noise, m/s^2"
    )
    sweep.add_argument(
        "--controllers", type=_names, default=["dc-mpc", "pp-dmpc"], help="comma separated"
    )
    sweep.add_argument("--predictor", default="model", choices=PREDICTORS)
    sweep.add_argument("--cars", type=int, default=10, help="number of cars (default 10)")
    sweep.add_argument("--max-time", type=float, default=30.0, help="episode length in s")
    sweep.add_argument("--workers", type=int, default=1, help="parallel episodes (default 1)")
    sweep.add_argument("--backend", default="local", choices=("local", "ray"))
    sweep.add_argument("--address", default=None, help="Ray cluster address (backend ray)")
    sweep.add_argument("--out", default="results", help="output folder (default results/)")
    sweep.add_argument("--figures", action="store_true", help="also write the figures")
    sweep.add_argument(
        "--no-record-command",
        dest="record_command",
        action="store_false",
        help="leave the command line out of summary.json",
    )
    sweep.set_defaults(handler=_evaluate)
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
