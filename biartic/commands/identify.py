"""`biartic identify`: device parameters from the identification experiments of a recording.

    biartic identify FILE.mcap [--out DEVICE.toml]

Reads the session file, fits the last run of each experiment in it (ankle-steps,
bowden-steps, cable-spring; identification/ and docs/identification.md) and writes the
device-parameter file (default `<FILE stem>.device-params.toml` next to FILE), and
beside it the figures and the text report. stdout carries a short summary and the paths
written. A missing, foreign or corrupt file exits 2 (like the other commands' argument
errors); a recording the identification cannot use (no experiment, one cut short, too
few steps, a failed or non-physical fit) exits 1 with one line naming the experiment and
the problem.
Dataflow position: entry point at the end of an identification session.
"""

from __future__ import annotations

import argparse
import sys
from datetime import UTC, datetime
from pathlib import Path

from biartic.commands.arguments import Subparsers
from identification.errors import IdentificationError
from identification.identify import identify_session
from identification.outputs import default_device_file, write_outputs
from identification.report_text import summary_lines
from recordings.session_reader import SessionFileError, read_session

PROG = "biartic identify"


def register(subparsers: Subparsers) -> None:
    parser = subparsers.add_parser(
        "identify",
        help="device parameters from a recording's identification experiments",
        description="Fit the motors (current steps) and the Bowden cable's spring (force "
        "triangles) of a session file (.mcap) and write the device-parameter file, figures "
        "and a report.",
    )
    parser.add_argument("file", type=Path, metavar="FILE", help="a session file (.mcap)")
    parser.add_argument(
        "--out",
        type=Path,
        metavar="TOML",
        help="the device-parameter file (default: <FILE stem>.device-params.toml next to "
        "FILE); figures and report go beside it",
    )
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    # A live mode (--rig NAME --experiment NAME|all) would run the experiments on the
    # rig, record them to a file and hand that file to identify_file.
    return identify_file(args.file, args.out, datetime.now(UTC))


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
