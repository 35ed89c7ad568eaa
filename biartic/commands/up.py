"""`biartic up`: everything a lab bench needs, as separate processes, stopped together.

Starts the control server of the simulated rig (or of the rig a `--config` file
declares: its drivers, its name, its operator PIN) on the embedded default (Zenoh peer
on tcp/127.0.0.1:7447, no router), the operator console and, with `--record`, the
recorder; prints where to look; on Ctrl-C or SIGTERM stops each child with SIGTERM
(the server brings the rig to zero current first) and waits for it. `--headless`
leaves the console out; `--device-params FILE` is checked here and passed to the
server. A child that exits on its own stops the others.
Dataflow position: the outermost entry point of a bench session.
"""

from __future__ import annotations

import argparse
import signal
import subprocess
import sys
import threading
from pathlib import Path
from types import FrameType

from biartic.commands.arguments import Subparsers, add_device_params_argument, finite_float
from contract.bus import DEFAULT_ENDPOINT, DEFAULT_RIG, check_rig_name
from contract.bus_files import is_loopback_host, local_endpoint, rig_bus_file

_STOP_TIMEOUT_S = 5.0


def register(subparsers: Subparsers) -> None:
    parser = subparsers.add_parser(
        "up", help="start the simulated rig's server (and console) and stop them on Ctrl-C"
    )
    parser.add_argument("--headless", action="store_true", help="no browser console")
    parser.add_argument(
        "--config",
        type=Path,
        metavar="RIG.toml",
        help="a rig config file (its drivers, name and PIN) instead of the simulated rig",
    )
    parser.add_argument("--rig", help=f"rig name (default: the config's, or {DEFAULT_RIG})")
    parser.add_argument("--port", type=int, default=8080, help="console port (default 8080)")
    parser.add_argument(
        "--host",
        default="127.0.0.1",
        help="the console's interface (default 127.0.0.1; beyond loopback: HTTPS, PIN)",
    )
    parser.add_argument(
        "--endpoint",
        default=DEFAULT_ENDPOINT,
        help=f"the bus endpoint (default {DEFAULT_ENDPOINT})",
    )
    parser.add_argument(
        "--record", action="store_true", help="also start the recorder (biartic record)"
    )
    parser.add_argument(
        "--tls-certificate", type=Path, metavar="PEM", help="passed to the console: serve HTTPS"
    )
    parser.add_argument("--tls-key", type=Path, metavar="KEY", help="passed to the console")
    parser.add_argument(
        "--out",
        default="sessions",
        metavar="DIR",
        help="the recorder's directory (default sessions/)",
    )
    parser.add_argument(
        "--stall-limit",
        type=finite_float,
        metavar="SECONDS",
        help="passed to the server: one wake-up this late while running latches overruns",
    )
    add_device_params_argument(parser, "the config's [devices] params (passed to the server)")
    parser.set_defaults(run=run)


def children(args: argparse.Namespace) -> list[tuple[str, list[str]]]:
    """(name, argv) of each process `up` starts."""
    rig = rig_of(args)
    python = sys.executable
    if not 1 <= args.port <= 65535:
        raise ValueError(f"--port {args.port} is not a port number")
    bus = args.endpoint
    source = ["--config", str(args.config)] if args.config is not None else ["--sim"]
    lab_bus = rig_bus_file(args.config) if args.config is not None else None
    listen = ["--listen", bus]
    if lab_bus is not None:  # the server's own file: TLS to the router, loopback for us
        bus, listen = local_endpoint(lab_bus), []
    server = [python, "-m", "biartic", "server", *source, "--rig", rig, *listen]
    if args.stall_limit is not None:
        server += ["--stall-limit", repr(args.stall_limit)]
    if args.device_params is not None:
        from drivers.backends import load_device_params  # noqa: PLC0415 (only with the option)

        device_params_file = args.device_params.resolve()
        load_device_params(device_params_file)  # a bad file fails before anything starts
        server += ["--device-params", str(device_params_file)]
    plan = [("server", server)]
    if not args.headless:
        console = [python, "-m", "biartic", "console", "--rig", rig, "--port", str(args.port)]
        console += ["--host", args.host]
        if args.config is not None:  # the operator PIN is the config's
            console += ["--config", str(args.config)]
        tls = {"--tls-certificate": args.tls_certificate, "--tls-key": args.tls_key}
        for flag, path in tls.items():
            if path is not None:  # the console checks the pair
                console += [flag, str(path.resolve())]
        plan.append(("console", [*console, "--connect", bus]))
    if args.record:
        recorder = [python, "-m", "biartic", "record", "--rig", rig, "--out", args.out]
        plan.append(("recorder", [*recorder, "--connect", bus]))
    return plan


def rig_of(args: argparse.Namespace) -> str:
    """--rig, else the config file's rig name, else the default rig."""
    if args.rig is not None:
        return check_rig_name(args.rig)
    if args.config is None:
        return DEFAULT_RIG
    from server.rig_config import load_rig_config  # noqa: PLC0415 (only with --config)

    return load_rig_config(args.config).rig


def run(args: argparse.Namespace) -> int:
    try:
        plan = children(args)
        rig = rig_of(args)
    except ValueError as error:  # RigConfigError too: it names the file and the field
        print(f"biartic up: error: {error}", file=sys.stderr)
        return 2
    stop = threading.Event()

    def on_signal(signum: int, frame: FrameType | None) -> None:
        stop.set()

    previous = {sig: signal.signal(sig, on_signal) for sig in (signal.SIGINT, signal.SIGTERM)}
    processes: list[tuple[str, subprocess.Popen[bytes]]] = []
    source = f"from {args.config}" if args.config is not None else "simulated"
    beyond = not is_loopback_host(args.host)  # then the console serves the config's cert
    scheme = "https" if args.tls_certificate is not None or beyond else "http"
    host = f"[{args.host}]" if ":" in args.host else args.host
    try:
        for name, argv in plan:
            # own process group: a terminal's Ctrl-C reaches `up`, which stops each in order
            processes.append((name, subprocess.Popen(argv, start_new_session=True)))
        print(
            f"biartic up: rig {rig!r} ({source}) on {args.endpoint}\n"
            f"  telemetry  biartic/{rig}/telemetry   status  biartic/{rig}/status\n"
            f"  commands   biartic/{rig}/command     params  biartic/{rig}/params\n"
            f"  console    {'off (--headless)' if args.headless else f'{scheme}://{host}:{args.port}'}\n"
            f"  recorder   {f'sessions to {args.out}/' if args.record else 'off (--record)'}\n"
            "  Ctrl-C stops everything.",
            file=sys.stderr,
            flush=True,
        )
        while not stop.wait(0.2):
            ended = [(name, p.returncode) for name, p in processes if p.poll() is not None]
            if ended:
                for name, code in ended:
                    print(f"biartic up: {name} exited with {code}; stopping", file=sys.stderr)
                return 1
        return 0
    finally:
        _stop_all(processes)
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def _stop_all(processes: list[tuple[str, subprocess.Popen[bytes]]]) -> None:
    for _, process in reversed(processes):
        if process.poll() is None:
            process.send_signal(signal.SIGTERM)
    for name, process in reversed(processes):
        try:
            process.wait(_STOP_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            print(
                f"biartic up: {name} did not stop in {_STOP_TIMEOUT_S:g} s; killed", file=sys.stderr
            )
            process.kill()
            process.wait()
