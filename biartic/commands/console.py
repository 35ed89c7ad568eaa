"""`biartic console`: the operator console of one rig, in the browser (console/app.py).

    biartic console [--rig NAME] [--config RIG.toml] [--connect ENDPOINT]...
                    [--host 127.0.0.1] [--port 8080] [--operator-pin PIN] [--window SECONDS]
                    [--tls-certificate PEM --tls-key KEY] [--insecure-http]
                    [--zenoh-config FILE.json5]

Bound to 127.0.0.1 by default, where every browser is an operator. On another interface
observers can watch and only a browser that entered the operator PIN can control. Beyond
loopback the page is served over HTTPS with the config's `[console] tls_certificate` and
`tls_key` (or the flags'; named on the command line they ask for HTTPS on loopback too),
and without a certificate the console refuses to start unless `--insecure-http` accepts a
clear-text PIN (console/https_proxy.py). On a lab network the bus is the lab's Zenoh
configuration (`--zenoh-config DIR/operator.json5` or `observer.json5`).
Dataflow position: entry point of the console process.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
from pathlib import Path
from types import FrameType
from typing import TYPE_CHECKING

import zenoh

from biartic.commands.arguments import Subparsers, add_zenoh_config_argument, finite_float
from contract.bus import DEFAULT_ENDPOINT, DEFAULT_RIG, check_rig_name
from contract.bus_files import load_zenoh_config_file

if TYPE_CHECKING:
    from console.console_config import ConsoleConfig
    from console.https_proxy import TlsFiles


def register(subparsers: Subparsers) -> None:
    parser = subparsers.add_parser("console", help="the operator console of a rig, in the browser")
    parser.add_argument("--rig", default=None, help=f"rig name (default {DEFAULT_RIG})")
    parser.add_argument(
        "--config",
        type=Path,
        metavar="RIG.toml",
        help="the rig's config file: its name and [console] operator_pin",
    )
    parser.add_argument(
        "--connect", action="append", metavar="ENDPOINT",
        help=f"Zenoh endpoint of the server or a router (default {DEFAULT_ENDPOINT}); repeatable",
    )  # fmt: skip
    add_zenoh_config_argument(parser, "--connect (operator.json5 or observer.json5)")
    parser.add_argument("--host", default="127.0.0.1", help="interface to serve the page on")
    parser.add_argument("--port", type=int, default=8080, help="port of the page (default 8080)")
    parser.add_argument("--operator-pin", help="PIN that unlocks the controls off 127.0.0.1")
    parser.add_argument(
        "--tls-certificate",
        type=Path,
        metavar="PEM",
        help="serve HTTPS with this certificate chain (also on loopback); with --tls-key",
    )
    parser.add_argument("--tls-key", type=Path, metavar="KEY", help="the certificate's key")
    parser.add_argument(
        "--insecure-http",
        action="store_true",
        help="beyond loopback without a certificate: serve the PIN in clear text anyway",
    )
    parser.add_argument(
        "--window",
        type=finite_float,
        default=5.0,
        metavar="SECONDS",
        help="plot window (default 5 s)",
    )
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from console.app import Console, ConsoleOptions  # noqa: PLC0415 (viser loads only here)
    from console.console_config import (  # noqa: PLC0415
        ConsoleConfig,
        ConsoleConfigError,
        load_console_config,
    )
    from console.https_proxy import ConsoleServingError  # noqa: PLC0415

    try:
        config = ConsoleConfig() if args.config is None else load_console_config(args.config)
    except ConsoleConfigError as error:
        print(f"biartic console: error: {error}", file=sys.stderr)
        return 2
    args.rig = args.rig or config.rig  # the command line wins over the file
    args.operator_pin = args.operator_pin or config.operator_pin
    try:
        check_rig_name(args.rig)
        if not 1 <= args.port <= 65535:
            raise ValueError(f"--port {args.port} is not a port number")
        if not 1.0 <= args.window <= 60.0:
            raise ValueError(f"--window {args.window:g} must be within [1, 60] s")
        if args.operator_pin is not None and len(args.operator_pin) < 4:
            raise ValueError("--operator-pin must have at least 4 characters")
        tls, tls_asked = _tls_files(args, config)
        if args.zenoh_config is not None:
            if args.connect:
                raise ValueError("--connect and --zenoh-config: the file names the endpoints")
            load_zenoh_config_file(args.zenoh_config)  # a bad file fails here, naming itself
    except ValueError as error:
        print(f"biartic console: error: {error}", file=sys.stderr)
        return 2
    options = ConsoleOptions(
        rig=args.rig,
        connect=tuple(args.connect or (DEFAULT_ENDPOINT,)),
        zenoh_config_file=args.zenoh_config,
        host=args.host,
        port=args.port,
        operator_pin=args.operator_pin,
        window_s=args.window,
        tls=tls,
        tls_asked=tls_asked,
        insecure_http=args.insecure_http,
        unlock_token_lifetime_s=config.unlock_token_lifetime_s,
    )
    try:
        console = Console(options)
    except ConsoleServingError as error:
        print(f"biartic console: error: {error}", file=sys.stderr)
        return 2
    except (OSError, zenoh.ZError) as error:
        print(f"biartic console: error: {error}", file=sys.stderr)
        return 1
    stop = threading.Event()

    def on_signal(signum: int, frame: FrameType | None) -> None:
        stop.set()
        console.stop()

    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, on_signal)
    role = "" if not console.rig.observer else ", an observer's certificate: watch and E-STOP"
    print(f"biartic console: {console.url} (rig {args.rig!r}{role})", file=sys.stderr, flush=True)
    try:
        console.run()
    finally:
        console.close()
    return 0


def _tls_files(args: argparse.Namespace, config: ConsoleConfig) -> tuple[TlsFiles | None, bool]:
    """The certificate and key, and whether the command line named them (which asks for
    HTTPS on loopback too); the flags win over the config. ValueError for half a pair."""
    from console.https_proxy import TlsFiles  # noqa: PLC0415

    if (args.tls_certificate is None) != (args.tls_key is None):
        raise ValueError("--tls-certificate and --tls-key go together")
    if args.tls_certificate is not None:
        for flag, path in (
            ("--tls-certificate", args.tls_certificate),
            ("--tls-key", args.tls_key),
        ):
            if not path.is_file():
                raise ValueError(f"{flag} {path} is not a file")
        return TlsFiles(args.tls_certificate.resolve(), args.tls_key.resolve()), True
    if config.tls_certificate is not None and config.tls_key is not None:
        return TlsFiles(config.tls_certificate, config.tls_key), False
    return None, False
