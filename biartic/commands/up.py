"""`biartic up`: everything a lab bench needs, as separate processes, stopped together.

Starts the control server of the simulated rig on the embedded default (Zenoh peer on
tcp/127.0.0.1:7447, no router), the operator console and, with `--record`, the
recorder; prints where to look; on Ctrl-C or SIGTERM stops each child with SIGTERM
(the server brings the rig to zero current first) and waits for it. `--headless`
leaves the console out. A child that exits on its own stops the others.
Dataflow position: the outermost entry point of a bench session.
"""

from __future__ import annotations

import argparse
import signal
import subprocess
import sys
import threading
from types import FrameType

from biartic.commands.arguments import Subparsers
from contract.bus import DEFAULT_ENDPOINT, DEFAULT_RIG, check_rig_name

_STOP_TIMEOUT_S = 5.0


def register(subparsers: Subparsers) -> None:
    parser = subparsers.add_parser(
        "up", help="start the simulated rig's server (and console) and stop them on Ctrl-C"
    )
    parser.add_argument("--headless", action="store_true", help="no browser console")
    parser.add_argument("--rig", default=DEFAULT_RIG, help=f"rig name (default {DEFAULT_RIG})")
    parser.add_argument("--port", type=int, default=8080, help="console port (default 8080)")
    parser.add_argument(
        "--endpoint",
        default=DEFAULT_ENDPOINT,
        help=f"the bus endpoint (default {DEFAULT_ENDPOINT})",
    )
    parser.add_argument(
        "--record", action="store_true", help="also start the recorder (biartic record)"
    )
    parser.add_argument(
        "--out",
        default="sessions",
        metavar="DIR",
        help="the recorder's directory (default sessions/)",
    )
    parser.set_defaults(run=run)


def children(args: argparse.Namespace) -> list[tuple[str, list[str]]]:
    """(name, argv) of each process `up` starts."""
    rig = check_rig_name(args.rig)
    python = sys.executable
    if not 1 <= args.port <= 65535:
        raise ValueError(f"--port {args.port} is not a port number")
    bus = args.endpoint
    plan = [("server", [python, "-m", "biartic", "server", "--sim", "--rig", rig, "--listen", bus])]
    if not args.headless:
        console = [python, "-m", "biartic", "console", "--rig", rig, "--port", str(args.port)]
        plan.append(("console", [*console, "--connect", bus]))
    if args.record:
        recorder = [python, "-m", "biartic", "record", "--rig", rig, "--out", args.out]
        plan.append(("recorder", [*recorder, "--connect", bus]))
    return plan


def run(args: argparse.Namespace) -> int:
    try:
        plan = children(args)
    except ValueError as error:
        print(f"biartic up: error: {error}", file=sys.stderr)
        return 2
    stop = threading.Event()

    def on_signal(signum: int, frame: FrameType | None) -> None:
        stop.set()

    previous = {sig: signal.signal(sig, on_signal) for sig in (signal.SIGINT, signal.SIGTERM)}
    processes: list[tuple[str, subprocess.Popen[bytes]]] = []
    try:
        for name, argv in plan:
            # own process group: a terminal's Ctrl-C reaches `up`, which stops each in order
            processes.append((name, subprocess.Popen(argv, start_new_session=True)))
        print(
            f"biartic up: rig {args.rig!r} (simulated) on {args.endpoint}\n"
            f"  telemetry  biartic/{args.rig}/telemetry   status  biartic/{args.rig}/status\n"
            f"  commands   biartic/{args.rig}/command     params  biartic/{args.rig}/params\n"
            f"  console    {'off (--headless)' if args.headless else f'http://127.0.0.1:{args.port}'}\n"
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
