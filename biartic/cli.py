"""The `biartic` command line: `design`, `simulate`, `report`, `server`, `console`, `up`,
`record`, `recover`, `replay`, `schema`, `emulate`, `identify`, `router` and `lab`.

Dataflow position: the outermost entry point; each subcommand lives in
`biartic.commands` and returns the process's exit status. Argument errors exit with
status 2 and one line naming the argument; the subparsers share the parser class.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from collections.abc import Callable

from biartic.commands.arguments import OneLineErrorParser

Command = Callable[[argparse.Namespace], int]

COMMANDS = (
    "design", "simulate", "report", "server", "console", "up", "record", "recover", "replay",
    "schema", "emulate", "identify", "router", "lab",
)  # fmt: skip
"""Each lives in biartic.commands.<name> and has `register(subparsers)`."""


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """Every command's parser, or only the one named: a command imports only what it
    uses (the controller design alone takes seconds to import)."""
    parser = OneLineErrorParser(
        prog="biartic",
        description="Lab software for a biarticular transtibial prosthesis.",
    )
    subparsers = parser.add_subparsers(title="commands", metavar="COMMAND", required=True)
    for name in COMMANDS if only not in COMMANDS else (only,):
        importlib.import_module(f"biartic.commands.{name}").register(subparsers)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run one subcommand; argv defaults to sys.argv[1:]. Returns the exit status."""
    given = sys.argv[1:] if argv is None else argv
    parser = build_parser(given[0] if given else None)
    try:
        args = parser.parse_args(argv)
        command: Command = args.run
        return command(args)
    except SystemExit as stop:  # argparse's usage errors (2) and --help (0)
        if stop.code is None or isinstance(stop.code, int):
            return stop.code or 0
        return 1
    except BrokenPipeError:  # `biartic schema | head`: the reader has what it wanted
        _silence_stdout()
        return 0


def _silence_stdout() -> None:
    """Point stdout at /dev/null, so the interpreter's final flush finds no broken pipe."""
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, sys.stdout.fileno())
    os.close(devnull)
