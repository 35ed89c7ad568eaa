"""`biartic router`: the lab's Zenoh router (lab/router.py).

    biartic router [--listen ENDPOINT]... [--config ROUTER.toml] [--print-zenoh-config]

Without a file: a local router on tcp/127.0.0.1:7447, no TLS, no access control. With
`--config DIR/router.toml` (`biartic lab init` writes it): TLS with client certificates
on every link, and the lab's access control; each refusal is printed and published on
the rig's `security` key. Ctrl-C or SIGTERM closes it. `--print-zenoh-config` prints
the same router as a Zenoh configuration for `zenohd -c FILE`, for a lab that runs the
Zenoh project's own router (it enforces the same access control; refusals stay in its
log).
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import threading
from pathlib import Path
from types import FrameType

import zenoh

from biartic.commands.arguments import Subparsers
from contract.bus import DEFAULT_ENDPOINT


def register(subparsers: Subparsers) -> None:
    parser = subparsers.add_parser("router", help="the lab's Zenoh router, with access control")
    parser.add_argument(
        "--listen", action="append", metavar="ENDPOINT",
        help=f"endpoint to listen on (default: the file's, or {DEFAULT_ENDPOINT}); repeatable",
    )  # fmt: skip
    parser.add_argument("--config", type=Path, metavar="ROUTER.toml", help="the lab's router file")
    parser.add_argument(
        "--print-zenoh-config",
        action="store_true",
        help="print the router's Zenoh configuration (JSON5, for zenohd -c FILE) and exit",
    )
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from lab.router import Router  # noqa: PLC0415
    from lab.router_config import load_router_config, local_router_config  # noqa: PLC0415

    listen = tuple(args.listen or ())
    try:
        if args.config is not None:
            config = load_router_config(args.config, listen)
        else:
            config = local_router_config(listen)
    except ValueError as error:
        print(f"biartic router: error: {error}", file=sys.stderr)
        return 2
    if args.print_zenoh_config:
        print(json.dumps(config.zenoh_json_tree(), indent=2))
        return 0
    stop = threading.Event()

    def on_signal(signum: int, frame: FrameType | None) -> None:
        stop.set()

    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, on_signal)
    try:
        router = Router(config)
    except zenoh.ZError as error:
        print(
            f"biartic router: error: cannot listen on {', '.join(config.listen)}: {error}",
            file=sys.stderr,
        )
        return 1
    with router:
        access = "access control on" if config.roles is not None else "no access control (local)"
        print(
            f"biartic router: listening on {', '.join(config.listen)}, {access}",
            file=sys.stderr,
            flush=True,
        )
        stop.wait()
    return 0
