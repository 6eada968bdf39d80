"""The ``marl-highway`` command line."""

from __future__ import annotations

import argparse
import json
import logging
import sys
from collections.abc import Sequence

import numpy as np

from coupling.experiment import SweepSettings, SweepTask, TableIEpisode, run_summary
from coupling.experiment.sweep import pending_tasks, run_sweep
from coupling.registry import CONTROLLERS, PREDICTORS


def _run(args: argparse.Namespace) -> int:
    episode = TableIEpisode(
        {"num_cars": args.cars, "num_lanes": args.lanes, "max_time": args.max_time},
        args.predictor,
    )
    summary = run_summary(episode, SweepTask(args.controller, args.sigma, args.seed), args.gif)
    if args.json:
        print(json.dumps(summary))
    else:
        print(
            f"seed {summary['seed']}: {summary['outcome']} after {summary['time_s']:.1f} s "
            f"({summary['steps']} steps), truck total cost {summary['total_cost']:.1f}"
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
    from tqdm import tqdm

    bar = tqdm(total=total, unit="episode", dynamic_ncols=True)

    def update(row: dict) -> None:
        bar.set_postfix_str(row["key"])
        bar.update(1)

    return bar, update


def _evaluate(args: argparse.Namespace) -> int:
    settings = SweepSettings(
        controllers=tuple(args.controllers),
        sigmas=tuple(args.sigmas),
        scenarios=args.scenarios,
        first_seed=args.first_seed,
        predictor=args.predictor,
        num_cars=args.cars,
        max_time=args.max_time,
    )
    bar, update = _progress(pending_tasks(settings, args.out))
    command = " ".join(["marl-highway", *sys.argv[1:]]) if args.record_command else None
    try:
        summary = run_sweep(
            settings,
            args.out,
            workers=args.workers,
            backend=args.backend,
            address=args.address,
            figures=args.figures,
            command=command,
            progress=update,
        )
    finally:
        if bar is not None:
            bar.close()
    run = summary["run"]
    print(summary["table"], end="")
    print(
        f"{run['episodes']} episodes in {args.out}; this run: {run['episodes_run_now']} in "
        f"{run['wall_time_s']:.1f} s"
    )
    if summary["errors"]:
        print(
            f"marl-highway: error: {summary['errors']} episode(s) raised (see above and "
            f"{args.out}/summary.json)",
            file=sys.stderr,
        )
        return 1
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
        "--controllers",
        type=_names,
        default=["dc-mpc", "dc-mpc-previous-plan", "pp-dmpc"],
        help="comma separated",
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
