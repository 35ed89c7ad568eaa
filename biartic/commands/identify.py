"""`biartic identify`: device parameters from the identification experiments of a recording.

    biartic identify FILE.mcap [--out DEVICE.toml]
    biartic identify --experiment NAME|all [--rig NAME] [--connect ENDPOINT]...
                     [--amplitude X] [--record-dir DIR] [--out DEVICE.toml]
    biartic identify --rig-type testrobot [--seed N] [--json]

Reads the session file, fits the last run of each experiment in it (ankle-steps,
bowden-steps, cable-spring; identification/ and docs/identification.md) and writes the
device-parameter file (default `<FILE stem>.device-params.toml` next to FILE), and
beside it the figures and the text report. stdout carries a short summary and the paths
written. A missing, foreign or corrupt file exits 2 (like the other commands' argument
errors); a recording the identification cannot use (no experiment, one cut short, too
few steps, a failed or non-physical fit) exits 1 with one line naming the experiment and
the problem. The live mode runs the experiments on a rig's server first, records them
(biartic/commands/identify_live.py) and then fits that recording the same way.
`--rig-type testrobot` runs the hip test robot's experiments of Richter et al. sec. 4 in
simulation and fits them (biartic/commands/identify_testrobot.py).
Dataflow position: entry point at the end of an identification session.
"""

from __future__ import annotations

import argparse
import sys
from datetime import UTC, datetime
from pathlib import Path

import zenoh

from biartic.commands.arguments import Subparsers, whole_number
from contract.bus import DEFAULT_ENDPOINT, DEFAULT_RIG, check_rig_name
from identification.errors import IdentificationError
from identification.identify import identify_session
from identification.outputs import default_device_file, write_outputs
from identification.report_text import summary_lines
from recordings.session_reader import SessionFileError, read_session

PROG = "biartic identify"
RIG_TYPES = ("bypass", "testrobot")
DEFAULT_RECORD_DIR = Path("sessions")


def register(subparsers: Subparsers) -> None:
    parser = subparsers.add_parser(
        "identify",
        help="device parameters from a recording's identification experiments",
        description="Fit the motors (current steps) and the Bowden cable's spring (force "
        "triangles) of a session file (.mcap) and write the device-parameter file, figures "
        "and a report.",
    )
    parser.add_argument("file", type=Path, nargs="?", metavar="FILE", help="a session file (.mcap)")
    parser.add_argument(
        "--experiment",
        metavar="NAME",
        help="run this experiment (ankle-steps, bowden-steps, cable-spring, or all) on a "
        "live rig, record it and fit it, instead of reading FILE",
    )
    parser.add_argument("--rig", default=DEFAULT_RIG, help=f"rig name (default {DEFAULT_RIG})")
    parser.add_argument(
        "--connect", action="append", metavar="ENDPOINT",
        help=f"Zenoh endpoint of the server or a router (default {DEFAULT_ENDPOINT}); repeatable",
    )  # fmt: skip
    parser.add_argument(
        "--amplitude",
        type=float,
        help="the experiments' amplitude (A of the largest step, N of the peak force); "
        "default: each experiment's own; the server refuses one beyond its limit",
    )
    parser.add_argument(
        "--record-dir",
        type=Path,
        default=DEFAULT_RECORD_DIR,
        metavar="DIR",
        help=f"where the live mode's recording goes (default {DEFAULT_RECORD_DIR}/)",
    )
    parser.add_argument(
        "--out",
        type=Path,
        metavar="TOML",
        help="the device-parameter file (default: <FILE stem>.device-params.toml next to "
        "FILE); figures and report go beside it",
    )
    parser.add_argument(
        "--rig-type",
        choices=RIG_TYPES,
        default=RIG_TYPES[0],
        help="testrobot: run sec. 4 of Richter et al. 2014 on the simulated hip test robot "
        "(biartic/commands/identify_testrobot.py) instead of fitting the bypass rig",
    )
    parser.add_argument(
        "--seed",
        type=whole_number,
        default=1,
        help="with --rig-type testrobot: the seed of the robot's perturbed parameters and "
        "of its load cell's noise (default 1)",
    )
    parser.add_argument(
        "--json",
        action="store_true",
        help="with --rig-type testrobot: print one JSON object instead of the table",
    )
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    if args.rig_type == "testrobot":
        from biartic.commands import identify_testrobot  # noqa: PLC0415 (the simulator)

        return identify_testrobot.run(args)
    if args.json or args.seed != 1:
        option = "--json" if args.json else "--seed"
        print(f"{PROG}: error: {option} is only for --rig-type testrobot", file=sys.stderr)
        return 2
    if (args.file is None) == (args.experiment is None):
        print(f"{PROG}: error: give either FILE or --experiment NAME|all", file=sys.stderr)
        return 2
    if args.file is not None:
        return identify_file(args.file, args.out, datetime.now(UTC))
    return identify_live(args)


def identify_live(args: argparse.Namespace) -> int:
    """The live mode: run, record, then fit the recording; the exit status."""
    from biartic.commands.identify_live import (  # noqa: PLC0415
        LiveIdentification,
        LiveRunError,
        confirm_on_terminal,
        experiments_of,
    )

    try:
        check_rig_name(args.rig)
        names = experiments_of(args.experiment)
    except ValueError as error:
        print(f"{PROG}: error: {error}", file=sys.stderr)
        return 2
    connect = tuple(args.connect or (DEFAULT_ENDPOINT,))

    def say(line: str) -> None:
        print(line, flush=True)

    try:
        live = LiveIdentification(args.rig, connect, args.record_dir, confirm_on_terminal, say)
    except zenoh.ZError as error:
        print(f"{PROG}: error: {error}", file=sys.stderr)
        return 1
    try:
        recording = live.run(names, args.amplitude)
    except LiveRunError as error:
        print(f"{PROG}: error: {error}", file=sys.stderr)
        return 1
    finally:
        live.close()
    say(f"recorded {recording}")
    return identify_file(recording, args.out, datetime.now(UTC))


def identify_file(path: Path, out: Path | None, identified_at: datetime) -> int:
    """The file mode: identify a recording and write the outputs; the exit status."""
    try:
        session = read_session(path)
    except SessionFileError as error:
        print(f"{PROG}: error: {error}", file=sys.stderr)
        return 2
    if not session.complete:
        print(f"{PROG}: warning: {path}: {session.problem}", file=sys.stderr)
    try:
        ident = identify_session(session)
    except IdentificationError as error:
        print(f"{PROG}: error: {error}", file=sys.stderr)
        return 1
    device_file = default_device_file(path) if out is None else out
    try:
        written = write_outputs(ident, path, device_file, identified_at)
    except OSError as error:
        print(f"{PROG}: error: cannot write {device_file}: {error}", file=sys.stderr)
        return 1
    print("\n".join(summary_lines(ident)))
    print("wrote:")
    print("\n".join(f"  {p}" for p in written))
    return 0
