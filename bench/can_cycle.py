"""The CAN cycle's own cost: codecs per tick, and the local hub between processes.

Per tick, as the CAN backend will do it: encode two RPDOs into the frames it owns
(`DrivePdoCodec.encode_rpdo1_into`), decode four TPDOs (TPDO1 and TPDO2 of each drive)
and the four sensor frames of examples/rig-sensors.dbc with the precompiled codecs;
cantools' own decode of the same four sensor frames beside it. Then the transport
(drivers/can/hub.py): a child process hosts the hub and an echo client, as the device
emulator will; this process sends a frame and times until the echo is back (the round
trip between processes), times `recv(0)` on its drained bus and `send` of one frame,
with python-can's in-process `virtual` bus beside them. Each call is timed with
`time.perf_counter_ns`. Run alone, `python -m bench.can_cycle` rewrites only its own
section of BENCHMARKS.md. Dataflow position: outside the rig, like its backend's tick.
"""

from __future__ import annotations

import gc
import multiprocessing
import os
import select
import sys
import time
import tomllib
from collections.abc import Callable
from dataclasses import dataclass
from multiprocessing.synchronize import Event
from pathlib import Path

import can
import cantools.database

from bench.sections import replace_section
from bench.stats import Percentiles
from drivers.can.config import CanConfig, load_can_config
from drivers.can.hub import CanHub
from drivers.can.pdo import DrivePdoCodec
from drivers.can.sensor_codecs import load_sensor_codecs

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "examples" / "rig-emulated.toml"
HEADING = "## 7. CAN codecs and the local transport"
TICKS = 50_000
ROUND_TRIPS = 5_000
EMPTY_RECVS = 50_000
SENDS = 20_000
WARMUP = 500
SEND_GAP_NS = 20_000
"""Between two timed sends, so the hub drains and no send meets a full buffer."""
ECHO_OFFSET = 0x80
STOP_ID = 0x7FF


@dataclass(frozen=True, slots=True)
class CanCycleResult:
    codec_tick: Percentiles
    """Two RPDOs encoded, four TPDOs and four sensor frames decoded."""
    cantools_sensors: Percentiles
    """cantools' decode of the same four sensor frames."""
    round_trip: Percentiles
    """Send to the echo's frame received, hub and echo in another process."""
    round_trip_hub_apart: Percentiles
    """The same with the hub in a third process."""
    recv_empty: Percentiles
    send: Percentiles
    virtual_recv_empty: Percentiles
    virtual_send: Percentiles
    load_before: tuple[float, float, float]
    load_after: tuple[float, float, float]


def _config() -> CanConfig:
    table = tomllib.loads(CONFIG.read_text(encoding="utf-8"))["can"]
    return load_can_config(table, CONFIG.parent)


def codec_tick() -> tuple[Percentiles, Percentiles]:
    """(precompiled codecs per tick, cantools' decode of the sensor frames per tick)."""
    config = _config()
    drives = [DrivePdoCodec(d, current_limit_A=30.0) for d in config.drives.values()]
    sensors = list(load_sensor_codecs(config).values())
    database = cantools.database.load_file(config.dbc)
    assert isinstance(database, cantools.database.can.Database)
    messages = [database.get_message_by_name(codec.message) for codec in sensors]
    rpdos = [bytearray(4) for _ in drives]
    tpdo1 = [d.encode_tpdo1(0x0237, 1.234) for d in drives]
    tpdo2 = [d.encode_tpdo2(523.6, -3.21) for d in drives]
    frames = [codec.encode([0.1] * len(codec.fields)) for codec in sensors]
    clock = time.perf_counter_ns
    ours, theirs = [], []
    gc.disable()
    try:
        for i in range(WARMUP + TICKS):
            current_A = (i % 100) * 0.2 - 10.0
            start = clock()
            for drive, buffer in zip(drives, rpdos, strict=True):
                drive.encode_rpdo1_into(buffer, 0x000F, current_A)
            for drive, one, two in zip(drives, tpdo1, tpdo2, strict=True):
                drive.decode_tpdo1(one)
                drive.decode_tpdo2(two)
            for codec, frame in zip(sensors, frames, strict=True):
                codec.decode(frame)
            middle = clock()
            for message, frame in zip(messages, frames, strict=True):
                message.decode(frame, decode_choices=False)
            end = clock()
            if i >= WARMUP:
                ours.append(middle - start)
                theirs.append(end - middle)
    finally:
        gc.enable()
    return Percentiles.of_ns(ours), Percentiles.of_ns(theirs)


def _echo(bus: can.BusABC) -> None:
    while True:
        message = bus.recv(30.0)
        if message is None or message.arbitration_id == STOP_ID:
            return
        if message.arbitration_id < ECHO_OFFSET:
            bus.send(can.Message(arbitration_id=message.arbitration_id + ECHO_OFFSET,
                                 data=message.data, is_extended_id=False))  # fmt: skip


def _echo_host(channel: str, ready: Event, host_hub: bool) -> None:
    """The device emulator's side: echo every frame with id + 0x80, hosting the hub
    (as the emulator will) or on a hub that another process hosts."""
    if host_hub:
        with CanHub(channel), can.Bus(interface="biartic-hub", channel=channel) as bus:
            ready.set()
            _echo(bus)
    else:
        with can.Bus(interface="biartic-hub", channel=channel) as bus:
            ready.set()
            _echo(bus)


def _hub_host(channel: str, ready: Event, stop: Event) -> None:
    with CanHub(channel):
        ready.set()
        stop.wait(600.0)


def _time_bus(bus: can.BusABC, echo: bool) -> tuple[Percentiles | None, Percentiles, Percentiles]:
    """(round trip if `echo`, recv(0) on the drained bus, send)."""
    clock = time.perf_counter_ns
    round_trips = []
    if echo:
        probe = can.Message(arbitration_id=0x001, data=b"\x0f\x00\xf4\x01", is_extended_id=False)
        for i in range(WARMUP + ROUND_TRIPS):
            start = clock()
            bus.send(probe)
            reply = bus.recv(1.0)
            end = clock()
            if reply is None:
                raise RuntimeError("the echo did not answer within 1 s")
            if i >= WARMUP:
                round_trips.append(end - start)
    empties = []
    while bus.recv(0) is not None:
        pass
    for _ in range(EMPTY_RECVS):
        start = clock()
        bus.recv(0)
        empties.append(clock() - start)
    sends = []
    # ids above the echo's range: the echo drops them, nothing comes back
    frame = can.Message(arbitration_id=0x201, data=b"\x0f\x00\xf4\x01", is_extended_id=False)
    for _ in range(SENDS):
        gap_end = clock() + SEND_GAP_NS
        while clock() < gap_end:
            pass
        start = clock()
        try:
            bus.send(frame)
        except can.CanOperationError:  # full: await room, not counted
            select.select([], [bus.fileno()], [], 1.0)
            continue
        sends.append(clock() - start)
    return (
        Percentiles.of_ns(round_trips) if round_trips else None,
        Percentiles.of_ns(empties),
        Percentiles.of_ns(sends),
    )


def hub_between_processes(
    hub_apart: bool = False,
) -> tuple[Percentiles, Percentiles, Percentiles]:
    """(round trip, recv(0) on an empty bus, send): the hub in the echo's process, or
    with `hub_apart` in a third process of its own."""
    channel = f"bench-{os.getpid()}-{int(hub_apart)}"
    context = multiprocessing.get_context("spawn")
    hub_ready, stop = context.Event(), context.Event()
    hub = context.Process(target=_hub_host, args=(channel, hub_ready, stop))
    if hub_apart:
        hub.start()
        if not hub_ready.wait(60.0):
            raise RuntimeError("the hub's process did not start")
    ready = context.Event()
    child = context.Process(target=_echo_host, args=(channel, ready, not hub_apart))
    child.start()
    try:
        if not ready.wait(60.0):
            raise RuntimeError("the echo's process did not start")
        with can.Bus(interface="biartic-hub", channel=channel) as bus:
            gc.disable()
            try:
                round_trip, empty, send = _time_bus(bus, echo=True)
            finally:
                gc.enable()
            bus.send(can.Message(arbitration_id=STOP_ID, is_extended_id=False))
        child.join(30.0)
    finally:
        stop.set()
        for process in (child, hub):
            if process.pid is not None:
                process.join(30.0)
                if process.is_alive():
                    process.kill()
                    process.join()
    assert round_trip is not None
    return round_trip, empty, send


def virtual_bus() -> tuple[Percentiles, Percentiles]:
    """(recv(0), send) of python-can's virtual bus, one process, one other client."""
    channel = f"bench-virtual-{os.getpid()}"
    with (
        can.Bus(interface="virtual", channel=channel) as bus,
        can.Bus(interface="virtual", channel=channel) as other,
    ):
        clock = time.perf_counter_ns
        empties, sends = [], []
        frame = can.Message(arbitration_id=0x201, data=b"\x0f\x00\xf4\x01", is_extended_id=False)
        for _ in range(EMPTY_RECVS):
            start = clock()
            bus.recv(0)
            empties.append(clock() - start)
        for i in range(SENDS):
            start = clock()
            bus.send(frame)
            sends.append(clock() - start)
            if i % 100 == 0:
                while other.recv(0) is not None:
                    pass
    return Percentiles.of_ns(empties), Percentiles.of_ns(sends)


def measure(say: Callable[[str], None] = print) -> CanCycleResult:
    load_before = os.getloadavg()
    say("CAN codecs per tick")
    ours, theirs = codec_tick()
    say("CAN hub between processes")
    round_trip, empty, send = hub_between_processes()
    say("CAN hub in a process of its own")
    apart, _, _ = hub_between_processes(hub_apart=True)
    say("python-can virtual bus")
    virtual_empty, virtual_send = virtual_bus()
    return CanCycleResult(
        codec_tick=ours,
        cantools_sensors=theirs,
        round_trip=round_trip,
        round_trip_hub_apart=apart,
        recv_empty=empty,
        send=send,
        virtual_recv_empty=virtual_empty,
        virtual_send=virtual_send,
        load_before=load_before,
        load_after=os.getloadavg(),
    )


def _row(name: str, p: Percentiles) -> str:
    return (
        f"| {name} | {p.count} | {p.p50_us:.2f} | {p.p99_us:.2f} | {p.p999_us:.2f} "
        f"| {p.max_us:.1f} |"
    )


def can_lines(r: CanCycleResult) -> list[str]:
    before = ", ".join(f"{x:.2f}" for x in r.load_before)
    after = ", ".join(f"{x:.2f}" for x in r.load_after)
    speedup = r.cantools_sensors.p50_us / r.codec_tick.p50_us
    return [
        HEADING,
        "",
        "What the CAN backend's tick adds (bench/can_cycle.py): the codecs of one cycle, "
        "and the local hub (`biartic-hub`, drivers/can/hub.py) that carries the emulated "
        "rig's frames between processes. The hub and an echo client run in a child process, "
        "as the device emulator hosts them; python-can's `virtual` bus (one process only) "
        "is beside it for scale. Times per call in microseconds.",
        "",
        "| what | calls | p50 | p99 | p99.9 | max |",
        "| --- | ---: | ---: | ---: | ---: | ---: |",
        _row("codecs of one tick: 2 RPDOs encoded, 4 TPDOs + 4 sensor frames decoded",
             r.codec_tick),
        _row("cantools' decode of the same 4 sensor frames", r.cantools_sensors),
        _row("hub round trip between processes (send, echo, recv)", r.round_trip),
        _row("... with the hub in a third process", r.round_trip_hub_apart),
        _row("hub `recv(0)`, empty bus", r.recv_empty),
        _row("hub `send`", r.send),
        _row("virtual `recv(0)`, empty bus", r.virtual_recv_empty),
        _row("virtual `send`", r.virtual_send),
        "",
        f"The precompiled codecs of one tick take {r.codec_tick.p50_us:.1f} us at the "
        f"median; cantools' decode of the four sensor frames alone takes {speedup:.1f} "
        "times that. "
        f"Load average (1, 5, 15 min) {before} at the start, {after} at the end.",
    ]  # fmt: skip


def main() -> int:
    """Measure, and put this section into BENCHMARKS.md in place of its previous one."""
    result = measure(lambda message: print(f"bench: {message}", file=sys.stderr, flush=True))
    lines = can_lines(result)
    print("\n".join(lines))
    path = ROOT / "BENCHMARKS.md"
    path.write_text(replace_section(path.read_text(encoding="utf-8"), lines), encoding="utf-8")
    print(f"bench: wrote the CAN section of {path.name}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
