"""The emulated CAN nodes (drivers/can/emulator) as a master sees them on the bus.

Every frame goes over python-can's in-process `virtual` interface. canopen's own client
(SDO, NMT, PDO configuration, BaseNode402) brings a drive up, with the node pumped by a
thread of the test; the rest runs on a deterministic wire that delivers each frame to
the node before returning. Time is injected (`now_ns`), never read from a clock.
"""

from __future__ import annotations

import itertools
import math
import random
import struct
import threading
from collections.abc import Iterator

import can
import canopen
import pytest
from canopen.objectdictionary import ODRecord, ODVariable, datatypes
from hypothesis import given, settings
from hypothesis import strategies as st

from drivers.can.config import DriveConfig
from drivers.can.emulator.drive_node import EmulatedDrive
from drivers.can.emulator.drive_states import DriveState, next_state, state_of_statusword
from drivers.can.emulator.node_faults import NodeFault
from drivers.can.emulator.sensor_node import (
    DEFAULT_CODECS,
    EmulatedSensor,
    angle_readings,
    force_readings,
    imu_readings,
)
from drivers.params.shank_imu import ShankImuParams
from drivers.sim.devices import (
    SimulatedAngleEncoder,
    SimulatedForceSensor,
    SimulatedMotorDrive,
    SimulatedShankImu,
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


def _config() -> DriveConfig:
    return DriveConfig(
        name="ankle_drive",
        channel="drives",
        node_id=NODE_ID,
        product_code=PRODUCT_CODE,
        rated_current_A=RATED_A,
        encoder_counts_per_rev=COUNTS_PER_REV,
    )


def _motor() -> SimulatedMotorDrive:
    return SimulatedMotorDrive(LIMIT_A, COUNTS_PER_REV, 300.0, 0.0, 0.001, random.Random(1))


_channels = itertools.count()


def _channel() -> str:
    return f"emulator-test-{next(_channels)}"


def _frame(can_id: int, data: bytes = b"") -> can.Message:
    return can.Message(arbitration_id=can_id, data=data, is_extended_id=False)


# a deterministic wire --------------------------------------------------------------------


class Wire:
    """A master's bus and the nodes' bus on one virtual channel; `send` returns after
    the nodes have handled the frame, `take` gives what the nodes sent since."""

    def __init__(self) -> None:
        channel = _channel()
        self.master = can.Bus(interface="virtual", channel=channel)
        self.nodes_bus = can.Bus(interface="virtual", channel=channel)
        self.nodes: list[EmulatedDrive | EmulatedSensor] = []
        self.now_ns = 0
        self.bus_off_reports = 0

    def drive(self, motor: SimulatedMotorDrive) -> EmulatedDrive:
        drive = EmulatedDrive(
            _config(),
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
        self.master.send(_frame(can_id, data))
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


@pytest.fixture
def wire() -> Iterator[Wire]:
    w = Wire()
    yield w
    w.close()


def _remap(wire: Wire) -> None:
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


def _bring_up(wire: Wire, motor: SimulatedMotorDrive) -> EmulatedDrive:
    drive = wire.drive(motor)
    wire.take()
    _remap(wire)
    assert wire.sdo_write(0x6060, 0, 10, 1) is None
    wire.send(0x000, bytes((0x01, NODE_ID)))
    for controlword in (CW_SHUTDOWN, CW_SWITCH_ON, CW_ENABLE):
        assert wire.sdo_write(0x6040, 0, controlword, 2) is None
    assert drive.state is DriveState.OPERATION_ENABLED
    wire.take()
    return drive


def _statusword(tpdo1: bytes) -> int:
    return int.from_bytes(tpdo1[:2], "little")


def _state(drive: EmulatedDrive) -> DriveState:
    """The drive's state now (a call, so that the type checker does not narrow it)."""
    return drive.state


def _emcy_code(frame: bytes) -> int:
    return int.from_bytes(frame[:2], "little")


# canopen's client brings the drive up ----------------------------------------------------


def _var(
    name: str, index: int, sub: int, data_type: int, access: str = "rw", default: int | None = None
) -> ODVariable:
    var = ODVariable(name, index, sub)
    var.data_type = data_type
    var.access_type = access
    if default is not None:
        var.default = default
    return var


def _client_od() -> canopen.ObjectDictionary:
    """The master's description of an EPOS4 for canopen (what an EDS file would give)."""
    u8, u16, u32 = datatypes.UNSIGNED8, datatypes.UNSIGNED16, datatypes.UNSIGNED32
    i8, i16, i32 = datatypes.INTEGER8, datatypes.INTEGER16, datatypes.INTEGER32
    od = canopen.ObjectDictionary()  # type: ignore[no-untyped-call]
    for name, index, dtype, access in (
        ("Device type", 0x1000, u32, "ro"),
        ("Device name", 0x1008, datatypes.VISIBLE_STRING, "const"),
        ("Producer heartbeat time", 0x1017, u16, "rw"),
        ("Abort connection option code", 0x6007, i16, "rw"),
        ("Controlword", 0x6040, u16, "rw"),
        ("Statusword", 0x6041, u16, "ro"),
        ("Modes of operation", 0x6060, i8, "rw"),
        ("Modes of operation display", 0x6061, i8, "ro"),
        ("Position actual value", 0x6064, i32, "ro"),
        ("Velocity actual value", 0x606C, i32, "ro"),
        ("Target torque", 0x6071, i16, "rw"),
        ("Supported drive modes", 0x6502, u32, "ro"),
    ):
        od.add_object(_var(name, index, 0, dtype, access))
    records: list[tuple[str, int, list[tuple[str, int, str]]]] = [
        ("Consumer heartbeat", 0x1016, [("Count", u8, "const"), ("Consumer 1", u32, "rw")]),
        (
            "Identity",
            0x1018,
            [("Count", u8, "const"), ("Vendor", u32, "ro"), ("Product code", u32, "ro")],
        ),
        (
            "Motor data",
            0x3001,
            [("Count", u8, "const"), ("Nominal current", u32, "rw"), ("Current limit", u32, "rw")],
        ),
        (
            "Current actual",
            0x30D1,
            [("Count", u8, "const"), ("Averaged", i32, "ro"), ("Current actual", i32, "ro")],
        ),
    ]
    for number, com in ((1, 0x1400), (1, 0x1800), (2, 0x1801)):
        kind = "RPDO" if com < 0x1800 else "TPDO"
        records.append(
            (
                f"{kind}{number} communication",
                com,
                [("Count", u8, "const"), ("COB-ID", u32, "rw"), ("Transmission type", u8, "rw")],
            )
        )
        mapping = [("Count", u8, "rw")] + [(f"Mapped {i}", u32, "rw") for i in range(1, 9)]
        records.append((f"{kind}{number} mapping", com + 0x200, mapping))
    for name, index, members in records:
        record = ODRecord(name, index)
        for sub, (member, dtype, access) in enumerate(members):
            record.add_member(_var(member, index, sub, dtype, access))
        od.add_object(record)
    return od


class Pump:
    """The drive on its own bus, fed every frame by a thread, under a lock."""

    def __init__(self, channel: str, motor: SimulatedMotorDrive) -> None:
        self.bus = can.Bus(interface="virtual", channel=channel)
        self.lock = threading.Condition()
        self.now_ns = 0
        self.handled: list[int] = []
        self.drive = EmulatedDrive(
            _config(),
            motor,
            self.bus.send,
            current_limit_A=LIMIT_A,
            torque_constant_Nm_per_A=0.0335,
        )
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def start(self) -> None:
        self._thread.start()
        with self.lock:
            self.drive.power_on(self.now_ns)

    def _run(self) -> None:
        while not self._stop.is_set():
            msg = self.bus.recv(0.01)
            if msg is not None:
                with self.lock:
                    self.drive.on_frame(msg, self.now_ns)
                    self.handled.append(msg.arbitration_id)
                    self.lock.notify_all()

    def wait_handled(self, can_id: int, count: int) -> None:
        with self.lock:
            assert self.lock.wait_for(lambda: self.handled.count(can_id) >= count, timeout=5.0)

    def stop(self) -> None:
        self._stop.set()
        self._thread.join()
        self.bus.shutdown()


def _frames_until(bus: can.BusABC, wanted: set[int]) -> dict[int, bytes]:
    seen: dict[int, bytes] = {}
    while not wanted <= seen.keys():
        msg = bus.recv(5.0)
        assert msg is not None, f"no frame with {sorted(wanted - seen.keys())} arrived"
        seen[msg.arbitration_id] = bytes(msg.data)
    return seen


def test_canopen_client_brings_the_drive_up_and_runs_pdos() -> None:
    channel = _channel()
    motor = _motor()
    pump = Pump(channel, motor)
    sniffer = can.Bus(interface="virtual", channel=channel)
    network = canopen.Network()
    network.connect(interface="virtual", channel=channel)
    node = canopen.BaseNode402(NODE_ID, _client_od())  # type: ignore[no-untyped-call]
    network.add_node(node)
    try:
        pump.start()
        assert _frames_until(sniffer, {HEARTBEAT})[HEARTBEAT] == b"\x00"  # boot-up
        assert node.sdo[0x1018][2].raw == PRODUCT_CODE
        assert node.sdo[0x1000].raw == 0x0002_0192
        assert node.sdo[0x1008].raw == "EPOS4 (emulated)"  # a segmented upload
        node.sdo.download(0x1017, 0, (10).to_bytes(2, "little"), force_segment=True)
        assert node.sdo[0x1017].raw == 10
        node.sdo[0x1016][1].raw = MASTER_ID << 16 | 50
        node.sdo[0x6007].raw = 1

        node.tpdo.read()  # type: ignore[no-untyped-call]
        node.rpdo.read()  # type: ignore[no-untyped-call]
        with pytest.raises(canopen.SdoAbortedError) as refused:
            node.sdo[0x1A00][1].raw = MAP_POSITION  # while the PDO is valid
        assert refused.value.code == 0x0601_0000
        node.rpdo[1].clear()
        node.rpdo[1].add_variable(0x6040)
        node.rpdo[1].add_variable(0x6071)
        node.tpdo[1].clear()
        node.tpdo[1].add_variable(0x6041)
        node.tpdo[1].add_variable(0x6064)
        node.tpdo[2].clear()
        node.tpdo[2].add_variable(0x606C)
        node.tpdo[2].add_variable(0x30D1, 2)
        for pdo in (node.rpdo[1], node.tpdo[1], node.tpdo[2]):
            pdo.trans_type = 1
            pdo.enabled = True
        node.rpdo.save()  # type: ignore[no-untyped-call]
        node.tpdo.save()  # type: ignore[no-untyped-call]
        assert node.sdo[0x1A00][1].raw == MAP_STATUSWORD
        assert node.sdo[0x1A01][2].raw == MAP_CURRENT
        assert node.sdo[0x1800][1].raw & 0x8000_07FF == TPDO1  # valid again

        node.nmt.state = "OPERATIONAL"
        node.op_mode = "CYCLIC SYNCHRONOUS TORQUE"
        assert node.sdo[0x6061].raw == 10
        node.state = "OPERATION ENABLED"
        assert node.state == "OPERATION ENABLED"

        with pytest.raises(canopen.SdoAbortedError) as refused:
            node.sdo[0x6041].raw = 0
        assert refused.value.code == 0x0601_0002
        with pytest.raises(canopen.SdoAbortedError) as refused:
            node.sdo.upload(0x2FFF, 0)
        assert refused.value.code == 0x0602_0000
        with pytest.raises(canopen.SdoAbortedError) as refused:
            node.sdo[0x6060].raw = 8  # CSP: not emulated
        assert refused.value.code == 0x0609_0030
        with pytest.raises(canopen.SdoAbortedError) as refused:
            node.sdo[0x3001][2].raw = 20_000  # motor data while operation is enabled
        assert refused.value.code == 0x0800_0022

        with pump.lock:
            motor.sample(1.0, 0.001, 0)
        state = motor.read()
        network.sync.transmit()
        tpdos = _frames_until(sniffer, {TPDO1, TPDO2})
        counts = round(state.position_rad * COUNTS_PER_REV / (2 * math.pi))
        rpm = round(state.velocity_rad_s * 60 / (2 * math.pi))
        assert tpdos[TPDO1] == (0x1237).to_bytes(2, "little") + counts.to_bytes(4, "little")
        assert tpdos[TPDO2] == rpm.to_bytes(4, "little") + (0).to_bytes(4, "little")

        node.rpdo[1][0x6040].raw = CW_ENABLE
        node.rpdo[1][0x6071].raw = 500
        node.rpdo[1].transmit()
        pump.wait_handled(RPDO1, 1)
        assert motor.commanded_current_A == 0.0  # held until the next SYNC
        network.sync.transmit()
        pump.wait_handled(SYNC, 2)
        assert motor.commanded_current_A == pytest.approx(0.5 * RATED_A)
    finally:
        network.disconnect()
        pump.stop()
        sniffer.shutdown()


# SYNC, PDOs and the one cycle of command delay ------------------------------------------


def test_tpdos_carry_the_state_as_of_each_sync(wire: Wire) -> None:
    motor = _motor()
    _bring_up(wire, motor)
    motor.reset_encoder(0.0)
    motor.sample(-2.5, 0.001, 0)
    state = motor.read()
    tpdos = wire.sync()
    counts = round(state.position_rad * COUNTS_PER_REV / (2 * math.pi))
    assert _statusword(tpdos[TPDO1]) & 0x6F == 0x27
    assert int.from_bytes(tpdos[TPDO1][2:], "little", signed=True) == counts
    rpm = int.from_bytes(tpdos[TPDO2][:4], "little", signed=True)
    assert rpm == round(state.velocity_rad_s * 60 / (2 * math.pi))
    assert rpm < 0


def test_an_rpdo_is_applied_at_the_next_sync_not_at_once(wire: Wire) -> None:
    motor = _motor()
    _bring_up(wire, motor)
    wire.rpdo(CW_ENABLE, 250)
    assert motor.commanded_current_A == 0.0
    wire.sync()
    assert motor.commanded_current_A == pytest.approx(0.25 * RATED_A)
    motor.sample(0.0, 0.001, 0)
    tpdos = wire.sync()
    assert int.from_bytes(tpdos[TPDO2][4:], "little", signed=True) == 2000  # mA


def test_the_current_saturates_at_the_limit_and_says_so(wire: Wire) -> None:
    motor = _motor()
    _bring_up(wire, motor)
    wire.rpdo(CW_ENABLE, -10_000)  # -80 A asked
    wire.sync()
    assert motor.commanded_current_A == -LIMIT_A
    assert _statusword(wire.sync()[TPDO1]) & 0x0800


def test_pdos_run_only_in_operational(wire: Wire) -> None:
    drive = _bring_up(wire, _motor())
    wire.send(0x000, bytes((0x80, 0)))  # all nodes to pre-operational
    assert TPDO1 not in wire.sync()
    wire.send(0x000, bytes((0x02, NODE_ID)))  # stopped while enabled: 0x6007 = 1 faults
    assert [_emcy_code(f) for f in wire.take_id(EMCY)] == [0x8100]
    assert drive.state is DriveState.FAULT
    wire.send(SDO_REQUEST, bytes((0x40, 0x41, 0x60, 0, 0, 0, 0, 0)))
    assert wire.take() == []  # no SDO in stopped
    wire.send(0x000, bytes((0x01, NODE_ID)))
    assert TPDO1 in wire.sync()


def test_mapping_refused_unless_the_pdo_is_disabled_and_emptied(wire: Wire) -> None:
    wire.drive(_motor())
    assert wire.sdo_write(0x1A00, 0, 0, 1) == 0x0601_0000  # PDO valid
    assert wire.sdo_write(0x1800, 1, TPDO1 | 1 << 31, 4) is None
    assert wire.sdo_write(0x1A00, 1, MAP_POSITION, 4) == 0x0601_0000  # sub-index 0 not 0
    assert wire.sdo_write(0x1A00, 0, 0, 1) is None
    assert wire.sdo_write(0x1A00, 1, 0x6041_0020, 4) == 0x0604_0041  # wrong length
    assert wire.sdo_write(0x1A00, 1, 0x6071_0010, 4) is None  # readable: may be sent
    assert wire.sdo_write(0x1A00, 2, 0x6064_0020, 4) is None
    assert wire.sdo_write(0x1A00, 3, 0x606C_0020, 4) is None
    assert wire.sdo_write(0x1A00, 0, 3, 1) == 0x0604_0042  # 80 bits
    assert wire.sdo_write(0x1800, 1, 0x190, 4) is None  # a new CAN-ID while disabled
    assert wire.sdo_write(0x1800, 1, 0x1A0, 4) == 0x0609_0030  # changed while valid: no
    assert wire.sdo_write(0x1800, 2, 255, 1) == 0x0609_0030  # asynchronous: not emulated
    assert wire.sdo_write(0x6007, 0, 7, 2) == 0x0609_0030
    assert wire.sdo_write(0x1000, 0, 0, 4) == 0x0601_0002
    assert wire.sdo_write(0x1018, 9, 0, 4) == 0x0609_0011
    assert wire.sdo_write(0x6040, 0, 0, 4) == 0x0607_0012  # 4 bytes to a u16


def test_nmt_reset_node_restores_the_factory_mapping(wire: Wire) -> None:
    drive = _bring_up(wire, _motor())
    wire.send(0x000, bytes((0x81, NODE_ID)))
    assert wire.take_id(HEARTBEAT) == [b"\x00"]
    assert drive.state is DriveState.SWITCH_ON_DISABLED
    assert wire.sdo_read(0x1A00, 0) == 1
    assert wire.sdo_read(0x1A00, 1) == MAP_STATUSWORD


# heartbeats ------------------------------------------------------------------------------


def test_heartbeat_producer_beats_at_its_period(wire: Wire) -> None:
    wire.drive(_motor())
    wire.take()
    assert wire.sdo_write(0x1017, 0, 10, 2) is None
    beats = []
    for t_ms in range(1, 36):
        wire.tick(t_ms * MS)
        beats += [t_ms for _ in wire.take_id(HEARTBEAT)]
    assert beats == [10, 20, 30]


@pytest.mark.parametrize(
    ("option", "state"),
    [
        (1, DriveState.FAULT),
        (2, DriveState.SWITCH_ON_DISABLED),
        (3, DriveState.QUICK_STOP_ACTIVE),
    ],
)
def test_heartbeat_loss_acts_per_0x6007(wire: Wire, option: int, state: DriveState) -> None:
    motor = _motor()
    drive = _bring_up(wire, motor)
    assert wire.sdo_write(0x1016, 1, MASTER_ID << 16 | 50, 4) is None
    assert wire.sdo_write(0x6007, 0, option, 2) is None
    wire.rpdo(CW_ENABLE, 400)
    wire.sync()
    assert motor.commanded_current_A > 0.0
    wire.send(MASTER_HEARTBEAT, b"\x05")
    wire.tick(50 * MS)
    assert drive.state is DriveState.OPERATION_ENABLED
    wire.tick(51 * MS)
    assert [_emcy_code(f) for f in wire.take_id(EMCY)] == [0x8130]
    assert drive.state is state
    assert motor.commanded_current_A == 0.0
    assert state_of_statusword(_statusword(wire.sync()[TPDO1])) is state


# faults and fault reset ------------------------------------------------------------------


def test_fault_sends_emcy_sets_the_fault_bit_and_resets_on_the_0x80_edge(wire: Wire) -> None:
    motor = _motor()
    drive = _bring_up(wire, motor)
    wire.rpdo(CW_ENABLE, 400)
    wire.sync()
    drive.inject(NodeFault.EMCY)
    (emcy,) = wire.take_id(EMCY)
    assert _emcy_code(emcy) == 0x2310
    assert emcy[2] & 0x01  # error register: generic error
    assert motor.commanded_current_A == 0.0
    assert _statusword(wire.sync()[TPDO1]) & 0x4F == 0x08
    wire.rpdo(CW_ENABLE, 400)  # a master that insists gets nothing
    wire.sync()
    assert motor.commanded_current_A == 0.0
    wire.rpdo(CW_FAULT_RESET)
    tpdos = wire.sync()  # sampled before the reset is applied
    assert _statusword(tpdos[TPDO1]) & 0x4F == 0x08
    assert _emcy_code(tpdos[EMCY]) == 0x0000  # the error is reset
    assert _state(drive) is DriveState.SWITCH_ON_DISABLED
    for controlword in (CW_SHUTDOWN, CW_SWITCH_ON, CW_ENABLE):
        wire.rpdo(controlword, 400)
        wire.sync()
    assert _state(drive) is DriveState.OPERATION_ENABLED
    assert motor.commanded_current_A == pytest.approx(0.4 * RATED_A)


def test_drive_silent_sends_nothing_but_still_obeys(wire: Wire) -> None:
    motor = _motor()
    _bring_up(wire, motor)
    assert wire.sdo_write(0x1017, 0, 1, 2) is None
    wire.tick(1 * MS)
    wire.take()
    wire.nodes[0].inject(NodeFault.SILENT)
    wire.rpdo(CW_ENABLE, 100)
    wire.sync()
    wire.tick(5 * MS)
    assert wire.take() == []
    assert motor.commanded_current_A == pytest.approx(0.1 * RATED_A)


def test_drive_stuck_repeats_its_last_tpdos(wire: Wire) -> None:
    motor = _motor()
    drive = _bring_up(wire, motor)
    motor.sample(0.5, 0.001, 0)
    before = wire.sync()
    drive.inject(NodeFault.STUCK)
    motor.sample(1.5, 0.001, 1 * MS)
    assert wire.sync()[TPDO1] == before[TPDO1]
    drive.inject(NodeFault.NONE)
    assert wire.sync()[TPDO1] != before[TPDO1]


def test_drive_bus_off_reports_stops_and_acts_per_0x6007(wire: Wire) -> None:
    motor = _motor()
    drive = _bring_up(wire, motor)
    wire.rpdo(CW_ENABLE, 400)
    wire.sync()
    drive.inject(NodeFault.BUS_OFF)
    assert wire.bus_off_reports == 1
    assert drive.state is DriveState.FAULT
    assert motor.commanded_current_A == 0.0
    assert wire.sync() == {}
    drive.inject(NodeFault.NONE)
    assert [_emcy_code(f) for f in wire.take_id(EMCY)] == [0x8140]


def test_a_drive_refuses_nan() -> None:
    drive = EmulatedDrive(
        _config(), _motor(), lambda _m: None, current_limit_A=LIMIT_A, torque_constant_Nm_per_A=0.03
    )
    with pytest.raises(ValueError, match="NaN"):
        drive.inject(NodeFault.NAN)


# sensor nodes ----------------------------------------------------------------------------


def _sensors(wire: Wire) -> tuple[SimulatedAngleEncoder, SimulatedForceSensor, SimulatedShankImu]:
    encoder = SimulatedAngleEncoder(16384)
    force = SimulatedForceSensor(0.0, random.Random(2))
    imu = SimulatedShankImu(ShankImuParams(), random.Random(3))
    encoder.sample(0.25, 0)
    force.sample(812.5, 0)
    for name, can_id, read in (
        ("ankle_encoder", 0x101, angle_readings(encoder)),
        ("load_cell", 0x102, force_readings(force)),
        ("imu", 0x103, imu_readings(imu)),
    ):
        codec = DEFAULT_CODECS[name]
        wire.nodes.append(
            EmulatedSensor(
                name,
                can_id,
                read,
                codec.encode,
                wire.nodes_bus.send,
                nan_frame=codec.out_of_range_frame(),
                on_bus_off=wire.report_bus_off,
            )
        )
    return encoder, force, imu


def test_sensor_nodes_send_the_world_reading_on_each_sync(wire: Wire) -> None:
    encoder, _, imu = _sensors(wire)
    frames = wire.sync()
    assert DEFAULT_CODECS["ankle_encoder"].decode(frames[0x101])["angle_rad"] == pytest.approx(
        encoder.read().angle_rad, abs=1e-6
    )
    assert DEFAULT_CODECS["load_cell"].decode(frames[0x102])["force_N"] == pytest.approx(812.5)
    along = DEFAULT_CODECS["imu"].decode(frames[0x103])["accel_along_shank_m_s2"]
    assert along == pytest.approx(imu.read().accel_along_shank_m_s2, abs=0.01)
    encoder.sample(-0.5, 1 * MS)
    assert DEFAULT_CODECS["ankle_encoder"].decode(wire.sync()[0x101])["angle_rad"] < 0.0


def test_sensor_faults(wire: Wire) -> None:
    encoder, _, _ = _sensors(wire)
    ankle, load, imu = wire.nodes
    assert isinstance(ankle, EmulatedSensor)
    first = wire.sync()
    ankle.inject(NodeFault.STUCK)
    encoder.sample(0.75, 1 * MS)
    assert wire.sync()[0x101] == first[0x101]
    ankle.inject(NodeFault.NAN)
    nan_frame = wire.sync()[0x101]
    assert nan_frame == b"\xff\xff\xff\x7f"  # the largest raw value: 2147 rad
    ankle.inject(NodeFault.SILENT)
    assert 0x101 not in wire.sync()
    load.inject(NodeFault.EMCY)
    (error,) = wire.take()
    assert error.is_error_frame
    assert set(wire.sync()) == {0x103}
    imu.inject(NodeFault.BUS_OFF)
    assert wire.bus_off_reports == 1
    assert wire.sync() == {}
    ankle.inject(NodeFault.NONE)
    assert DEFAULT_CODECS["ankle_encoder"].decode(wire.sync()[0x101])["angle_rad"] == (
        pytest.approx(encoder.read().angle_rad, abs=1e-6)
    )


def test_a_codec_that_encodes_nan_sends_it(wire: Wire) -> None:
    sensor = EmulatedSensor(
        "load_cell",
        0x102,
        lambda: {"force_N": 1.0},
        lambda r: struct.pack("<f", r["force_N"]),
        wire.nodes_bus.send,
    )
    wire.nodes.append(sensor)
    sensor.inject(NodeFault.NAN)
    assert math.isnan(struct.unpack("<f", wire.sync()[0x102])[0])


def test_a_codec_without_nan_needs_a_nan_frame() -> None:
    codec = DEFAULT_CODECS["load_cell"]
    with pytest.raises(ValueError, match="nan_frame"):
        EmulatedSensor("load_cell", 0x102, lambda: {"force_N": 1.0}, codec.encode, print)


# the state machine, under any sequence of controlwords ----------------------------------

_CONTROLWORDS = st.one_of(
    st.sampled_from([0x00, 0x02, 0x06, 0x07, 0x0F, 0x80, 0x86, 0x8F, 0x0B, 0x0E]),
    st.integers(0, 0xFFFF),
)


@settings(max_examples=60, deadline=None)
@given(
    steps=st.lists(
        st.tuples(_CONTROLWORDS, st.integers(-32768, 32767), st.booleans(), st.booleans()),
        max_size=30,
    )
)
def test_any_controlwords_keep_a_valid_state_and_no_current_outside_operation(
    steps: list[tuple[int, int, bool, bool]],
) -> None:
    wire = Wire()
    try:
        motor = _motor()
        drive = wire.drive(motor)
        _remap(wire)
        assert wire.sdo_write(0x6060, 0, 10, 1) is None
        wire.send(0x000, bytes((0x01, NODE_ID)))
        for controlword, torque, by_sdo, fault in steps:
            if fault:
                drive.inject(NodeFault.EMCY)
            if by_sdo:
                assert wire.sdo_write(0x6040, 0, controlword, 2) is None
            else:
                wire.rpdo(controlword, torque)
            tpdos = wire.sync()
            shown = state_of_statusword(_statusword(tpdos[TPDO1]))
            assert shown is not None
            assert state_of_statusword(_statusword(wire.sync()[TPDO1])) is drive.state
            if drive.state is DriveState.OPERATION_ENABLED:
                assert abs(motor.commanded_current_A) <= LIMIT_A
            else:
                assert motor.commanded_current_A == 0.0
    finally:
        wire.close()


@given(st.sampled_from(list(DriveState)), _CONTROLWORDS, _CONTROLWORDS)
def test_only_a_fault_reset_edge_leaves_fault(state: DriveState, cw: int, previous: int) -> None:
    after = next_state(state, cw, previous)
    if state is DriveState.FAULT:
        edge = bool(cw & 0x80) and not previous & 0x80
        assert after is (DriveState.SWITCH_ON_DISABLED if edge else DriveState.FAULT)
    if after is DriveState.OPERATION_ENABLED and state is not after:
        assert state in (
            DriveState.READY_TO_SWITCH_ON,
            DriveState.SWITCHED_ON,
            DriveState.QUICK_STOP_ACTIVE,
        )
        assert cw & 0x8F == 0x0F
    assert after is not DriveState.FAULT or state is DriveState.FAULT


def test_sdo_protocol_errors_answer_their_abort_codes(wire: Wire) -> None:
    def request(*head: int) -> bytes:
        wire.send(SDO_REQUEST, bytes(head).ljust(8, b"\0"))
        (answer,) = wire.take_id(SDO_RESPONSE)
        return answer

    def abort_code(answer: bytes) -> int:
        assert answer[0] == 0x80, answer.hex()
        return int.from_bytes(answer[4:], "little")

    wire.drive(_motor())
    wire.take()
    assert abort_code(request(0xC6, 0x17, 0x10, 0x00, 2)) == 0x0504_0001  # block download
    assert request(0x40, 0x08, 0x10, 0x00)[0] == 0x41  # a segmented upload begins
    assert abort_code(request(0x70)) == 0x0503_0000  # first segment with toggle 1
    assert abort_code(request(0x60)) == 0x0504_0001  # no transfer left to continue
    assert request(0x21, 0x17, 0x10, 0x00, 2)[0] == 0x60  # a segmented download begins
    wire.tick(1_000 * MS)
    assert wire.take() == []
    wire.tick(1_001 * MS + 1)
    (stalled,) = wire.take_id(SDO_RESPONSE)
    assert abort_code(stalled) == 0x0504_0000
    assert stalled[1:4] == bytes((0x17, 0x10, 0x00))


def test_an_rpdo_of_the_wrong_length_is_dropped_with_an_emcy(wire: Wire) -> None:
    motor = _motor()
    _bring_up(wire, motor)
    wire.send(RPDO1, bytes((CW_ENABLE, 0, 0xF4)))  # 3 bytes for a 4-byte mapping
    frames = wire.sync()
    assert _emcy_code(frames[EMCY]) == 0x8210
    assert motor.commanded_current_A == 0.0
