"""``marl-highway run``: one episode, its summary, optionally its GIF."""

from __future__ import annotations

import argparse
import json
from collections.abc import Callable

import marl_highway
from coupling.cli.arguments import (
    DEFAULT_EXCHANGE,
    DEFAULT_PREDICTOR,
    DEFAULT_SIGMA,
    UsageError,
    add_settings_argument,
    check_file,
    checked,
    counted,
    integer,
    non_negative_number,
    overlays,
    positive_number,
    warn,
)
from coupling.exchange import TRUCK_PREDICTIONS
from coupling.experiment import SweepTask, TableIEpisode, run_summary
from coupling.experiment.sweep import settings_episode
from coupling.overlays import OVERLAY_KINDS
from coupling.registry import (
    CONTROLLERS,
    PREDICTORS,
    USES_PREDICTOR,
    USES_SIGMA,
)
from marl_highway.config import MAX_TRUCKS


def _run(args: argparse.Namespace) -> Callable[[], int]:
    if args.gif is not None:
        check_file("--gif", args.gif)
    uses_predictor = args.controller in USES_PREDICTOR
    if not uses_predictor and (args.predictor is not None or args.sigma is not None):
        warn(f"controller {args.controller!r} uses no predictor; --predictor/--sigma ignored")
    predictor = (args.predictor or DEFAULT_PREDICTOR) if uses_predictor else None
    sigma = None
    if predictor in USES_SIGMA:
        sigma = DEFAULT_SIGMA if args.sigma is None else args.sigma
    elif predictor is not None and args.sigma is not None:
        warn(f"predictor {predictor!r} adds no noise; --sigma ignored (recorded as null)")
    options: dict = {"num_cars": args.cars, "num_lanes": args.lanes, "max_time": args.max_time}
    exchange = None
    if args.trucks > 1:
        options["num_trucks"] = args.trucks
        exchange = args.exchange or DEFAULT_EXCHANGE
    elif args.exchange is not None:
        warn("one truck has no other truck to predict; --exchange ignored")
    if args.overlay and args.gif is None:
        raise UsageError("argument --overlay: draws on the GIF; expected --gif FILE with it")
    episode = checked(
        lambda: settings_episode(options, predictor or DEFAULT_PREDICTOR, args.settings)
    )
    checked(lambda: marl_highway.make_config(**episode.env_options))
    task = SweepTask(args.controller, sigma, args.seed, exchange)
    return lambda: _run_episode(args, episode, task, predictor, sigma)


def _run_episode(
    args: argparse.Namespace,
    episode: TableIEpisode,
    task: SweepTask,
    predictor: str | None,
    sigma: float | None,
) -> int:
    summary = run_summary(episode, task, args.gif, overlays=args.overlay)
    summary.update(predictor=predictor, sigma=sigma)
    if args.json:
        print(json.dumps(summary))
    else:
        trucks = summary.get("trucks") or [
            {"agent": "truck", "outcome": summary["outcome"], "time_s": summary["time_s"],
             "total_cost": summary["total_cost"]}
        ]  # fmt: skip
        results = "; ".join(
            f"{t['agent']} {t['outcome']} after {t['time_s']:.1f} s, total cost "
            f"{t['total_cost']:.1f}"
            for t in trucks
        )
        print(
            f"seed {summary['seed']} ({counted(summary['steps'], 'step')}): {results}"
            + (f"; GIF written to {args.gif}" if args.gif else "")
        )
    return 0


def add_run_command(commands: argparse._SubParsersAction) -> None:
    """The ``run`` subcommand's arguments."""
    run = commands.add_parser("run", help="run one episode and print a summary")
    run.add_argument("--seed", type=integer(0), default=0, help="scenario seed (default 0)")
    run.add_argument("--cars", type=integer(0), default=10, help="number of cars (default 10)")
    run.add_argument("--lanes", type=integer(1), default=3, help="number of lanes (default 3)")
    run.add_argument(
        "--max-time", type=positive_number, default=30.0, help="episode length in s (default 30)"
    )
    run.add_argument(
        "--controller",
        default="pp-dmpc",
        choices=CONTROLLERS,
        help="the truck's policy (default pp-dmpc)",
    )
    run.add_argument(
        "--predictor",
        default=None,
        choices=PREDICTORS,
        help=f"what the truck predicts with (default {DEFAULT_PREDICTOR})",
    )
    run.add_argument(
        "--sigma",
        type=non_negative_number,
        default=None,
        help=f"model predictor noise, m/s^2 (default {DEFAULT_SIGMA})",
    )
    run.add_argument(
        "--trucks",
        type=integer(1, MAX_TRUCKS),
        default=1,
        help=f"planning trucks, 1 to {MAX_TRUCKS} (default 1)",
    )
    run.add_argument(
        "--exchange",
        default=None,
        choices=TRUCK_PREDICTIONS,
        help=f"how each truck predicts the others (default {DEFAULT_EXCHANGE})",
    )
    run.add_argument(
        "--gif", default=None, help="write the episode to this GIF file (default: none)"
    )
    run.add_argument(
        "--overlay",
        type=overlays,
        default=(),
        help=f"draw on the GIF, comma separated: {', '.join(OVERLAY_KINDS)}",
    )
    run.add_argument("--json", action="store_true", help="print one JSON object instead")
    run.set_defaults(handler=_run)
    add_settings_argument(run)
