"""The CAN backend (drivers/can/backend.py) against the emulated drives and sensor nodes.

Every frame goes over python-can; the nodes of drivers/can/emulator answer on a
deterministic wire (tests/can_wire.py) before the backend's send returns, with the
simulated world behind them, one period per SYNC. What the backend is expected to put
on the wire is written down here from the CiA 402 and DBC layouts, not taken from it.
"""

from __future__ import annotations

import dataclasses
import math
import struct
import time
from collections.abc import Iterator

import can
import pytest

from drivers.backends import SimSettings, open_backend
from drivers.can.backend import CanBackend
from drivers.can.bringup import BringUpError, DriveBringUpError
from drivers.can.config import CanConfigError
from drivers.can.emulator.drive_states import DriveState
from drivers.can.emulator.node_faults import NodeFault
from drivers.can.error_frames import ControllerStatus, ErrorClass, error_data
from drivers.interfaces import BackendFault
from server.normative import normative_curves
from server.rig_loop import bring_up
from tests.can_wire import EmulatedCanRig, register_wire, wire_config, with_drives

MS_S = 0.001
RATED_A = 8.0  # rated_current_A of both drives in examples/rig-emulated.toml
ANKLE_RPDO1, BOWDEN_RPDO1, ANKLE_EMCY = 0x201, 0x202, 0x081
MASTER_HEARTBEAT = 0x77F
CW_ENABLE_OPERATION, CW_SHUTDOWN = 0x0F, 0x06


@pytest.fixture
def rig(monkeypatch: pytest.MonkeyPatch) -> Iterator[EmulatedCanRig]:
    register_wire(monkeypatch)
    with EmulatedCanRig(wire_config()) as emulated:
        yield emulated


class Master:
    """A brought-up backend and the tick time it has reached."""

    def __init__(self, rig: EmulatedCanRig) -> None:
        self.rig = rig
        self.backend = CanBackend(rig.config)
        bring_up(self.backend)
        self.seq = 0

    def cycle(self, ankle_A: float = 0.0, bowden_A: float = 0.0) -> None:
        """One tick as the server runs it: sync, then one write per drive."""
        self.backend.sync(self.seq * MS_S)
        self.seq += 1
        devices = self.backend.devices
        devices.ankle_drive.command_current(ankle_A)
        devices.bowden_drive.command_current(bowden_A)

    def run(self, cycles: int, ankle_A: float = 0.0, bowden_A: float = 0.0) -> None:
        for _ in range(cycles):
            self.cycle(ankle_A, bowden_A)


@pytest.fixture
def master(rig: EmulatedCanRig) -> Iterator[Master]:
    m = Master(rig)
    yield m
    m.backend.close()


def _frames(bus: can.BusABC) -> list[can.Message]:
    frames = []
    while (msg := bus.recv(0.0)) is not None:
        frames.append(msg)
    return frames


def _fault(backend: CanBackend) -> BackendFault:
    fault = backend.check()
    assert fault is not None, "no fault reported"
    return fault


# bring-up ---------------------------------------------------------------------------------


def test_bring_up_reaches_operation_enabled(rig: EmulatedCanRig) -> None:
    sniffer = rig.sniffer("drives")
    master = Master(rig)
    try:
        for drive in rig.drives.values():
            assert drive.state is DriveState.OPERATION_ENABLED
            assert drive.od.value(0x6060) == 10  # CST
            assert drive.od.value(0x6007) == 2  # disable voltage on heartbeat loss
            assert drive.od.value(0x1016, 1) == 127 << 16 | 50
            assert drive.od.value(0x1017) == 10
        _frames(sniffer)  # those of bring-up
        master.cycle()
        tpdo1 = [m for m in _frames(sniffer) if m.arbitration_id in (0x181, 0x182)]
        assert len(tpdo1) == 2
        for msg in tpdo1:
            (statusword,) = struct.unpack_from("<H", msg.data)
            assert statusword & 0x6F == 0x27  # operation enabled, as the master sees it
        assert master.backend.check() is None
        assert master.backend.kind == "can"
        assert master.backend.simulation is None
    finally:
        master.backend.close()
        sniffer.shutdown()


def test_a_missing_drive_is_named_with_its_step(monkeypatch: pytest.MonkeyPatch) -> None:
    register_wire(monkeypatch)
    with EmulatedCanRig(wire_config(), drives=("ankle_drive",)) as rig:
        backend = CanBackend(rig.config)
        with pytest.raises(DriveBringUpError) as caught:
            bring_up(backend)
        assert (caught.value.node, caught.value.step) == ("bowden_drive", "identity")
        assert "no answer" in caught.value.detail
        assert "bowden_drive: identity:" in str(caught.value)
        with pytest.raises(RuntimeError, match="closed"):
            backend.sync(0.0)  # a failed bring-up leaves the buses closed


def test_a_wrong_identity_is_named_with_its_step(rig: EmulatedCanRig) -> None:
    with pytest.raises(DriveBringUpError) as caught:
        bring_up(CanBackend(with_drives(rig.config, product_code=0x1234)))
    assert (caught.value.node, caught.value.step) == ("ankle_drive", "identity")
    assert caught.value.detail == "0x1018:02 is 0x60500000, the config says 0x00001234"


def test_a_refused_sdo_write_is_named_with_its_step(rig: EmulatedCanRig) -> None:
    rig.drives["bowden_drive"].od.entry(0x6007, 0).high = 1  # a drive without option 2
    with pytest.raises(DriveBringUpError) as caught:
        bring_up(CanBackend(rig.config))
    assert (caught.value.node, caught.value.step) == ("bowden_drive", "abort connection option")
    assert "writing 0x6007:00 = 0x2 refused: SDO abort 0x06090031" in caught.value.detail


def test_a_missing_sensor_node_is_named_at_its_first_frame(rig: EmulatedCanRig) -> None:
    rig.sensors["imu"].inject(NodeFault.SILENT)
    with pytest.raises(BringUpError) as caught:
        bring_up(CanBackend(rig.config))
    assert (caught.value.node, caught.value.step) == ("imu", "first frames")
    assert rig.drives["ankle_drive"].state is not DriveState.OPERATION_ENABLED  # left disabled


def test_a_channel_that_cannot_open_is_named(rig: EmulatedCanRig) -> None:
    channels = dict(rig.config.channels)
    channels["sensors"] = dataclasses.replace(channels["sensors"], interface="no-such-interface")
    backend = CanBackend(dataclasses.replace(rig.config, channels=channels))
    with pytest.raises(BringUpError, match=r"can\.channels\.sensors: open: no-such-interface"):
        backend.open()


def test_a_drain_budget_shorter_than_the_answers_is_refused_before_any_bus_opens(
    rig: EmulatedCanRig,
) -> None:
    master = dataclasses.replace(rig.config.master, drain_budget_us=300)
    backend = CanBackend(dataclasses.replace(rig.config, master=master))
    with pytest.raises(CanConfigError, match=r"can\.master\.drain_budget_us: 300 us is shorter"):
        backend.open()
    assert rig.syncs == 0  # nothing reached the bus
    assert rig.drives["ankle_drive"].state is not DriveState.OPERATION_ENABLED


# the cycle --------------------------------------------------------------------------------


def test_a_sync_cycle_reads_the_drives_and_sensors_in_si(master: Master) -> None:
    master.run(20, ankle_A=3.0, bowden_A=-2.0)  # let the world move a little
    before_ns = time.monotonic_ns()
    master.cycle()
    after_ns = time.monotonic_ns()
    world, devices = master.rig.world, master.backend.devices
    for drive, simulated in (
        (devices.ankle_drive, world.ankle_drive),
        (devices.bowden_drive, world.bowden_drive),
    ):
        state, truth = drive.read(), simulated.read()
        assert state.position_rad == pytest.approx(truth.position_rad, rel=1e-9, abs=1e-12)
        assert state.velocity_rad_s == pytest.approx(truth.velocity_rad_s, abs=math.pi / 60)
        assert state.current_A == pytest.approx(truth.current_A, abs=5e-4)
        assert before_ns <= state.time_ns <= after_ns  # CLOCK_MONOTONIC at drain
    assert devices.ankle_drive.read().current_A == pytest.approx(3.0, abs=0.1)
    assert devices.bowden_drive.read().current_A == pytest.approx(-2.0, abs=0.2)
    angle = devices.ankle_encoder.read()
    assert angle.angle_rad == pytest.approx(world.ankle_encoder.read().angle_rad, abs=5e-6)
    assert before_ns <= angle.time_ns <= after_ns
    knee = devices.knee_encoder.read().angle_rad
    assert knee == pytest.approx(world.knee_encoder.read().angle_rad, abs=5e-6)
    force = devices.bowden_force_sensor.read().force_N
    assert force == pytest.approx(world.force_sensor.read().force_N, abs=5e-3)
    imu, imu_truth = devices.shank_imu.read(), world.imu.read()
    assert imu.angular_velocity_rad_s == pytest.approx(imu_truth.angular_velocity_rad_s, abs=5e-4)
    assert imu.accel_forward_m_s2 == pytest.approx(imu_truth.accel_forward_m_s2, abs=2.5e-3)
    assert imu.accel_along_shank_m_s2 == pytest.approx(imu_truth.accel_along_shank_m_s2, abs=2.5e-3)
    assert 5.0 < imu.accel_along_shank_m_s2 < 15.0  # gravity along the shank: SI, not raw
    assert master.backend.cycle.missing == 0
    assert master.backend.check() is None


def test_command_current_puts_rpdo1_on_the_wire_applied_at_the_next_sync(
    master: Master,
) -> None:
    sniffer = master.rig.sniffer("drives")
    try:
        master.backend.sync(0.0)
        _frames(sniffer)
        motor = master.rig.world.ankle_drive
        devices = master.backend.devices
        devices.ankle_drive.command_current(2.0)
        devices.bowden_drive.command_current(100.0)  # past the Bowden drive's 40 A
        sent = {m.arbitration_id: bytes(m.data) for m in _frames(sniffer)}
        assert sent[ANKLE_RPDO1] == struct.pack("<Hh", CW_ENABLE_OPERATION, 250)  # 2 A of 8 A
        assert sent[BOWDEN_RPDO1] == struct.pack("<Hh", CW_ENABLE_OPERATION, 5000)  # 40 A
        assert motor.commanded_current_A == 0.0  # held by the drive until the next SYNC
        master.backend.sync(MS_S)
        assert motor.commanded_current_A == pytest.approx(2.0)
        assert master.rig.world.bowden_drive.commanded_current_A == pytest.approx(40.0)
        devices.ankle_drive.command_current(math.nan)
        sent = {m.arbitration_id: bytes(m.data) for m in _frames(sniffer)}
        assert sent[ANKLE_RPDO1] == struct.pack("<Hh", CW_ENABLE_OPERATION, 0)
    finally:
        sniffer.shutdown()


def test_the_master_heartbeat_comes_every_period_of_tick_time(master: Master) -> None:
    sniffer = master.rig.sniffer("drives")
    try:
        beats = []
        for _ in range(35):
            seq = master.seq
            master.cycle()
            frames = _frames(sniffer)
            assert frames[0].arbitration_id == 0x080  # SYNC first, at the deadline
            beats += [seq for m in frames if m.arbitration_id == MASTER_HEARTBEAT]
        assert beats == [0, 10, 20, 30]
    finally:
        sniffer.shutdown()


def test_without_the_loop_the_drives_disable_themselves(master: Master) -> None:
    master.run(30, ankle_A=4.0)
    motor = master.rig.world.ankle_drive
    assert motor.commanded_current_A == pytest.approx(4.0)
    master.rig.tick_nodes(master.rig.world.time_ns + 60_000_000)  # no SYNC, no heartbeat
    assert motor.commanded_current_A == 0.0
    assert master.rig.drives["ankle_drive"].state is DriveState.SWITCH_ON_DISABLED


def test_a_silent_node_keeps_its_old_reading_and_time(master: Master) -> None:
    master.run(5)
    devices = master.backend.devices
    old = devices.bowden_force_sensor.read()
    master.rig.sensors["load_cell"].inject(NodeFault.SILENT)
    master.run(3)
    assert devices.bowden_force_sensor.read() == old
    assert devices.ankle_encoder.read().time_ns > old.time_ns
    assert master.backend.cycle.missing == 1
    assert master.backend.check() is None  # the server's stale check reports it
    counts = master.backend.counts  # each of the 3 cycles lacked the load cell's frame
    assert (counts.late_frames, counts.short_cycles, counts.bad_frames) == (3, 3, 0)


# faults -----------------------------------------------------------------------------------


def test_an_emcy_is_a_drive_fault_naming_the_drive_and_code(master: Master) -> None:
    master.run(3, ankle_A=2.0)
    master.rig.drives["ankle_drive"].inject(NodeFault.EMCY)  # over-current, 0x2310
    master.cycle(ankle_A=2.0)
    fault = _fault(master.backend)
    assert fault.code == "drive_fault"
    assert fault.detail.startswith("ankle_drive: EMCY 0x2310")
    sniffer = master.rig.sniffer("drives")
    try:
        master.backend.devices.ankle_drive.command_current(2.0)
        rpdo = [m for m in _frames(sniffer) if m.arbitration_id == ANKLE_RPDO1]
        assert struct.unpack("<Hh", rpdo[0].data)[1] == 0  # a latched fault sends zero
    finally:
        sniffer.shutdown()


def test_after_the_operators_reset_a_faulted_drive_is_enabled_again(master: Master) -> None:
    master.run(3)
    drive = master.rig.drives["ankle_drive"]
    drive.inject(NodeFault.EMCY)
    master.run(2)
    assert _fault(master.backend).code == "drive_fault"
    master.backend.clear_faults()
    master.run(20)
    assert drive.state is DriveState.OPERATION_ENABLED
    assert master.backend.check() is None
    master.run(2, ankle_A=1.0)
    assert master.rig.world.ankle_drive.commanded_current_A == pytest.approx(1.0)


def test_a_fault_in_the_statusword_is_a_drive_fault(master: Master) -> None:
    master.run(3)
    master.rig.drives["bowden_drive"].state = DriveState.FAULT  # no EMCY on the wire
    master.cycle()
    fault = _fault(master.backend)
    assert fault.code == "drive_fault"
    assert fault.detail.startswith("bowden_drive: statusword 0x")
    assert fault.detail.endswith(": fault")


@pytest.mark.parametrize(
    ("error_class", "data", "what"),
    [
        (ErrorClass.BUS_OFF, error_data(), "bus off"),
        (ErrorClass.CONTROLLER, error_data(ControllerStatus.RX_PASSIVE), "rx passive"),
        (ErrorClass.PROTOCOL | ErrorClass.BUS_ERROR, error_data(), "protocol"),
    ],
)
def test_an_error_frame_is_a_bus_error_naming_the_channel(
    master: Master, error_class: int, data: bytes, what: str
) -> None:
    master.run(2)
    frame = can.Message(arbitration_id=error_class, data=data, is_error_frame=True)
    master.rig.send_from_node("sensors", frame)
    master.cycle()
    fault = _fault(master.backend)
    assert fault.code == "bus_error"
    assert fault.detail.startswith("sensors: error frame: ")
    assert what in fault.detail


def test_a_restart_after_bus_off_is_no_fault(master: Master) -> None:
    restarted = can.Message(
        arbitration_id=ErrorClass.RESTARTED, data=error_data(), is_error_frame=True
    )
    master.rig.send_from_node("drives", restarted)
    master.run(2)
    assert master.backend.check() is None


@pytest.mark.parametrize(
    ("state", "what"), [(can.BusState.ERROR, "bus-off"), (can.BusState.PASSIVE, "error passive")]
)
def test_a_bus_state_past_error_active_is_a_bus_error(
    master: Master, state: can.BusState, what: str
) -> None:
    master.run(2)
    master.rig.master_buses[master.rig.config.channels["drives"].channel].state = state
    master.cycle()
    assert _fault(master.backend) == BackendFault("bus_error", f"drives: {what}")


def test_a_refused_send_is_a_bus_error_and_never_retried(master: Master) -> None:
    master.run(2)
    bus = master.rig.master_buses[master.rig.config.channels["drives"].channel]
    bus.fail_sends = True
    master.backend.devices.ankle_drive.command_current(1.0)  # returns; does not raise
    fault = _fault(master.backend)
    assert fault.code == "bus_error"
    assert fault.detail == "drives: sending RPDO1 of ankle_drive failed: Transmit buffer full"


def test_a_bus_that_is_gone_is_a_bus_error_not_an_exception(master: Master) -> None:
    master.run(2)
    master.rig.master_buses[master.rig.config.channels["sensors"].channel].shutdown()
    master.cycle()  # returns: the tick goes on to write zero
    fault = _fault(master.backend)
    assert fault.code == "bus_error"
    assert fault.detail.startswith("sensors: ")


def test_too_many_bad_frames_are_a_bus_error(master: Master) -> None:
    master.run(2)
    limit = master.rig.config.master.max_bad_frames
    short = can.Message(arbitration_id=0x110, data=b"\x01\x02", is_extended_id=False)
    stranger = can.Message(arbitration_id=0x555, data=b"\x00", is_extended_id=False)
    for k in range(limit):
        master.rig.send_from_node("sensors", short if k % 2 else stranger)
    master.cycle()
    assert master.backend.check() is None  # counted, not yet a fault
    master.rig.send_from_node("sensors", short)
    master.cycle()
    fault = _fault(master.backend)
    assert fault.code == "bus_error"
    assert fault.detail.startswith(f"sensors: {limit + 1} bad frames")
    assert "AnkleEncoder of ankle_encoder with 2 data bytes, not 4" in fault.detail
    master.backend.clear_faults()
    master.cycle()
    assert master.backend.check() is None  # the count starts again
    assert master.backend.counts.bad_frames == limit + 1  # what the status shows does not


# close ------------------------------------------------------------------------------------


def test_close_leaves_the_drives_at_zero_current(master: Master) -> None:
    master.run(10, ankle_A=5.0, bowden_A=-6.0)
    world = master.rig.world
    assert world.ankle_drive.commanded_current_A == pytest.approx(5.0)
    assert world.bowden_drive.commanded_current_A == pytest.approx(-6.0)
    sniffer = master.rig.sniffer("drives")
    try:
        master.backend.close()
        sent = _frames(sniffer)
        rpdos = {m.arbitration_id: bytes(m.data) for m in sent}
        assert rpdos[ANKLE_RPDO1] == struct.pack("<Hh", CW_SHUTDOWN, 0)
        assert rpdos[BOWDEN_RPDO1] == struct.pack("<Hh", CW_SHUTDOWN, 0)
    finally:
        sniffer.shutdown()
    assert world.ankle_drive.commanded_current_A == 0.0
    assert world.bowden_drive.commanded_current_A == 0.0
    for drive in master.rig.drives.values():
        assert drive.state is DriveState.READY_TO_SWITCH_ON
    with pytest.raises(RuntimeError):
        master.backend.sync(1.0)  # no SYNC, no heartbeat after close
    master.backend.close()  # twice is fine


def test_the_factory_builds_the_can_backend_from_its_config(rig: EmulatedCanRig) -> None:
    backend = open_backend("can", SimSettings(), normative_curves(1.0), rig.config)
    assert isinstance(backend, CanBackend)
    assert backend.segments.thigh_length_m == 0.45
    with pytest.raises(ValueError, match=r"\[can\]"):
        open_backend("can", SimSettings(), normative_curves(1.0))
