"""The ``marl-highway`` command line.

Exit codes: 0 done; 1 an internal error (a one-line message; ``--debug`` prints the
traceback) or, for ``evaluate``, some episode raised; 2 a bad argument or an output folder
holding another experiment (nothing is run or written); 130 / 143 interrupted by SIGINT /
SIGTERM (every finished episode is kept; the message says how to resume).

Each command first checks every argument (a bad one is exit 2 and nothing runs), then runs;
an error raised while running is never reported as a bad argument.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import os
import re
import shlex
import sys
import tempfile
import time
import traceback
from collections.abc import Callable, Sequence
from pathlib import Path

import marl_highway
from coupling.exchange import TRUCK_PREDICTIONS
from coupling.experiment import SweepSettings, SweepTask, TableIEpisode, run_summary
from coupling.experiment.ablation import VARIANTS, run_ablation, variant_settings
from coupling.experiment.sweep import pending_tasks, run_sweep, settings_episode
from coupling.overlays import OVERLAY_KINDS
from coupling.registry import (
    CONTROLLERS,
    PREDICTORS,
    USES_PREDICTOR,
    USES_SIGMA,
    split_controller,
    uses_sigma,
)
from coupling.tuning import SECTIONS
from marl_highway.config import MAX_TRUCKS
from marl_highway.evaluation import Interrupted, SettingsMismatch

DEFAULT_PREDICTOR = "model"
DEFAULT_SIGMA = 0.1
DEFAULT_SIGMAS = (0.1, 0.5, 1.0)
DEFAULT_EXCHANGE = "broadcast"
DEFAULT_EXCHANGES = ("constant-velocity", "broadcast")
DEFAULT_CONTROLLERS = ("dc-mpc", "dc-mpc-previous-plan", "pp-dmpc")
PROGRESS_WIDTH = 100
"""Columns of the progress bar when the terminal reports no width."""


class UsageError(Exception):
    """A bad argument found after parsing (e.g. an output path that cannot be written)."""


def _checked(build: Callable[[], object]) -> object:
    """``build()``, with a configuration's ``ValueError`` turned into a ``UsageError`` that
    names the flag behind the field: argument checks happen before anything runs."""
    try:
        return build()
    except ValueError as error:
        raise UsageError(_with_flag(str(error))) from None


# -- argument types: argparse turns their errors into "argument --flag: ..." and exit code 2 ------
def _integer(minimum: int, maximum: int | None = None) -> Callable[[str], int]:
    rule = (
        f"an integer >= {minimum}" if maximum is None else f"an integer from {minimum} to {maximum}"
    )

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not allowed; expected {rule}") from None
        if value < minimum or (maximum is not None and value > maximum):
            raise argparse.ArgumentTypeError(f"{value} is not allowed; expected {rule}")
        return value

    parse.__name__ = rule
    return parse


def _number(text: str, positive: bool) -> float:
    rule = "> 0" if positive else ">= 0"
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not math.isfinite(value) or value < 0 or (positive and value == 0):
        raise argparse.ArgumentTypeError(f"{text!r} is not allowed; expected a number {rule}")
    return value


def _positive_number(text: str) -> float:
    return _number(text, positive=True)


def _non_negative_number(text: str) -> float:
    return _number(text, positive=False)


def _numbers(text: str) -> list[float]:
    parts = [part.strip() for part in text.split(",") if part.strip()]
    if not parts:
        raise argparse.ArgumentTypeError(
            f"{text!r} is not allowed; expected numbers >= 0 separated by commas"
        )
    values = [_non_negative_number(part) for part in parts]
    if len(set(values)) != len(values):
        raise argparse.ArgumentTypeError(f"{text!r} is not allowed; expected each value once")
    return values


def _name_list(allowed: Sequence[str], what: str) -> Callable[[str], list[str]]:
    """A parser of comma separated names, each one of ``allowed`` and each once."""

    def parse(text: str) -> list[str]:
        names = [part.strip() for part in text.split(",") if part.strip()]
        unknown = [n for n in names if n not in allowed]
        if not names or unknown:
            raise argparse.ArgumentTypeError(
                f"unknown {what}(s) {unknown or text!r}; allowed: {', '.join(allowed)}"
            )
        if len(set(names)) != len(names):
            raise argparse.ArgumentTypeError(f"{text!r} is not allowed; expected each name once")
        return names

    parse.__name__ = f"{what} names"
    return parse


_exchanges = _name_list(TRUCK_PREDICTIONS, "exchange")


def _controller_specs(text: str) -> list[str]:
    """Comma separated controller specs ``controller[@predictor]``, each once."""
    specs = [part.strip() for part in text.split(",") if part.strip()]
    if not specs:
        raise argparse.ArgumentTypeError(f"{text!r} is not allowed; expected {CONTROLLER_HELP}")
    for spec in specs:
        try:
            split_controller(spec, DEFAULT_PREDICTOR)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"unknown controller {spec!r}; allowed: {CONTROLLER_HELP}"
            ) from None
    if len(set(specs)) != len(specs):
        raise argparse.ArgumentTypeError(f"{text!r} is not allowed; expected each name once")
    return specs


_controller_specs.__name__ = "controller names"
CONTROLLER_HELP = (
    f"{', '.join(CONTROLLERS)}, each optionally with @PREDICTOR ({', '.join(PREDICTORS)})"
)


def _setting(text: str) -> tuple[str, str]:
    """``KEY=VALUE`` of ``--set``; the key is checked by the settings themselves."""
    key, equals, value = text.partition("=")
    if not equals or not key.strip() or not value.strip():
        raise argparse.ArgumentTypeError(
            f"{text!r} is not allowed; expected SECTION.FIELD=VALUE, e.g. "
            "mpc.lateral_margin=0.8 (sections: " + ", ".join((*SECTIONS, "cost")) + ")"
        )
    return key.strip(), value.strip()


def _overlays(text: str) -> tuple[str, ...]:
    kinds = tuple(part.strip() for part in text.split(",") if part.strip())
    unknown = [k for k in kinds if k not in OVERLAY_KINDS]
    if not kinds or unknown:
        raise argparse.ArgumentTypeError(
            f"{text!r} is not allowed; expected some of {', '.join(OVERLAY_KINDS)}"
        )
    return kinds


# -- output paths: checked before anything runs, and nothing is left behind by the check ----------
def _check_folder(flag: str, folder: str) -> None:
    path = Path(folder)
    if path.exists() and not path.is_dir():
        raise UsageError(f"argument {flag}: {folder!r} is not allowed; it is not a folder")
    created = []
    try:
        missing = [p for p in (path, *path.parents) if not p.exists()]
        for parent in reversed(missing):
            parent.mkdir()
            created.append(parent)
        with tempfile.TemporaryFile(dir=path):
            pass
    except OSError as error:
        raise UsageError(
            f"argument {flag}: {folder!r} is not allowed; cannot write there ({error.strerror})"
        ) from None
    finally:
        for made in reversed(created):
            made.rmdir()


def _check_file(flag: str, file: str) -> None:
    path = Path(file)
    if path.is_dir():
        raise UsageError(f"argument {flag}: {file!r} is not allowed; it is a folder")
    existed = path.exists()
    try:
        with path.open("ab"):
            pass
    except OSError as error:
        raise UsageError(
            f"argument {flag}: {file!r} is not allowed; cannot write it ({error.strerror})"
        ) from None
    if not existed:
        path.unlink()


FLAGS = {
    "num_lanes": "--lanes",
    "num_cars": "--cars",
    "max_time": "--max-time",
    "sigma": "--sigma",
    "sigmas": "--sigmas",
    "scenarios": "--scenarios",
    "first_seed": "--first-seed",
    "workers": "--workers",
}
"""The flag behind each configuration field that a command-line value sets."""


def _with_flag(message: str) -> str:
    """A configuration error (``"Owner.field = value is not allowed; ..."``) prefixed with
    the flag that set the field, when one did."""
    match = re.match(r"\w+\.(\w+) = ", message)
    if match and match.group(1) in FLAGS:
        return f"argument {FLAGS[match.group(1)]}: {message}"
    return message


def _warn(message: str) -> None:
    print(f"marl-highway: warning: {message}", file=sys.stderr)


# -- run ------------------------------------------------------------------------------------------
def _run(args: argparse.Namespace) -> Callable[[], int]:
    if args.gif is not None:
        _check_file("--gif", args.gif)
    uses_predictor = args.controller in USES_PREDICTOR
    if not uses_predictor and (args.predictor is not None or args.sigma is not None):
        _warn(f"controller {args.controller!r} uses no predictor; --predictor/--sigma ignored")
    predictor = (args.predictor or DEFAULT_PREDICTOR) if uses_predictor else None
    sigma = None
    if predictor in USES_SIGMA:
        sigma = DEFAULT_SIGMA if args.sigma is None else args.sigma
    elif predictor is not None and args.sigma is not None:
        _warn(f"predictor {predictor!r} adds no noise; --sigma ignored (recorded as null)")
    options: dict = {"num_cars": args.cars, "num_lanes": args.lanes, "max_time": args.max_time}
    exchange = None
    if args.trucks > 1:
        options["num_trucks"] = args.trucks
        exchange = args.exchange or DEFAULT_EXCHANGE
    elif args.exchange is not None:
        _warn("one truck has no other truck to predict; --exchange ignored")
    if args.overlay and args.gif is None:
        raise UsageError("argument --overlay: draws on the GIF; expected --gif FILE with it")
    episode = _checked(
        lambda: settings_episode(options, predictor or DEFAULT_PREDICTOR, args.settings)
    )
    _checked(lambda: marl_highway.make_config(**episode.env_options))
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
            f"seed {summary['seed']} ({summary['steps']} steps): {results}"
            + (f"; GIF written to {args.gif}" if args.gif else "")
        )
    return 0


# -- evaluate -------------------------------------------------------------------------------------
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
                f"marl-highway: {self.done}/{self.total} episodes ({100 * self.done // self.total}"
                f" %), {self.errors} error(s), about {left / 60:.1f} min left",
                file=self.stream,
                flush=True,
            )

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def _resume_command(argv: Sequence[str]) -> str:
    kept = [a for a in argv if a != "--overwrite"]
    return shlex.join(["marl-highway", *kept])


def _evaluate(args: argparse.Namespace) -> Callable[[], int]:
    predictor = args.predictor or DEFAULT_PREDICTOR
    predictor_controllers = [c for c in args.controllers if c.partition("@")[0] in USES_PREDICTOR]
    if not predictor_controllers and (args.predictor is not None or args.sigmas is not None):
        _warn(
            f"controller(s) {', '.join(args.controllers)} use no predictor; "
            "--predictor/--sigmas ignored"
        )
    elif args.sigmas is not None and not any(
        uses_sigma(c, predictor) for c in predictor_controllers
    ):
        _warn(
            "no controller's predictor adds noise; each episode runs once per seed and is "
            "reported under every --sigmas value"
        )
    exchanges: list[str] = []
    if args.trucks > 1:
        exchanges = args.exchange or list(DEFAULT_EXCHANGES)
    elif args.exchange is not None:
        _warn("one truck has no other truck to predict; --exchange ignored")
    settings = _checked(
        lambda: SweepSettings(
            controllers=tuple(args.controllers),
            sigmas=tuple(DEFAULT_SIGMAS if args.sigmas is None else args.sigmas),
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
    _checked(lambda: marl_highway.make_config(**settings.episode.env_options))
    _check_folder("--out", args.out)
    if args.overwrite:
        total = len(settings.tasks)
    else:
        total = _checked(lambda: pending_tasks(settings, args.out, retry_errors=args.retry_errors))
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
        name = "SIGINT" if stop.exit_code == 130 else "SIGTERM"
        print(
            f"marl-highway: interrupted by {name}: {stop.recorded} of {stop.total} episodes "
            f"recorded in {args.out}; resume with: {_resume_command(argv)}",
            file=sys.stderr,
            flush=True,
        )
        return stop.exit_code
    finally:
        progress.close()
    run = summary["run"]
    print(summary["table"], end="")
    print(
        f"{run['episodes']} episodes in {args.out}; this run: {run['episodes_run_now']} in "
        f"{run['wall_time_s']:.1f} s"
    )
    if summary["errors"]:
        print(
            f"marl-highway: error: {summary['errors']} episode(s) raised (listed above and in "
            f"{args.out}/summary.json; rerun them with --retry-errors)",
            file=sys.stderr,
        )
        return 1
    return 0


def _ablation(args: argparse.Namespace) -> Callable[[], int]:
    _check_folder("--out", args.out)
    chosen = [v for v in VARIANTS if v.name in args.variants]

    def run() -> int:
        total = len(chosen) * len(variant_settings(chosen[0], args.scenarios, args.sigmas).tasks)
        progress = Progress(total)
        try:
            run_ablation(
                args.out,
                args.scenarios,
                args.sigmas,
                chosen,
                workers=args.workers,
                progress=progress,
                overwrite=args.overwrite,
            )
        except SettingsMismatch as error:
            raise UsageError(
                f"argument --out: {args.out} holds a run with other settings "
                f"({'; '.join(error.differences)}); use a new --out, or add --overwrite"
            ) from None
        finally:
            progress.close()
        print((Path(args.out) / "ablation.md").read_text(), end="")
        return 0

    return run


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="marl-highway",
        description="Multi-agent highway: a truck-trailer among cooperative IDM cars.",
    )
    parser.add_argument(
        "--debug", action="store_true", help="print the traceback of an internal error"
    )
    commands = parser.add_subparsers(dest="command", required=True)
    run = commands.add_parser("run", help="run one episode and print a summary")
    run.add_argument("--seed", type=_integer(0), default=0, help="scenario seed (default 0)")
    run.add_argument("--cars", type=_integer(0), default=10, help="number of cars (default 10)")
    run.add_argument("--lanes", type=_integer(1), default=3, help="number of lanes (default 3)")
    run.add_argument("--max-time", type=_positive_number, default=30.0, help="episode length in s")
    run.add_argument(
        "--controller", default="pp-dmpc", choices=CONTROLLERS, help="the truck's policy"
    )
    run.add_argument(
        "--predictor",
        default=None,
        choices=PREDICTORS,
        help=f"what the truck predicts with (default {DEFAULT_PREDICTOR})",
    )
    run.add_argument(
        "--sigma",
        type=_non_negative_number,
        default=None,
        help=f"model predictor noise, m/s^2 (default {DEFAULT_SIGMA})",
    )
    run.add_argument(
        "--trucks",
        type=_integer(1, MAX_TRUCKS),
        default=1,
        help=f"planning trucks, 1 to {MAX_TRUCKS} (default 1)",
    )
    run.add_argument(
        "--exchange",
        default=None,
        choices=TRUCK_PREDICTIONS,
        help=f"how each truck predicts the others (default {DEFAULT_EXCHANGE})",
    )
    run.add_argument("--gif", default=None, help="write the episode to this GIF file")
    run.add_argument(
        "--overlay",
        type=_overlays,
        default=(),
        help=f"draw on the GIF, comma separated: {', '.join(OVERLAY_KINDS)}",
    )
    run.add_argument("--json", action="store_true", help="print one JSON object instead")
    run.set_defaults(handler=_run)

    sweep = commands.add_parser(
        "evaluate", help="run a paired sweep of episodes and write Table I (resumable)"
    )
    sweep.add_argument(
        "--scenarios", type=_integer(1), default=100, help="scenario seeds (default 100)"
    )
    sweep.add_argument("--first-seed", type=_integer(0), default=0, help="first scenario seed")
    sweep.add_argument(
        "--sigmas",
        type=_numbers,
        default=None,
        help="predictor noise, m/s^2, comma separated (default 0.1,0.5,1.0)",
    )
    sweep.add_argument(
        "--controllers",
        type=_controller_specs,
        default=list(DEFAULT_CONTROLLERS),
        help=f"comma separated, each one of {CONTROLLER_HELP} "
        f"(default {','.join(DEFAULT_CONTROLLERS)})",
    )
    sweep.add_argument(
        "--predictor", default=None, choices=PREDICTORS, help=f"default {DEFAULT_PREDICTOR}"
    )
    sweep.add_argument("--cars", type=_integer(0), default=10, help="number of cars (default 10)")
    sweep.add_argument("--lanes", type=_integer(1), default=3, help="number of lanes (default 3)")
    sweep.add_argument(
        "--max-time", type=_positive_number, default=30.0, help="episode length in s"
    )
    sweep.add_argument(
        "--trucks",
        type=_integer(1, MAX_TRUCKS),
        default=1,
        help=f"planning trucks per episode, 1 to {MAX_TRUCKS}; more than one is the "
        "multi-ego experiment (default 1: Table I)",
    )
    sweep.add_argument(
        "--exchange",
        type=_exchanges,
        default=None,
        help="with --trucks > 1, how each truck predicts the others, comma separated, each "
        f"swept: {', '.join(TRUCK_PREDICTIONS)} (default {','.join(DEFAULT_EXCHANGES)})",
    )
    sweep.add_argument(
        "--workers", type=_integer(1), default=1, help="parallel episodes (default 1)"
    )
    sweep.add_argument("--backend", default="local", choices=("local", "ray"))
    sweep.add_argument("--address", default=None, help="Ray cluster address (backend ray)")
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
    for command in (run, sweep):
        command.add_argument(
            "--set",
            dest="settings",
            type=_setting,
            action="append",
            default=[],
            metavar="SECTION.FIELD=VALUE",
            help="a tuning setting, repeatable (sections: "
            + ", ".join((*SECTIONS, "cost"))
            + "; e.g. mpc.lateral_margin=0.8, idm.yield_law=switch, cost.speed=30)",
        )
    sweep.add_argument(
        "--no-record-command",
        dest="record_command",
        action="store_false",
        help="leave the command line out of summary.json",
    )
    sweep.set_defaults(handler=_evaluate)

    ablation = commands.add_parser(
        "ablation", help="the paired sweep under one changed choice at a time (resumable)"
    )
    ablation.add_argument(
        "--scenarios", type=_integer(1), default=50, help="scenario seeds (default 50)"
    )
    ablation.add_argument(
        "--sigmas",
        type=_numbers,
        default=[0.1, 0.5],
        help="predictor noise, m/s^2, comma separated (default 0.1,0.5)",
    )
    ablation.add_argument(
        "--variants",
        type=_name_list([v.name for v in VARIANTS], "variant"),
        default=[v.name for v in VARIANTS],
        help="comma separated, some of " + ", ".join(v.name for v in VARIANTS) + " (default all)",
    )
    ablation.add_argument(
        "--workers", type=_integer(1), default=1, help="parallel episodes (default 1)"
    )
    ablation.add_argument(
        "--out", default="results/ablation", help="output folder (default results/ablation/)"
    )
    ablation.add_argument(
        "--overwrite", action="store_true", help="discard what --out holds and start afresh"
    )
    ablation.set_defaults(handler=_ablation)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Parse ``argv`` (default ``sys.argv[1:]``), check the arguments, run; the exit code."""
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    # the first run on a machine compiles the MPC's functions for a minute or two: say so
    logging.getLogger("policies.mpc.codegen").setLevel(logging.INFO)
    parser = build_parser()
    argv = list(sys.argv[1:] if argv is None else argv)
    args = parser.parse_args(argv)
    args.argv = argv
    try:
        command = args.handler(args)
    except UsageError as error:
        print(f"marl-highway: error: {error}", file=sys.stderr)
        return 2
    try:
        return command()
    except UsageError as error:  # an argument only the run could check (--out's settings)
        print(f"marl-highway: error: {error}", file=sys.stderr)
        return 2
    except Exception as error:
        if args.debug:
            traceback.print_exc()
        else:
            logging.getLogger(__name__).debug("internal error", exc_info=True)
        hint = "" if args.debug else " (rerun with --debug for the traceback)"
        print(
            f"marl-highway: internal error: {type(error).__name__}: {error}{hint}",
            file=sys.stderr,
        )
        return 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
