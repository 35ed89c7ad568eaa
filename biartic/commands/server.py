"""`biartic server`: the control server of one rig on the bus (server/app.py).

    biartic server [--sim | --config RIG.toml] [--rig NAME] [--listen ENDPOINT]...
                   [--connect ENDPOINT]... [--zenoh-config FILE.json5]
                   [--deadman SECONDS] [--stall-limit SECONDS]
                   [--no-realtime]
                   [--design-cache DIR] [--device-params FILE]

The default is the embedded one: the simulated rig, Zenoh in peer mode listening on
tcp/127.0.0.1:7447, no router. On a lab network the Zenoh configuration is a file
(`--zenoh-config`, or the config's `[bus] zenoh_config`; `biartic lab init` writes it):
loopback for the console and recorder beside it, TLS to the lab's router.
`--device-params` names a lab's own device-parameter file
(drivers/params/device_params_file.py) in place of the config's `[devices] params`.
A config or device-parameter file's errors name the file and the field and exit with
status 2. Dataflow position: entry point of the server process.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
from pathlib import Path

import zenoh

from biartic.commands.arguments import (
    Subparsers,
    add_device_params_argument,
    add_zenoh_config_argument,
    finite_float,
)
from contract.bus import DEFAULT_ENDPOINT, check_rig_name
from contract.bus_files import check_endpoint_stays_safe, load_zenoh_config_file, rig_bus_file
from drivers.backends import load_device_params
from server.app import ControlServer, LoopProcessError, ServerOptions
from server.rig_config import RigConfigError, load_rig_config
from server.rig_spec import RigSpec


def register(subparsers: Subparsers) -> None:
    parser = subparsers.add_parser("server", help="run the control server of a rig on the bus")
    source = parser.add_mutually_exclusive_group()
    source.add_argument("--sim", action="store_true", help="the simulated rig (the default)")
    source.add_argument("--config", type=Path, metavar="RIG.toml", help="a rig config file")
    parser.add_argument("--rig", help="rig name, the <rig> of biartic/<rig>/ (default: demo)")
    parser.add_argument(
        "--listen",
        action="append",
        metavar="ENDPOINT",
        help=f"Zenoh endpoint to listen on (default {DEFAULT_ENDPOINT}); repeatable",
    )
    parser.add_argument(
        "--connect",
        action="append",
        metavar="ENDPOINT",
        default=[],
        help="Zenoh endpoint (peer or router) to connect to; repeatable",
    )
    add_zenoh_config_argument(parser, "the config's [bus] zenoh_config, or the endpoints")
    parser.add_argument(
        "--deadman",
        type=finite_float,
        metavar="SECONDS",
        help="fault when every console's heartbeat has been gone this long",
    )
    parser.add_argument(
        "--stall-limit",
        type=finite_float,
        metavar="SECONDS",
        help="one wake-up this late while running latches overruns (default 0.02; "
        "[safety] stall_limit_s)",
    )
    parser.add_argument(
        "--no-realtime",
        action="store_true",
        help="do not ask for SCHED_FIFO, a pinned CPU, locked memory",
    )
    parser.add_argument("--cpu", type=int, help="CPU to pin the loop to (default: the last)")
    parser.add_argument(
        "--design-cache",
        type=Path,
        metavar="DIR",
        help="where controller designs are kept (default $XDG_CACHE_HOME/biartic/designs)",
    )
    add_device_params_argument(parser, "the config's [devices] params or the nominal ones")
    parser.set_defaults(run=run)


def server_options(args: argparse.Namespace) -> ServerOptions:
    """The options from the arguments; raises RigConfigError or ValueError."""
    spec = load_rig_config(args.config) if args.config is not None else RigSpec(drivers="sim")
    if args.rig is not None:
        spec = dataclasses.replace(spec, rig=check_rig_name(args.rig))
    if args.deadman is not None:
        if args.deadman <= 0.0:
            raise ValueError(f"--deadman {args.deadman:g} must be positive")
        spec = dataclasses.replace(
            spec, limits=dataclasses.replace(spec.limits, deadman_timeout_s=args.deadman)
        )
    if args.stall_limit is not None:
        if args.stall_limit <= 0.0:
            raise ValueError(f"--stall-limit {args.stall_limit:g} must be positive")
        spec = dataclasses.replace(
            spec, limits=dataclasses.replace(spec.limits, stall_limit_s=args.stall_limit)
        )
    if args.no_realtime:
        spec = dataclasses.replace(spec, realtime=False)
    if args.cpu is not None:
        if args.cpu not in os.sched_getaffinity(0):
            raise ValueError(f"--cpu {args.cpu} is not one of this process's CPUs")
        spec = dataclasses.replace(spec, cpu=args.cpu)
    if args.design_cache is not None:
        spec = dataclasses.replace(spec, design_cache=args.design_cache.resolve())
    if args.device_params is not None:
        device_params_file = args.device_params.resolve()
        load_device_params(device_params_file)  # a bad file fails here, not in the loop
        spec = dataclasses.replace(spec, device_params_file=device_params_file)
    return _with_bus(args, spec)


def _with_bus(args: argparse.Namespace, spec: RigSpec) -> ServerOptions:
    """The bus of the options: the lab's Zenoh configuration file, or the endpoints."""
    config_file = args.zenoh_config or (rig_bus_file(args.config) if args.config else None)
    if config_file is not None:
        if args.listen or args.connect:
            raise ValueError(
                f"--listen/--connect and the Zenoh configuration {config_file}: the file "
                "names the endpoints"
            )
        load_zenoh_config_file(config_file)  # a bad file fails here, naming itself
        return ServerOptions(spec=spec, listen=(), zenoh_config_file=config_file)
    listen = tuple(args.listen) if args.listen else (DEFAULT_ENDPOINT,)
    for endpoint in (*listen, *args.connect):
        check_endpoint_stays_safe(endpoint)  # clear text beyond loopback: refused here
    return ServerOptions(spec=spec, listen=listen, connect=tuple(args.connect))


def run(args: argparse.Namespace) -> int:
    try:
        options = server_options(args)
    except (RigConfigError, ValueError) as error:  # BusConfigError too
        print(f"biartic server: error: {error}", file=sys.stderr)
        return 2
    try:
        return ControlServer(options).run()
    except LoopProcessError as error:
        print(f"biartic server: error: {error}", file=sys.stderr)
        return 1
    except zenoh.ZError as error:  # e.g. the listen endpoint is taken by another server
        endpoints = ", ".join(options.listen) or str(options.zenoh_config_file)
        print(
            f"biartic server: error: cannot open the bus on {endpoints}: {error}", file=sys.stderr
        )
        return 1
