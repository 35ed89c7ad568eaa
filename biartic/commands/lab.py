"""`biartic lab init`: a lab's certificates and configurations in one command (lab/lab_init.py).

    biartic lab init DIR --router-address ADDR... [--rig NAME]... [--console-address ADDR]
                         [--port 7447]

Then: `biartic router --config DIR/router.toml` on the router's machine,
`biartic up --config DIR/rig.toml --record` on the control PC, and
`biartic console --zenoh-config DIR/operator.json5` elsewhere (docs/lab-network.md).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from biartic.commands.arguments import Subparsers, whole_number


def register(subparsers: Subparsers) -> None:
    parser = subparsers.add_parser("lab", help="set up a lab network: certificates and configs")
    actions = parser.add_subparsers(title="actions", metavar="ACTION", required=True)
    init = actions.add_parser("init", help="write a lab's CA, certificates and configurations")
    init.add_argument(
        "directory", type=Path, metavar="DIR", help="where to write (a new directory)"
    )
    init.add_argument(
        "--router-address", required=True, action="append", metavar="ADDR",
        help="the router's IP address or host name, as the lab's machines reach it; "
        "repeatable for a router on several networks (clients try them in order)",
    )  # fmt: skip
    init.add_argument(
        "--rig", action="append", metavar="NAME", help="a rig's name (default: demo); repeatable"
    )
    init.add_argument(
        "--console-address", metavar="ADDR",
        help="where browsers reach the rig's console (default: the router's address)",
    )  # fmt: skip
    init.add_argument("--port", type=whole_number, default=7447, help="the router's port (7447)")
    init.set_defaults(run=run_init)


def run_init(args: argparse.Namespace) -> int:
    from lab.lab_init import LabInitError, LabPlan, init_lab  # noqa: PLC0415

    try:
        plan = LabPlan(
            directory=args.directory,
            router_addresses=tuple(args.router_address),
            rigs=tuple(args.rig or ("demo",)),
            console_address=args.console_address,
            port=args.port,
        )
        written = init_lab(plan)
    except (LabInitError, ValueError, OSError) as error:
        print(f"biartic lab init: error: {error}", file=sys.stderr)
        return 2
    directory = args.directory
    print(f"biartic lab init: {len(written)} files in {directory.resolve()}")
    first = plan.rig_file_stem(plan.rigs[0])
    print(f"  router:       biartic router --config {directory / 'router.toml'}")
    console_host = plan.console_address or plan.router_address
    print(
        f"  control PC:   biartic up --config {directory / f'{first}.toml'} --record "
        f"--host {console_host}"
    )
    print(f"  operator:     biartic console --zenoh-config {directory / 'operator.json5'}")
    print(f"  observer:     biartic console --zenoh-config {directory / 'observer.json5'}")
    print("  keep private/ and the .json5 files secret: they hold private keys")
    return 0
