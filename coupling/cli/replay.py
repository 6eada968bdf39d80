"""``marl-highway replay``: a recording replayed around a planning truck
(``coupling.replay``; ``docs/recorded.md``)."""

from __future__ import annotations

import argparse
import json
from collections.abc import Callable

import marl_highway
from coupling.cli.arguments import (
    UsageError,
    add_truck_choice,
    check_file,
    non_negative_number,
    read_recording_argument,
)
from coupling.predictors import DEFAULT_SIGMA


def _replay(args: argparse.Namespace) -> Callable[[], int]:
    from coupling.recorded import truck_column
    from coupling.replay import REPLAY_CONTROLLERS, replay, replay_span

    if args.controller not in REPLAY_CONTROLLERS:
        raise UsageError(
            f"argument --controller: {args.controller!r} is not allowed; expected one of "
            f"{', '.join(REPLAY_CONTROLLERS)}"
        )
    if args.gif is not None:
        check_file("--gif", args.gif)
    config = marl_highway.make_config()
    # refused before anything runs or is written: a bad file, column, value, map or truck
    recording = read_recording_argument(args)
    try:
        replay_span(recording.resampled(config.dt), truck_column(recording, args.vehicle))
    except ValueError as error:
        raise UsageError(f"argument --vehicle: {error}") from None

    def run() -> int:
        from marl_highway.frames import save_gif

        result = replay(
            args.recording,
            config,
            args.controller,
            args.vehicle,
            args.window,
            sigma=args.sigma,
            lanelet_map=args.map,
            recording=recording,
            record_frames=args.gif is not None,
        )
        if args.gif is not None:
            save_gif(result.frames, args.gif, fps=1.0 / config.dt)
        figures = result.as_dict()
        if args.json:
            print(json.dumps(figures))
            return 0
        print(
            f"{figures['controller']} as vehicle {figures['vehicle']} of {figures['recording']}"
            f" over {figures['window_s'][0]:.1f}-{figures['window_s'][1]:.1f} s: "
            f"{figures['outcome']}; {len(result.takeovers)} vehicle(s) handed over, "
            f"largest replay error {figures['max_replay_error_m']:.3f} m"
            + (f"; GIF written to {args.gif}" if args.gif else "")
        )
        return 0

    return run


def add_replay_command(commands: argparse._SubParsersAction) -> None:
    """The ``replay`` subcommand's arguments."""
    parser = commands.add_parser(
        "replay",
        help="replay a highD or exiD recording around a planning truck, the cars handing over to "
        "cooperative IDM where its deviation makes their logs unsafe",
    )
    parser.add_argument(
        "--recording", required=True, metavar="DIR/XX", help="the prefix of the three files"
    )
    parser.add_argument(
        "--controller",
        default="log",
        help="the truck: log (its recorded track) or a truck controller "
        "(pp-dmpc, dc-mpc, mpc, keep-lane, ...)",
    )
    add_truck_choice(parser)
    parser.add_argument(
        "--sigma",
        type=non_negative_number,
        default=DEFAULT_SIGMA,
        help="the model predictor's noise, m/s^2",
    )
    parser.add_argument("--gif", default=None, help="write the replay to this GIF file")
    parser.add_argument("--json", action="store_true", help="print one JSON object instead")
    parser.set_defaults(handler=_replay)
