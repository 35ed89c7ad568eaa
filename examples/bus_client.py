"""A plain Zenoh client of a biartic rig: the bus contract of docs/bus.md, nothing more.

It needs only the `zenoh` package (eclipse-zenoh 1.10) and the standard library, so a lab
can copy it and start from here. It lists the live rigs, prints the parameters, sets some
(atomically, all or none), sends a command, then listens to the telemetry for a few
seconds and prints the tick rate and the newest sample's torques.

    python examples/bus_client.py                          # the demo rig on 127.0.0.1:7447
    python examples/bus_client.py --set kappa=0.35         # set kappa (slewed by the loop)
    python examples/bus_client.py --command start --seconds 5
    python examples/bus_client.py --command marker --text "new shoe"
    python examples/bus_client.py --command inject --fault stall    # simulated rig only
    python examples/bus_client.py --connect tcp/192.168.1.20:7447 --rig lab-a

Exit status 0 when everything asked for worked, 1 when the rig is not there, a
parameter set or a command was refused, or no telemetry arrived; 2 for bad arguments.
"""

from __future__ import annotations

import argparse
import itertools
import json
import sys
import threading
import time

import zenoh

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"
QUERY_TIMEOUT_S = 5.0
TORQUES = (
    ("ankle_torque_Nm", "ankle torque", "Nm"),
    ("ankle_torque_ref_Nm", "reference", "Nm"),
    ("prosthesis_torque_Nm", "prosthesis", "Nm"),
    ("knee_torque_Nm", "knee (cable)", "Nm"),
    ("bowden_force_N", "cable force", "N"),
)


def open_session(connect: list[str]) -> zenoh.Session:
    """A peer that connects to `connect`, listens nowhere and never scouts by multicast."""
    config = zenoh.Config()
    config.insert_json5("mode", '"peer"')
    config.insert_json5("connect/endpoints", json.dumps(connect))
    config.insert_json5("listen/endpoints", "[]")
    config.insert_json5("scouting/multicast/enabled", "false")
    return zenoh.open(config)


def live_rigs(session: zenoh.Session, timeout_s: float) -> list[str]:
    """The rigs whose server holds its liveliness token biartic/<rig>/alive."""
    rigs = []
    for reply in session.liveliness().get("biartic/*/alive", timeout=timeout_s):
        if reply.ok is not None:
            parts = str(reply.ok.key_expr).split("/")
            if len(parts) == 3:
                rigs.append(parts[1])
    return sorted(set(rigs))


def query(
    session: zenoh.Session, key: str, payload: bytes | None, name: str
) -> tuple[bool, object]:
    """(ok, decoded JSON) of the first reply; (False, message) when nobody answered."""
    replies = session.get(key, payload=payload, attachment=name.encode(), timeout=QUERY_TIMEOUT_S)
    for reply in replies:
        if reply.ok is not None:
            return True, json.loads(reply.ok.payload.to_bytes())
        if reply.err is not None:
            return False, json.loads(reply.err.payload.to_bytes())
    return False, {"error": f"no reply on {key} within {QUERY_TIMEOUT_S:g} s"}


def print_params(params: object) -> None:
    if not isinstance(params, dict):
        print(f"  unexpected reply: {params!r}")
        return
    for name, info in params.items():
        unit = f" {info['unit']}" if info["unit"] else ""
        applied = "" if info.get("applied") is None else f", applied now {info['applied']:g}"
        print(
            f"  {name:32s} {info['value']:g}{unit}"
            f"  (range {info['min']:g} .. {info['max']:g}{applied})"
        )


def parse_settings(items: list[str]) -> dict[str, float]:
    """`--set name=value` arguments as one update object."""
    update: dict[str, float] = {}
    for item in items:
        name, sep, text = item.partition("=")
        if not sep or not name:
            raise ValueError(f"--set {item!r} must look like name=value")
        try:
            update[name.strip()] = float(text)
        except ValueError:
            raise ValueError(f"--set {item!r}: {text!r} is not a number") from None
    return update


def print_error(answer: object) -> None:
    if isinstance(answer, dict):
        print(f"  refused: {answer.get('error', answer)}")
        for field, why in (answer.get("fields") or {}).items():
            print(f"    {field}: {why}")
    else:
        print(f"  refused: {answer!r}")


def number(value: object, digits: int = 1) -> str:
    """A telemetry number; a non-finite reading arrives as JSON null."""
    return f"{value:.{digits}f}" if isinstance(value, int | float) else "n/a"


def watch_telemetry(session: zenoh.Session, key: str, seconds: float) -> bool:
    """Count the samples on `key` for `seconds`; print rate, gaps and the newest sample."""
    lock = threading.Lock()
    samples: list[dict[str, object]] = []
    messages = 0

    def on_sample(sample: zenoh.Sample) -> None:
        nonlocal messages
        batch = json.loads(sample.payload.to_bytes())  # a JSON array of consecutive ticks
        with lock:
            messages += 1
            samples.extend(batch)

    subscriber = session.declare_subscriber(key, on_sample)
    started = time.monotonic()
    try:
        time.sleep(seconds)
    finally:
        subscriber.undeclare()  # type: ignore[no-untyped-call]
    elapsed = time.monotonic() - started
    with lock:
        got = list(samples)
        count = messages
    if not got:
        print(f"telemetry: nothing on {key} in {seconds:g} s")
        return False
    seqs = [int(str(s["seq"])) for s in got]
    gaps = sum(1 for a, b in itertools.pairwise(seqs) if b != a + 1)
    print(
        f"telemetry: {len(got)} samples in {count} messages in {elapsed:.2f} s, "
        f"{len(got) / elapsed:.0f} ticks/s, seq {seqs[0]}..{seqs[-1]}, {gaps} gaps"
    )
    last = got[-1]
    print(
        f"  last sample: seq {last['seq']}, t {number(last['t_s'], 3)} s, "
        f"gait phase {number(last['gait_phase'], 2)}, kappa {number(last['kappa'], 3)}"
    )
    for field, label, unit in TORQUES:
        print(f"    {label:14s} {number(last.get(field)):>8s} {unit}")
    return True


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        description="A plain Zenoh client of a biartic rig (docs/bus.md)."
    )
    parser.add_argument(
        "--connect",
        action="append",
        metavar="ENDPOINT",
        help=f"Zenoh endpoint of the server or a router (default {DEFAULT_ENDPOINT}); repeatable",
    )
    parser.add_argument("--rig", default="demo", help="rig name, the <rig> of biartic/<rig>/")
    parser.add_argument("--name", default="bus_client", help="who is asking (query attachment)")
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="set a parameter, e.g. kappa=0.35; repeat for several, applied together",
    )
    parser.add_argument(
        "--command",
        choices=("start", "stop", "estop", "reset", "marker", "inject"),
        help="send one command before listening to the telemetry",
    )
    parser.add_argument("--text", default="", help="the text of a marker")
    parser.add_argument("--fault", help="the fault of an inject command (simulated rig)")
    parser.add_argument("--seconds", type=float, default=3.0, help="how long to listen (default 3)")
    return parser


def set_params(session: zenoh.Session, prefix: str, update: dict[str, float], name: str) -> bool:
    """One atomic update: every parameter of `update` is applied, or none is."""
    text = ", ".join(f"{k}={v:g}" for k, v in update.items())
    ok, answer = query(session, f"{prefix}/params", json.dumps(update).encode(), name)
    print(f"set {text}: {'ok' if ok else 'refused, nothing changed'}")
    if ok:
        print_params(answer)
    else:
        print_error(answer)
    return ok


def send_command(session: zenoh.Session, prefix: str, request: dict[str, str], name: str) -> bool:
    """A command query; True when the server's Reply says ok."""
    ok, reply = query(session, f"{prefix}/command", json.dumps(request).encode(), name)
    print(f"command {json.dumps(request)}: {json.dumps(reply)}")
    return ok and isinstance(reply, dict) and reply.get("ok") is True


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        update = parse_settings(args.set)
    except ValueError as error:
        parser.error(str(error))
    if args.command == "inject" and not args.fault:
        parser.error("--command inject needs --fault NAME")
    request: dict[str, str] = {}
    if args.command:
        request["command"] = args.command  # with only the fields this command takes
        if args.text and args.command == "marker":
            request["text"] = args.text
        if args.fault and args.command == "inject":
            request["fault"] = args.fault
    connect = args.connect or [DEFAULT_ENDPOINT]
    prefix = f"biartic/{args.rig}"

    session = open_session(connect)
    try:
        rigs = live_rigs(session, timeout_s=2.0)
        print(f"live rigs on {', '.join(connect)}: {', '.join(rigs) or 'none'}")
        if args.rig not in rigs:
            print(f"rig {args.rig!r} is not live (no liveliness token {prefix}/alive)")
            return 1
        ok, params = query(session, f"{prefix}/params", None, args.name)
        print(f"parameters of rig {args.rig}:")
        if not ok:
            print_error(params)
            return 1
        print_params(params)
        status = 0
        if update and not set_params(session, prefix, update, args.name):
            status = 1
        if request and not send_command(session, prefix, request, args.name):
            status = 1
        if args.seconds > 0 and not watch_telemetry(session, f"{prefix}/telemetry", args.seconds):
            status = 1
        return status
    finally:
        session.close()  # type: ignore[no-untyped-call]


if __name__ == "__main__":
    sys.exit(main())
