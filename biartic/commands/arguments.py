"""What the subcommands' parsers share: the parser class and numbers that must be finite.

argparse reports a type's ArgumentTypeError as "argument --name: message" with exit
status 2, so a NaN or an infinity fails at parse time, naming the argument.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import NoReturn, TypeAlias


class OneLineErrorParser(argparse.ArgumentParser):
    """Usage errors as one line naming the argument, without the usage block; exit 2."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


Subparsers: TypeAlias = "argparse._SubParsersAction[OneLineErrorParser]"
"""What `add_subparsers` returns; not subscriptable at run time, hence the string."""


def finite_float(text: str) -> float:
    """A float that is neither NaN nor infinite."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"{text!r} is not a finite number")
    return value


def whole_number(text: str) -> int:
    """A base-10 integer."""
    try:
        return int(text, 10)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None


def add_device_params_argument(parser: argparse.ArgumentParser, instead_of: str) -> None:
    """`--device-params FILE`: a lab's own device parameters (drivers/params/
    device_params_file.py) to design the controllers from; `instead_of` says what it
    replaces for this command."""
    parser.add_argument(
        "--device-params",
        type=Path,
        metavar="FILE",
        help="device parameters to design the controllers from (a file of biartic identify) "
        f"instead of {instead_of}",
    )


def add_zenoh_config_argument(parser: argparse.ArgumentParser, instead_of: str) -> None:
    """`--zenoh-config FILE`: a lab's Zenoh configuration (`biartic lab init` writes
    operator.json5, observer.json5, rig.json5), used as it is, instead of `instead_of`."""
    parser.add_argument(
        "--zenoh-config",
        type=Path,
        metavar="FILE.json5",
        help=f"a Zenoh configuration file (biartic lab init) instead of {instead_of}",
    )
