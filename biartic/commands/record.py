"""`biartic record`: the recorder of one rig, writing its sessions to MCAP files.

    biartic record [--rig NAME] [--out DIR] [--connect ENDPOINT]... [--continuous]
                   [--not-armed] [--zenoh-config FILE.json5]

One file per session (from `start` to its stop or E-STOP; the test robot's homing is a
session too), of the rig's type (its status says it), or one for the whole run with
`--continuous`; `sessions/` under the working directory by default. Ctrl-C or
SIGTERM closes the open file (complete and indexed) and exits.
Dataflow position: entry point of the recorder process (recordings/recorder.py).
"""

from __future__ import annotations

import argparse
import signal
import sys
from pathlib import Path
from types import FrameType

import zenoh

from biartic.commands.arguments import Subparsers, add_zenoh_config_argument
from contract.bus import DEFAULT_ENDPOINT, DEFAULT_RIG, check_rig_name

DEFAULT_DIRECTORY = Path("sessions")


def register(subparsers: Subparsers) -> None:
    parser = subparsers.add_parser("record", help="record a rig's sessions to MCAP files")
    parser.add_argument("--rig", default=DEFAULT_RIG, help=f"rig name (default {DEFAULT_RIG})")
    parser.add_argument(
        "--out",
        type=Path,
        default=DEFAULT_DIRECTORY,
        metavar="DIR",
        help=f"directory of the session files (default {DEFAULT_DIRECTORY}/)",
    )
    parser.add_argument(
        "--connect", action="append", metavar="ENDPOINT",
        help=f"Zenoh endpoint of the server or a router (default {DEFAULT_ENDPOINT}); repeatable",
    )  # fmt: skip
    add_zenoh_config_argument(parser, "--connect")
    parser.add_argument(
        "--continuous", action="store_true", help="one file for the whole run, not per session"
    )
    parser.add_argument(
        "--not-armed",
        action="store_true",
        help="record nothing until the console's Record toggle (or the bus) switches it on",
    )
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from recordings.recorder import Recorder, RecorderOptions  # noqa: PLC0415

    try:
        check_rig_name(args.rig)
    except ValueError as error:
        print(f"biartic record: error: {error}", file=sys.stderr)
        return 2
    options = RecorderOptions(
        rig=args.rig,
        directory=args.out,
        connect=tuple(args.connect or (DEFAULT_ENDPOINT,)),
        continuous=args.continuous,
        armed=not args.not_armed,
        zenoh_config_file=args.zenoh_config,
    )
    if args.zenoh_config is not None and args.connect:
        print("biartic record: error: --connect and --zenoh-config: the file names the "
              "endpoints", file=sys.stderr)  # fmt: skip
        return 2
    try:
        recorder = Recorder(options)
    except (zenoh.ZError, ValueError) as error:  # BusConfigError names the file
        print(f"biartic record: error: {error}", file=sys.stderr)
        return 1

    def on_signal(signum: int, frame: FrameType | None) -> None:
        recorder.stop()

    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, on_signal)
    print(
        f"biartic record: rig {args.rig!r}, sessions in {args.out.resolve()}",
        file=sys.stderr,
        flush=True,
    )
    try:
        recorder.run()
    finally:
        recorder.close()
    return 0
