"""`biartic replay`: a session file played back on the bus as a rig of its own.

    biartic replay FILE [--speed 1.0] [--rig replay] [--connect ENDPOINT]...
                   [--listen ENDPOINT]... [--paused] [--exit-at-end]

Like a console it connects to tcp/127.0.0.1:7447 by default; with `--listen` (and no
`--connect`) it is the listener itself, for a bench where no server runs. The rig name
is `replay` unless `--rig` says otherwise, and a name that a live server holds is
refused. The samples go out as the file's rig type has them (a test robot's file as
RobotSample), and its status says that rig type. A missing, foreign or corrupt file
exits with status 2, a file cut short is replayed up to its cut with a warning. Ctrl-C
or SIGTERM ends it.
Dataflow position: entry point of the replay process (recordings/replay.py).
"""

from __future__ import annotations

import argparse
import signal
import sys
from pathlib import Path
from types import FrameType

import zenoh

from biartic.commands.arguments import Subparsers, finite_float
from contract.bus import ANY_LOOPBACK_PORT, DEFAULT_ENDPOINT, check_rig_name
from recordings.replay import DEFAULT_REPLAY_RIG, Replay, ReplayOptions, RigTakenError
from recordings.replay_clock import SPEED_MAX, SPEED_MIN
from recordings.replay_recording import Recording
from recordings.session_reader import read_session


def register(subparsers: Subparsers) -> None:
    parser = subparsers.add_parser("replay", help="play a session file back on the bus")
    parser.add_argument("file", type=Path, metavar="FILE", help="a session file (.mcap)")
    parser.add_argument(
        "--speed",
        type=finite_float,
        default=1.0,
        help=f"times real time, {SPEED_MIN:g} to {SPEED_MAX:g} (default 1)",
    )
    parser.add_argument(
        "--rig",
        default=DEFAULT_REPLAY_RIG,
        help=f"rig name to publish under, biartic/<rig>/ (default {DEFAULT_REPLAY_RIG})",
    )
    parser.add_argument(
        "--connect", action="append", metavar="ENDPOINT", default=[],
        help=f"Zenoh endpoint of the server or a router (default {DEFAULT_ENDPOINT} unless "
        "--listen is given); repeatable",
    )  # fmt: skip
    parser.add_argument(
        "--listen", action="append", metavar="ENDPOINT", default=[],
        help="Zenoh endpoint to listen on, when no server runs; repeatable",
    )  # fmt: skip
    parser.add_argument("--paused", action="store_true", help="start paused at the first sample")
    parser.add_argument(
        "--exit-at-end", action="store_true", help="exit at the end of the file (default: pause)"
    )
    parser.set_defaults(run=run)


def replay_options(args: argparse.Namespace) -> ReplayOptions:
    """The options from the arguments; raises ValueError naming the argument."""
    check_rig_name(args.rig)
    if not SPEED_MIN <= args.speed <= SPEED_MAX:
        raise ValueError(f"--speed {args.speed:g} must be within [{SPEED_MIN:g}, {SPEED_MAX:g}]")
    connect = args.connect or ([] if args.listen else [DEFAULT_ENDPOINT])
    return ReplayOptions(
        rig=args.rig,
        speed=args.speed,
        # a listener of its own lets consoles connected to a server reach it
        listen=tuple(args.listen) or (ANY_LOOPBACK_PORT,),
        connect=tuple(connect),
        paused=args.paused,
        exit_at_end=args.exit_at_end,
    )


def _log(line: str) -> None:
    print(f"biartic replay: {line}", file=sys.stderr, flush=True)


def run(args: argparse.Namespace) -> int:
    try:
        options = replay_options(args)
        session = read_session(args.file)
        recording = Recording(session)
    except ValueError as error:  # SessionFileError is one, naming the file
        _log(f"error: {error}")
        return 2
    if not session.complete:
        _log(
            f"warning: {args.file}: {session.problem}; replaying the {len(recording.samples)} "
            f"samples before the cut ({recording.duration_s:.3f} s)"
        )
    previous = {sig: signal.getsignal(sig) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        with Replay(recording, options, log=_log) as replay:

            def on_signal(signum: int, frame: FrameType | None) -> None:
                replay.stop()

            for sig in previous:
                signal.signal(sig, on_signal)
            endpoints = [f"listen {e}" for e in options.listen]
            endpoints += [f"connect {e}" for e in options.connect]
            _log(
                f"{args.file.name} (rig {recording.rig!r} of type {recording.rig_type!r}, "
                f"{recording.duration_s:.3f} s, "
                f"markers: {len(recording.markers)}) as rig {options.rig!r} at "
                f"{options.speed:g}x on {', '.join(endpoints)}; control on {replay.keys.replay}"
            )
            replay.run()
    except RigTakenError as error:
        _log(f"error: {error}")
        return 2
    except zenoh.ZError as error:  # e.g. the listen endpoint is taken
        _log(f"error: cannot open the bus: {error}")
        return 1
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    return 0
