"""canopen's own client (SDO, NMT, PDO configuration, BaseNode402) brings an emulated
drive up and runs its PDOs, over python-can's in-process `virtual` interface, with the
node pumped by a thread of the test (tests/emulated_wire.py has what the master knows).
"""

from __future__ import annotations

import math
import threading

import can
import canopen
import pytest
from canopen.objectdictionary import ODRecord, ODVariable, datatypes

from drivers.can.emulator.drive_node import EmulatedDrive
from drivers.sim.devices import (
    SimulatedMotorDrive,
)
from tests.emulated_wire import (
    COUNTS_PER_REV,
    CW_ENABLE,
    HEARTBEAT,
    LIMIT_A,
    MAP_CURRENT,
    MAP_POSITION,
    MAP_STATUSWORD,
    MASTER_ID,
    NODE_ID,
    PRODUCT_CODE,
    RATED_A,
    RPDO1,
    SYNC,
    TPDO1,
    TPDO2,
    drive_config,
    make_motor,
    next_channel,
)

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
            drive_config(),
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
    channel = next_channel()
    motor = make_motor()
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
