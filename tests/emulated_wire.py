"""A master's view of emulated CAN nodes, for the emulator's tests: what the master knows
of the drive (its IDs and mapping, written down here and not taken from the emulator),
and a deterministic wire on python-can's in-process `virtual` interface that delivers
each frame to the nodes before it returns. Time is injected (`now_ns`), never read from
a clock.
"""

from __future__ import annotations

import contextlib
import itertools
import random
from collections.abc import Iterator

import can

from drivers.can.config import DriveConfig
from drivers.can.emulator.drive_node import EmulatedDrive
from drivers.can.emulator.drive_states import DriveState
from drivers.can.emulator.sensor_node import (
    EmulatedSensor,
)
from drivers.sim.devices import (
    SimulatedMotorDrive,
)

NODE_ID = 1
MASTER_ID = 127
PRODUCT_CODE = 0x6050_0000
RATED_A = 8.0
LIMIT_A = 30.0
COUNTS_PER_REV = 4096
MS = 1_000_000

# What the master knows of the drive, written down here and not taken from the emulator.
SYNC, EMCY, TPDO1, TPDO2, RPDO1 = 0x080, 0x081, 0x181, 0x281, 0x201
SDO_REQUEST, SDO_RESPONSE, HEARTBEAT, MASTER_HEARTBEAT = 0x601, 0x581, 0x701, 0x77F
MAP_CONTROLWORD, MAP_TARGET_TORQUE = 0x6040_0010, 0x6071_0010
MAP_STATUSWORD, MAP_POSITION = 0x6041_0010, 0x6064_0020
MAP_VELOCITY, MAP_CURRENT = 0x606C_0020, 0x30D1_0220
CW_SHUTDOWN, CW_SWITCH_ON, CW_ENABLE, CW_FAULT_RESET = 0x06, 0x07, 0x0F, 0x80


def drive_config() -> DriveConfig:
    return DriveConfig(
        name="ankle_drive",
        channel="drives",
        node_id=NODE_ID,
        product_code=PRODUCT_CODE,
        rated_current_A=RATED_A,
        encoder_counts_per_rev=COUNTS_PER_REV,
    )


def make_motor() -> SimulatedMotorDrive:
    return SimulatedMotorDrive(LIMIT_A, COUNTS_PER_REV, 300.0, 0.0, 0.001, random.Random(1))


_channels = itertools.count()


def next_channel() -> str:
    return f"emulator-test-{next(_channels)}"


def bare_frame(can_id: int, data: bytes = b"") -> can.Message:
    return can.Message(arbitration_id=can_id, data=data, is_extended_id=False)


# a deterministic wire --------------------------------------------------------------------


class Wire:
    """A master's bus and the nodes' bus on one virtual channel; `send` returns after
    the nodes have handled the frame, `take` gives what the nodes sent since."""

    def __init__(self) -> None:
        channel = next_channel()
        self.master = can.Bus(interface="virtual", channel=channel)
        self.nodes_bus = can.Bus(interface="virtual", channel=channel)
        self.nodes: list[EmulatedDrive | EmulatedSensor] = []
        self.now_ns = 0
        self.bus_off_reports = 0

    def drive(self, motor: SimulatedMotorDrive) -> EmulatedDrive:
        drive = EmulatedDrive(
            drive_config(),
            motor,
            self.nodes_bus.send,
            current_limit_A=LIMIT_A,
            torque_constant_Nm_per_A=0.0335,
            on_bus_off=self.report_bus_off,
        )
        self.nodes.append(drive)
        drive.power_on(self.now_ns)
        return drive

    def report_bus_off(self) -> None:
        self.bus_off_reports += 1

    def send(self, can_id: int, data: bytes = b"") -> None:
        self.master.send(bare_frame(can_id, data))
        while (msg := self.nodes_bus.recv(0)) is not None:
            for node in self.nodes:
                node.on_frame(msg, self.now_ns)

    def tick(self, now_ns: int) -> None:
        self.now_ns = now_ns
        for node in self.nodes:
            node.tick(now_ns)

    def take(self) -> list[can.Message]:
        frames = []
        while (msg := self.master.recv(0)) is not None:
            frames.append(msg)
        return frames

    def take_id(self, can_id: int) -> list[bytes]:
        return [bytes(m.data) for m in self.take() if m.arbitration_id == can_id]

    def sdo_write(self, index: int, sub: int, value: int, size: int) -> int | None:
        """An expedited download; the abort code, or None when it was accepted."""
        head = 0x23 | (4 - size) << 2
        data = bytes((head,)) + index.to_bytes(2, "little") + bytes((sub,))
        self.send(SDO_REQUEST, data + value.to_bytes(4, "little", signed=value < 0))
        (answer,) = self.take_id(SDO_RESPONSE)
        return int.from_bytes(answer[4:], "little") if answer[0] == 0x80 else None

    def sdo_read(self, index: int, sub: int) -> int:
        self.send(
            SDO_REQUEST, bytes((0x40,)) + index.to_bytes(2, "little") + bytes((sub, 0, 0, 0, 0))
        )
        (answer,) = self.take_id(SDO_RESPONSE)
        assert answer[0] & 0xE3 == 0x43, f"not an expedited upload: {answer.hex()}"
        return int.from_bytes(answer[4 : 8 - (answer[0] >> 2 & 3)], "little")

    def rpdo(self, controlword: int, torque_per_mille: int = 0) -> None:
        data = controlword.to_bytes(2, "little") + torque_per_mille.to_bytes(
            2, "little", signed=True
        )
        self.send(RPDO1, data)

    def sync(self) -> dict[int, bytes]:
        """One SYNC; the TPDOs (and anything else) the nodes answered, by CAN-ID."""
        self.send(SYNC)
        return {m.arbitration_id: bytes(m.data) for m in self.take()}

    def close(self) -> None:
        self.master.shutdown()
        self.nodes_bus.shutdown()


@contextlib.contextmanager
def open_wire() -> Iterator[Wire]:
    """A `Wire`, closed at the end of the block."""
    w = Wire()
    try:
        yield w
    finally:
        w.close()


def remap(wire: Wire) -> None:
    """The rig's mapping, with the COB-ID bit 31 dance, as a master does it."""
    for com, mapping, cob_id, entries in (
        (0x1400, 0x1600, RPDO1, (MAP_CONTROLWORD, MAP_TARGET_TORQUE)),
        (0x1800, 0x1A00, TPDO1, (MAP_STATUSWORD, MAP_POSITION)),
        (0x1801, 0x1A01, TPDO2, (MAP_VELOCITY, MAP_CURRENT)),
    ):
        assert wire.sdo_write(com, 1, cob_id | 1 << 31, 4) is None
        assert wire.sdo_write(com, 2, 1, 1) is None
        assert wire.sdo_write(mapping, 0, 0, 1) is None
        for sub, entry in enumerate(entries, start=1):
            assert wire.sdo_write(mapping, sub, entry, 4) is None
        assert wire.sdo_write(mapping, 0, len(entries), 1) is None
        assert wire.sdo_write(com, 1, cob_id, 4) is None


def bring_up_drive(wire: Wire, motor: SimulatedMotorDrive) -> EmulatedDrive:
    drive = wire.drive(motor)
    wire.take()
    remap(wire)
    assert wire.sdo_write(0x6060, 0, 10, 1) is None
    wire.send(0x000, bytes((0x01, NODE_ID)))
    for controlword in (CW_SHUTDOWN, CW_SWITCH_ON, CW_ENABLE):
        assert wire.sdo_write(0x6040, 0, controlword, 2) is None
    assert drive.state is DriveState.OPERATION_ENABLED
    wire.take()
    return drive


def statusword_of(tpdo1: bytes) -> int:
    return int.from_bytes(tpdo1[:2], "little")


def state_of(drive: EmulatedDrive) -> DriveState:
    """The drive's state now (a call, so that the type checker does not narrow it)."""
    return drive.state


def emcy_code_of(frame: bytes) -> int:
    return int.from_bytes(frame[:2], "little")
