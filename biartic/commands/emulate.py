"""`biartic emulate --config RIG.toml [--log FILE.log] [--fault NODE:KIND@SECONDS]...
[--refuse DRIVE:INDEX:SUB]... [--follow-poses [--connect ENDPOINT]...]`

The CAN rig of a RIG.toml, emulated on this machine: the simulated world of
`drivers = "sim"` (its `[sim]` seed and mismatch, the `[params]` user mass and gait
speed, the wearer walking by the normative curves of that speed) behind the emulated
drives and sensor nodes of the `[can]` table, on the hubs of its channels
(drivers/can/emulator/runner.py). The world runs one period per SYNC from the server
and stands still without one. stderr says when the hubs are up, when the first SYNC
came, when each fault struck, and at the end how fast SYNCs were answered; SIGINT or
SIGTERM ends it with status 0, the log closed. A bad argument or config exits with 2,
naming it. With `--follow-poses` the emulated wearer does what an operator is asked
before each part of an identification experiment: it reads the server's events and
takes the pose, and walks on when the experiment ends (the operator still confirms).
Dataflow position: entry point around the emulated rig.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import signal
import sys
import tomllib
from pathlib import Path
from types import FrameType
from typing import TYPE_CHECKING

from biartic.commands.arguments import Subparsers
from contract.bus import DEFAULT_ENDPOINT
from drivers.backends import SimSettings
from drivers.can.config import DRIVE_ROLES, NODE_NAMES, CanConfig, CanConfigError, load_can_config
from drivers.can.emulator.fault_schedule import FORMAT, KINDS, ScheduledFault, parse_fault
from drivers.can.hub_protocol import HubError

if TYPE_CHECKING:
    from collections.abc import Iterator

    from drivers.can.emulator.runner import Emulator
    from drivers.can.sensor_codecs import SensorCodec

PREFIX = "biartic emulate:"


class EmulateConfigError(ValueError):
    """A RIG.toml the emulator cannot run, naming the file and the field."""

    def __init__(self, path: Path, field: str, problem: str) -> None:
        super().__init__(f"{path}: {field}: {problem}")


def register(subparsers: Subparsers) -> None:
    parser = subparsers.add_parser(
        "emulate",
        help="the CAN rig of a RIG.toml, emulated on local hubs (drives, sensors, world)",
        description="Emulate the CAN rig of a RIG.toml: its drives and sensor nodes in front "
        "of the simulated world, on one local hub per channel. The world advances one period "
        "per SYNC from the server.",
    )
    add = parser.add_argument
    add("--config", type=Path, required=True, metavar="RIG.toml", help="the rig's config")
    add(
        "--log",
        type=Path,
        metavar="FILE.log",
        help="every frame of every channel in candump -L format (CLOCK_MONOTONIC seconds); "
        "fault times go to FILE.faults.json",
    )
    add(
        "--fault",
        type=_fault_argument,
        action="append",
        default=[],
        metavar=FORMAT,
        help=f"schedule a fault, SECONDS after the first SYNC; NODE: {', '.join(NODE_NAMES)}; "
        f"KIND: {', '.join(KINDS)}, or none to clear (repeatable)",
    )
    add(
        "--refuse",
        type=_refusal_argument,
        action="append",
        default=[],
        metavar="DRIVE:INDEX:SUB",
        help="the drive answers every SDO write of this object with an abort, e.g. "
        "ankle_drive:0x6060:0 (a drill of a refused bring-up step; repeatable)",
    )
    add(
        "--no-realtime",
        action="store_true",
        help="do not ask for SCHED_FIFO off the loop's CPU (the emulated nodes then answer "
        "late on a busy machine, and the server finds them stale)",
    )
    add(
        "--walk-at-once",
        action="store_true",
        help="the wearer walks from the first SYNC; by default it stands in the reference "
        "pose of a calibration until a drive first carries a current, so the rig can be "
        "calibrated and the walk begins with start",
    )
    add(
        "--follow-poses",
        action="store_true",
        help="the wearer takes each pose an identification experiment asks of the operator "
        "(the server's experiment events, read on the bus) and walks on at its end; the "
        "operator still confirms, as on hardware",
    )
    add(
        "--connect",
        action="append",
        metavar="ENDPOINT",
        help=f"with --follow-poses: the Zenoh endpoint of the server or a router (default "
        f"{DEFAULT_ENDPOINT}); repeatable",
    )
    parser.set_defaults(run=run)


def _refusal_argument(text: str) -> tuple[str, int, int]:
    drive, _, rest = text.partition(":")
    index_text, _, sub_text = rest.partition(":")
    if drive not in DRIVE_ROLES:
        raise argparse.ArgumentTypeError(
            f"{text!r}: {drive!r} is not a drive ({', '.join(DRIVE_ROLES)})"
        )
    try:
        index, subindex = int(index_text, 0), int(sub_text, 0)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not DRIVE:INDEX:SUB") from None
    if not (0 <= index <= 0xFFFF and 0 <= subindex <= 0xFF):
        raise argparse.ArgumentTypeError(f"{text!r}: INDEX is 16 bits, SUB 8 bits")
    return drive, index, subindex


def _fault_argument(text: str) -> ScheduledFault:
    try:
        return parse_fault(text)
    except ValueError as error:
        raise argparse.ArgumentTypeError(str(error)) from None


EMULATOR_PRIORITY = 70
"""SCHED_FIFO priority of the emulator and its hubs' process (which inherits it): below
the server's loop (80), above everything else the machine runs."""


def act_as_hardware() -> str:
    """Real-time priority, off the CPU the server's loop pins itself to (the last); the
    warning when that is refused, else "".

    The emulated drives and sensor nodes stand for hardware, which answers a SYNC within
    a few hundred microseconds whatever the lab PC is doing. At normal priority, on a
    2-CPU machine with other work, the hub and the emulator were seen to sit for 3-17 ms
    before relaying or answering a SYNC, and the server rightly found its readings stale.
    On the loop's CPU, real-time, they would add to the loop's real-time load, and the
    kernel's throttling (95 % of each second per CPU) then stops the loop for 50 ms."""
    cpus = sorted(os.sched_getaffinity(0))
    try:
        if len(cpus) > 1:
            os.sched_setaffinity(0, cpus[:-1])
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(EMULATOR_PRIORITY))
    except OSError as error:
        return f"real-time set-up refused ({error.strerror}): nodes may answer late"
    return ""


def run(args: argparse.Namespace) -> int:
    from drivers.can.emulator.runner import Emulator, EmulatorSettings  # noqa: PLC0415
    from server.normative import normative_curves  # noqa: PLC0415

    try:
        name, can_config, sim = load_emulated_rig(args.config)
        codecs = _codecs(args.config, can_config)
        if args.log is not None:
            _check_log(args.config, args.log, can_config)
    except EmulateConfigError as error:
        print(f"{PREFIX} error: {error}", file=sys.stderr)
        return 2
    settings = EmulatorSettings(
        rig_name=name,
        config=can_config,
        codecs=codecs,
        sim=sim,
        gait=normative_curves(sim.gait_speed_m_s),
        faults=tuple(args.fault),
        log_path=args.log,
        refusals=tuple(args.refuse),
        stand_until_driven=not args.walk_at_once,
    )
    if not args.no_realtime:
        warning = act_as_hardware()
        if warning:
            print(f"biartic emulate: warning: {warning}", file=sys.stderr, flush=True)
    stops: list[int] = []

    def stop(signum: int, _frame: FrameType | None) -> None:
        stops.append(signum)

    previous = {sig: signal.signal(sig, stop) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        with Emulator(settings, _say) as emulator, _following(args, name, emulator):
            _say(emulator.ready_line())
            emulator.run(lambda: bool(stops))
            _say(emulator.summary_line())
    except KeyError as error:  # a --refuse of an object the drive does not have
        print(f"{PREFIX} error: --refuse: {error.args[0]}", file=sys.stderr)
        return 2
    except (HubError, OSError) as error:
        print(f"{PREFIX} error: {error}", file=sys.stderr)
        return 1
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    return 0


@contextlib.contextmanager
def _following(args: argparse.Namespace, rig: str, emulator: Emulator) -> Iterator[None]:
    """With --follow-poses: a bus client that hands the emulator each pose the server
    asks the operator for (`pose NAME P of N: POSE: ...`), and `walking` at an `end`."""
    if not args.follow_poses:
        yield
        return
    import msgspec  # noqa: PLC0415
    import zenoh  # noqa: PLC0415

    from contract.bus import RigKeys, zenoh_config  # noqa: PLC0415
    from contract.experiments import (  # noqa: PLC0415
        ExperimentPhase,
        Pose,
        parse_experiment_detail,
    )
    from contract.messages import Event  # noqa: PLC0415

    def on_event(sample: zenoh.Sample) -> None:
        try:
            event = msgspec.json.decode(sample.payload.to_bytes(), type=Event)
        except (msgspec.DecodeError, msgspec.ValidationError):
            return
        parsed = parse_experiment_detail(event.detail) if event.kind == "experiment" else None
        if parsed is None:
            return
        if parsed[0] is ExperimentPhase.END:
            emulator.poses.put(Pose.WALKING)
        elif parsed[0] is ExperimentPhase.POSE and event.detail.endswith("confirm when ready"):
            pose = event.detail.split(": ")[1]
            if pose in set(Pose):
                emulator.poses.put(pose)

    connect = list(args.connect or (DEFAULT_ENDPOINT,))
    session = zenoh.open(zenoh_config(connect=connect))
    subscriber = session.declare_subscriber(RigKeys(rig).events, on_event)
    _say(f"{PREFIX} the wearer follows the experiments' poses of rig {rig!r}")
    try:
        yield
    finally:
        subscriber.undeclare()  # type: ignore[no-untyped-call]
        session.close()  # type: ignore[no-untyped-call]


def _say(line: str) -> None:
    print(line, file=sys.stderr, flush=True)


def load_emulated_rig(path: Path) -> tuple[str, CanConfig, SimSettings]:
    """The rig's name, its `[can]` table and its simulated world's settings."""
    try:
        document = tomllib.loads(path.read_text(encoding="utf-8"))
    except OSError as error:
        raise EmulateConfigError(path, "file", error.strerror or str(error)) from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as error:
        raise EmulateConfigError(path, "file", f"is not valid TOML ({error})") from None
    table = document.get("can")
    if not isinstance(table, dict):
        raise EmulateConfigError(path, "can", "missing: the emulator emulates a [can] rig")
    try:
        can_config = load_can_config(table, path.parent)
    except CanConfigError as error:
        raise EmulateConfigError(path, error.field, error.problem) from None
    name, sim = _world(path, document)
    return name, can_config, sim


def _world(path: Path, document: dict[str, object]) -> tuple[str, SimSettings]:
    """The rig's name and world from the rest of the file, through the server's loader."""
    from server.rig_config import RigConfigError, load_rig_config  # noqa: PLC0415

    try:
        spec = load_rig_config(path)
    except RigConfigError as error:
        if error.field not in ("can", "rig.drivers"):
            problem = str(error).removeprefix(f"{error.path}: {error.field}: ")
            raise EmulateConfigError(path, error.field, problem) from None
        return _world_without_can_support(path, document)
    p = spec.params
    return spec.rig, SimSettings(
        seed=spec.seed,
        mismatch=spec.mismatch,
        user_mass_kg=p.user_mass_kg,
        gait_speed_m_s=p.gait_speed_m_s,
        period_s=spec.period_s,
    )


def _world_without_can_support(path: Path, document: dict[str, object]) -> tuple[str, SimSettings]:
    """The same while server/rig_config.py does not know `[can]` and `drivers = "can"`:
    only what the world needs, with the server's own checks of each value."""
    from contract.bus import check_rig_name  # noqa: PLC0415
    from server.params import ControlParams, ParamUpdateError, apply_update  # noqa: PLC0415

    rig, params_table, sim = (_table(path, document, key) for key in ("rig", "params", "sim"))
    name = rig.get("name", "demo")
    try:
        if not isinstance(name, str):
            raise ValueError("must be a string")
        check_rig_name(name)
    except ValueError as error:
        raise EmulateConfigError(path, "rig.name", str(error)) from None
    try:
        params = apply_update(ControlParams(), params_table) if params_table else ControlParams()
    except ParamUpdateError as error:
        field, problem = next(iter(error.problems.items()))
        raise EmulateConfigError(path, f"params.{field}", problem) from None
    seed = sim.get("seed", 1)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise EmulateConfigError(path, "sim.seed", "must be a non-negative whole number")
    mismatch = sim.get("mismatch", 0.0)
    if isinstance(mismatch, bool) or not isinstance(mismatch, int | float):
        raise EmulateConfigError(path, "sim.mismatch", "must be a number in [0, 0.5]")
    if not 0.0 <= mismatch <= 0.5:
        raise EmulateConfigError(path, "sim.mismatch", "must be a number in [0, 0.5]")
    return name, SimSettings(
        seed=seed,
        mismatch=float(mismatch),
        user_mass_kg=params.user_mass_kg,
        gait_speed_m_s=params.gait_speed_m_s,
    )


def _table(path: Path, document: dict[str, object], key: str) -> dict[str, object]:
    value = document.get(key, {})
    if not isinstance(value, dict):
        raise EmulateConfigError(path, key, f"must be a table, e.g. [{key}]")
    return value


def _codecs(path: Path, config: CanConfig) -> dict[str, SensorCodec]:
    from drivers.can.sensor_codecs import load_sensor_codecs  # noqa: PLC0415

    try:
        return load_sensor_codecs(config)
    except CanConfigError as error:
        raise EmulateConfigError(path, error.field, error.problem) from None


def _check_log(path: Path, log: Path, config: CanConfig) -> None:
    """A candump line is split at spaces: a channel name with one would not read back."""
    for key, channel in config.channels.items():
        if any(c.isspace() for c in channel.channel):
            raise EmulateConfigError(
                path,
                f"can.channels.{key}.channel",
                f"{channel.channel!r} has white space, which a candump log cannot hold",
            )
    if not log.parent.is_dir():
        raise EmulateConfigError(log, "--log", f"no directory {log.parent}")
