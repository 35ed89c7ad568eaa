"""`biartic recover FILE [--out FILE]`: a whole, indexed copy of a session file cut short.

Dataflow position: entry point; the work is recordings/recover.py.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from biartic.commands.arguments import Subparsers


def register(subparsers: Subparsers) -> None:
    parser = subparsers.add_parser(
        "recover", help="rewrite a session file whose writer died into a whole one"
    )
    parser.add_argument("file", type=Path, metavar="FILE")
    parser.add_argument("--out", type=Path, default=None, help="default: FILE.recovered.mcap")
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from recordings.recover import recover  # noqa: PLC0415
    from recordings.session_reader import SessionFileError  # noqa: PLC0415

    try:
        result = recover(args.file, args.out)
    except SessionFileError as error:
        print(f"biartic recover: error: {error}", file=sys.stderr)
        return 2
    how = f"the original ends early: {result.cut}" if result.cut else "the original was whole"
    print(f"biartic recover: {result.messages} messages to {result.path} ({how})")
    return 0
