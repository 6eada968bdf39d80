"""``marl-highway evaluate``: a paired sweep on disk (resumable), with its progress line."""

from __future__ import annotations

import argparse
import os
import shlex
import sys
import time
from collections.abc import Callable, Sequence

import marl_highway
from coupling.cli.arguments import (
    CONTROLLER_HELP,
    PROGRESS_WIDTH,
    SWEEP,
    UsageError,
    add_choice,
    add_episode_arguments,
    add_integer,
    add_settings_argument,
    check_folder,
    checked,
    controller_specs,
    counted,
    exchanges,
    numbers,
    warn,
)
from coupling.exchange import TRUCK_PREDICTIONS
from coupling.experiment import SweepSettings
from coupling.experiment.sweep import MULTI_EGO_EXCHANGES, pending_tasks, run_sweep
from coupling.registry import (
    PREDICTORS,
    USES_PREDICTOR,
    uses_sigma,
)
from marl_highway.backends import check_ray_address
from marl_highway.evaluation import Interrupted, SettingsMismatch


class Progress:
    """A tqdm bar on a terminal; elsewhere one line on stderr per 10 % of the episodes, with
    the rows done, the errors and the estimated time left."""

    def __init__(self, total: int, stream=None) -> None:
        self.total, self.done, self.errors = total, 0, 0
        self.stream = sys.stderr if stream is None else stream
        self.start = time.perf_counter()
        self.reported_tenths = 0
        self.bar = None
        if total and self.stream.isatty():
            from tqdm import tqdm

            try:
                width = os.get_terminal_size(self.stream.fileno()).columns
            except (OSError, ValueError):
                width = 0
            self.bar = tqdm(
                total=total,
                unit="episode",
                file=self.stream,
                ncols=width if width > 0 else PROGRESS_WIDTH,
                mininterval=0,  # one update per episode: draw each
                miniters=1,
            )

    def __call__(self, row: dict) -> None:
        self.done += 1
        self.errors += row.get("error") is not None
        if self.bar is not None:
            self.bar.set_postfix_str(f"{row['key']}, errors {self.errors}")
            self.bar.update(1)
            return
        tenths = (10 * self.done) // self.total
        if tenths > self.reported_tenths:
            self.reported_tenths = tenths
            elapsed = time.perf_counter() - self.start
            left = elapsed / self.done * (self.total - self.done)
            print(
                f"marl-highway: {self.done}/{counted(self.total, 'episode')} "
                f"({round(100 * self.done / self.total)} %), {counted(self.errors, 'error')}, "
                f"about {left / 60:.1f} min left",
                file=self.stream,
                flush=True,
            )

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def _resume_command(argv: Sequence[str]) -> str:
    kept = [a for a in argv if a != "--overwrite"]
    return shlex.join(["marl-highway", *kept])


def interrupted(stop: Interrupted, out: str, argv: Sequence[str]) -> int:
    """Say what an interrupted run kept and how to resume it; its exit code (130 / 143)."""
    name = "SIGINT" if stop.exit_code == 130 else "SIGTERM"
    print(
        f"marl-highway: interrupted by {name}: {stop.recorded} of {stop.total} episodes "
        f"recorded in {out}; resume with: {_resume_command(argv)}",
        file=sys.stderr,
        flush=True,
    )
    return stop.exit_code


def _evaluate(args: argparse.Namespace) -> Callable[[], int]:
    predictor = args.predictor or SWEEP.predictor
    predictor_controllers = [c for c in args.controllers if c.partition("@")[0] in USES_PREDICTOR]
    if not predictor_controllers and (args.predictor is not None or args.sigmas is not None):
        warn(
            f"controller(s) {', '.join(args.controllers)} use no predictor; "
            "--predictor/--sigmas ignored"
        )
    elif args.sigmas is not None and not any(
        uses_sigma(c, predictor) for c in predictor_controllers
    ):
        warn(
            "no controller's predictor adds noise; each episode runs once per seed and is "
            "reported under every --sigmas value"
        )
    exchanges: list[str] = []
    if args.trucks > 1:
        exchanges = args.exchange or list(MULTI_EGO_EXCHANGES)
    elif args.exchange is not None:
        warn("one truck has no other truck to predict; --exchange ignored")
    settings = checked(
        lambda: SweepSettings(
            controllers=tuple(args.controllers),
            sigmas=tuple(SWEEP.sigmas if args.sigmas is None else args.sigmas),
            scenarios=args.scenarios,
            first_seed=args.first_seed,
            predictor=predictor,
            num_cars=args.cars,
            num_lanes=args.lanes,
            max_time=args.max_time,
            num_trucks=args.trucks,
            exchanges=tuple(exchanges),
            settings=tuple(args.settings),
        )
    )
    checked(lambda: marl_highway.make_config(**settings.episode.env_options))
    if args.address is not None:
        if args.backend != "ray":
            raise UsageError(
                f"argument --address: {args.address!r} is not allowed with --backend "
                f"{args.backend}; it is a Ray cluster's address, for --backend ray"
            )
        try:
            check_ray_address(args.address)
        except ValueError as error:
            raise UsageError(f"argument --address: {error}") from None
    check_folder("--out", args.out)
    if args.overwrite:
        total = len(settings.tasks)
    else:
        total = checked(lambda: pending_tasks(settings, args.out, retry_errors=args.retry_errors))
    return lambda: _run_sweep(args, settings, total)


def _run_sweep(args: argparse.Namespace, settings: SweepSettings, total: int) -> int:
    argv = args.argv
    progress = Progress(total)
    command = shlex.join(["marl-highway", *argv]) if args.record_command else None
    try:
        summary = run_sweep(
            settings,
            args.out,
            workers=args.workers,
            backend=args.backend,
            address=args.address,
            figures=args.figures,
            command=command,
            progress=progress,
            overwrite=args.overwrite,
            retry_errors=args.retry_errors,
        )
    except SettingsMismatch as error:
        raise UsageError(
            f"argument --out: {args.out} holds a run with other settings "
            f"({'; '.join(error.differences)}); use a new --out, or add --overwrite to "
            "discard it"
        ) from None
    except Interrupted as stop:
        progress.close()
        return interrupted(stop, args.out, argv)
    finally:
        progress.close()
    run = summary["invocations"][-1]
    print(summary["table"], end="")
    print(
        f"{counted(run['episodes'], 'episode')} in {args.out}; this run: "
        f"{run['episodes_run_now']} in "
        f"{run['wall_time_s']:.1f} s"
    )
    if summary["errors"]:
        print(
            f"marl-highway: error: {counted(summary['errors'], 'episode')} raised (listed "
            f"above and in {args.out}/summary.json; rerun them with --retry-errors)",
            file=sys.stderr,
        )
        return 1
    return 0


def add_evaluate_command(commands: argparse._SubParsersAction) -> None:
    """The ``evaluate`` subcommand's arguments."""
    sweep = commands.add_parser(
        "evaluate", help="run a paired sweep of episodes and write Table I (resumable)"
    )
    add_integer(sweep, "--scenarios", SWEEP.scenarios, "scenario seeds", 1)
    add_integer(sweep, "--first-seed", SWEEP.first_seed, "first scenario seed", 0)
    sweep.add_argument(
        "--sigmas",
        type=numbers,
        default=None,
        help="predictor noise, m/s^2, comma separated "
        f"(default {','.join(f'{s:g}' for s in SWEEP.sigmas)})",
    )
    sweep.add_argument(
        "--controllers",
        type=controller_specs,
        default=list(SWEEP.controllers),
        help=f"comma separated, each one of {CONTROLLER_HELP} "
        f"(default {','.join(SWEEP.controllers)})",
    )
    add_choice(
        sweep, "--predictor", PREDICTORS, "what the trucks predict with", None, SWEEP.predictor
    )
    add_episode_arguments(sweep, SWEEP)
    _add_output_arguments(sweep)
    sweep.set_defaults(handler=_evaluate)
    add_settings_argument(sweep)


def _add_output_arguments(sweep: argparse.ArgumentParser) -> None:
    """Where and how the sweep runs and what it writes."""
    sweep.add_argument(
        "--exchange",
        type=exchanges,
        default=None,
        help="with --trucks > 1, how each truck predicts the others, comma separated, each "
        f"swept: {', '.join(TRUCK_PREDICTIONS)} (default {','.join(MULTI_EGO_EXCHANGES)})",
    )
    add_integer(sweep, "--workers", 1, "parallel episodes", 1)
    add_choice(sweep, "--backend", ("local", "ray"), "local worker processes, or Ray", "local")
    sweep.add_argument(
        "--address",
        default=None,
        help="HOST:PORT of an existing Ray cluster, with --backend ray (default: a local "
        "Ray instance of its own)",
    )
    sweep.add_argument("--out", default="results", help="output folder (default results/)")
    sweep.add_argument(
        "--overwrite", action="store_true", help="discard what --out holds and start afresh"
    )
    sweep.add_argument(
        "--retry-errors", action="store_true", help="rerun the episodes recorded as errors"
    )
    sweep.add_argument(
        "--figures",
        action="store_true",
        help="also write the figures (needs matplotlib: pip install 'marl-highway[viz]')",
    )
    sweep.add_argument(
        "--no-record-command",
        dest="record_command",
        action="store_false",
        help="leave the command line out of summary.json",
    )
