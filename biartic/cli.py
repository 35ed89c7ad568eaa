"""The `biartic` command line: `design`, `simulate`, `report`, `server`, `console`, `up`,
`record`, `recover` and `replay`.

Dataflow position: the outermost entry point; each subcommand lives in
`biartic.commands` and returns the process's exit status. Argument errors exit with
status 2 and one line naming the argument; the subparsers share the parser class.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable

from biartic.commands import (
    console,
    design,
    record,
    recover,
    replay,
    report,
    server,
    simulate,
    up,
)
from biartic.commands.arguments import OneLineErrorParser

Command = Callable[[argparse.Namespace], int]


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineErrorParser(
        prog="biartic",
        description="Lab software for a biarticular transtibial prosthesis.",
    )
    subparsers = parser.add_subparsers(title="commands", metavar="COMMAND", required=True)
    design.register(subparsers)
    simulate.register(subparsers)
    report.register(subparsers)
    server.register(subparsers)
    console.register(subparsers)
    up.register(subparsers)
    replay.register(subparsers)
    record.register(subparsers)
    recover.register(subparsers)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run one subcommand; argv defaults to sys.argv[1:]. Returns the exit status."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
        command: Command = args.run
        return command(args)
    except SystemExit as stop:  # argparse's usage errors (2) and --help (0)
        if stop.code is None or isinstance(stop.code, int):
            return stop.code or 0
        return 1
