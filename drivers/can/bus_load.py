"""The bus load of the CAN rig: bits per 1 ms cycle on each channel, against its capacity.

Arithmetic only, from what a RIG.toml's `[can]` puts on each channel per cycle, as the
backend sends and expects it (drivers/can/cycle.py, devices.py, bringup.py):

- SYNC (no data) on every channel, from the loop;
- per drive on its channel: RPDO1 (4 bytes), TPDO1 (6) and TPDO2 (8) every SYNC;
- one frame per sensor node on the sensor channel, of its DBC message's length;
- heartbeats (1 byte), amortised per cycle: the master's on the drives' channels every
  `can.master.heartbeat_period_ms`, each drive's every `heartbeat_period_ms`;
- EMCY none (a drive sends one only when something went wrong); SDO none after bring-up.

A frame's length on the wire is CAN 2.0's: for an 11-bit identifier SOF, identifier,
RTR, IDE, r0, DLC, the data, CRC and its delimiter, ACK slot and delimiter, EOF, then
the 3 bits of interframe space before the next frame, 47 + 8 n bits for n data bytes.
Bit stuffing (a bit of opposite value after five equal ones) applies from SOF to the
end of the CRC, 34 + 8 n bits: nominal counts none, worst case the most that region can
hold, floor((34 + 8 n - 1) / 4) (Davis et al. 2007, "Controller Area Network (CAN)
schedulability analysis: refuted, revisited and revised", eq. 4). The one-bus
alternative puts every channel's frames on one bus with one SYNC and one master
heartbeat.

`check_cycle` refuses, when the backend opens, a config whose cycle cannot work: a
channel whose frames take more than the cycle's bits even without stuffing, or a
`can.master.drain_budget_us` shorter than a channel's answers take on the wire, without
stuffing, after SYNC (every cycle would end with frames still out).
Dataflow position: start-up (CanBackend.open); docs/hardware.md and BENCHMARKS.md §8
quote it.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

from drivers.can.config import CanConfig, CanConfigError
from drivers.can.pdo import RPDO1, TPDO1, TPDO2
from drivers.can.sensor_codecs import SensorCodec, load_sensor_codecs

CYCLE_S = 0.001
INTERFRAME_BITS = 3
STANDARD_FIXED_BITS = 44
"""SOF 1, identifier 11, RTR 1, IDE 1, r0 1, DLC 4, CRC 15, CRC delimiter 1, ACK 2, EOF 7."""
STANDARD_STUFFED_BITS = 34
"""The fixed bits from SOF to the end of the CRC, where stuffing applies."""
EXTENDED_FIXED_BITS = 64
"""A 29-bit identifier adds SRR, IDE and 18 identifier bits; r1 replaces RTR's place."""
EXTENDED_STUFFED_BITS = 54
HEARTBEAT_BYTES = 1
SYNC_BYTES = 0


def frame_bits(data_bytes: int, worst_case: bool = False, extended: bool = False) -> int:
    """Bits a data frame occupies on the bus, interframe space included; stuff bits
    none (nominal) or as many as can be (`worst_case`)."""
    if not 0 <= data_bytes <= 8:
        raise ValueError(f"a CAN 2.0 frame carries 0 to 8 data bytes, not {data_bytes}")
    fixed, stuffed = (
        (EXTENDED_FIXED_BITS, EXTENDED_STUFFED_BITS)
        if extended
        else (STANDARD_FIXED_BITS, STANDARD_STUFFED_BITS)
    )
    bits = fixed + 8 * data_bytes + INTERFRAME_BITS
    if worst_case:
        bits += (stuffed + 8 * data_bytes - 1) // 4
    return bits


@dataclass(frozen=True, slots=True)
class CycleFrame:
    """One kind of frame on a channel and how often it comes per cycle."""

    what: str
    data_bytes: int
    per_cycle: float
    """1 for a frame of every SYNC; a heartbeat every 10 ms is 0.1."""
    answers_sync: bool = False
    """A TPDO or sensor frame: the drain waits for it after the SYNC."""
    extended: bool = False

    def bits(self, worst_case: bool = False) -> float:
        return self.per_cycle * frame_bits(self.data_bytes, worst_case, self.extended)


@dataclass(frozen=True, slots=True)
class ChannelLoad:
    name: str
    bitrate: int
    frames: tuple[CycleFrame, ...]

    @property
    def capacity_bits(self) -> float:
        """Bits the channel carries in one cycle."""
        return self.bitrate * CYCLE_S

    def bits(self, worst_case: bool = False) -> float:
        return sum(f.bits(worst_case) for f in self.frames)

    def share(self, worst_case: bool = False) -> float:
        return self.bits(worst_case) / self.capacity_bits

    def frames_per_cycle(self) -> float:
        return sum(f.per_cycle for f in self.frames)

    def sync_to_answers_us(self, worst_case: bool = False) -> float:
        """From the start of SYNC to the end of the cycle's last answer when they follow
        back to back: the least time the drain needs for this channel's frames."""
        bits = sum(f.bits(worst_case) for f in self.frames if f.answers_sync or f.what == "SYNC")
        return bits / self.bitrate * 1e6


def _sync() -> CycleFrame:
    return CycleFrame("SYNC", SYNC_BYTES, 1.0)


def channel_loads(
    config: CanConfig, codecs: Mapping[str, SensorCodec] | None = None
) -> list[ChannelLoad]:
    """Every configured channel's frames per cycle, as the backend puts them there;
    `codecs`: the sensors' (default: compiled from the config's DBC)."""
    cycle_ms = CYCLE_S * 1e3
    frames: dict[str, list[CycleFrame]] = {name: [_sync()] for name in config.channels}
    master_period_ms = config.master.heartbeat_period_ms
    for name in sorted({d.channel for d in config.drives.values()}):
        frames[name].append(
            CycleFrame("master heartbeat", HEARTBEAT_BYTES, cycle_ms / master_period_ms)
        )
    for drive in config.drives.values():
        on = frames[drive.channel]
        on.append(CycleFrame(f"RPDO1 of {drive.name}", RPDO1.size, 1.0))
        on.append(CycleFrame(f"TPDO1 of {drive.name}", TPDO1.size, 1.0, answers_sync=True))
        on.append(CycleFrame(f"TPDO2 of {drive.name}", TPDO2.size, 1.0, answers_sync=True))
        on.append(
            CycleFrame(
                f"heartbeat of {drive.name}", HEARTBEAT_BYTES, cycle_ms / drive.heartbeat_period_ms
            )
        )
    for role, codec in (load_sensor_codecs(config) if codecs is None else codecs).items():
        frames[config.sensor_channel].append(
            CycleFrame(
                f"{codec.message} of {role}",
                codec.length,
                1.0,
                answers_sync=True,
                extended=codec.is_extended_id,
            )
        )
    return [
        ChannelLoad(name, config.channels[name].bitrate, tuple(frames[name]))
        for name in config.channels
    ]


def one_bus(loads: list[ChannelLoad], bitrate: int | None = None) -> ChannelLoad:
    """Every channel's frames on one bus: one SYNC, one master heartbeat, at `bitrate`
    (default: the slowest channel's)."""
    merged: list[CycleFrame] = [_sync()]
    master_seen = False
    for load in loads:
        for frame in load.frames:
            if frame.what == "SYNC":
                continue
            if frame.what == "master heartbeat":
                if master_seen:
                    continue
                master_seen = True
            merged.append(frame)
    rate = bitrate if bitrate is not None else min(load.bitrate for load in loads)
    return ChannelLoad("one bus", rate, tuple(merged))


def check_cycle(config: CanConfig, codecs: Mapping[str, SensorCodec] | None = None) -> None:
    """CanConfigError naming the field when a channel cannot carry its 1 ms cycle, or the
    drain's budget is shorter than a channel's answers take after SYNC (both nominal:
    with stuffing they take longer still)."""
    budget_us = config.master.drain_budget_us
    for load in channel_loads(config, codecs):
        bits, capacity = load.bits(), load.capacity_bits
        if bits > capacity:
            raise CanConfigError(
                f"can.channels.{load.name}",
                f"its cycle's {load.frames_per_cycle():.1f} frames take {bits:.0f} bits, "
                f"more than the {capacity:.0f} a {CYCLE_S * 1e3:g} ms cycle carries at "
                f"{load.bitrate} bit/s even without stuffing: raise the bitrate or put "
                "the drives and the sensors on channels of their own",
            )
        answers_us = load.sync_to_answers_us()
        if budget_us < answers_us:
            raise CanConfigError(
                "can.master.drain_budget_us",
                f"{budget_us} us is shorter than the {answers_us:.0f} us that SYNC and the "
                f"answers on channel {load.name!r} take on the wire at {load.bitrate} "
                "bit/s without stuffing: every cycle would end with frames still out",
            )
