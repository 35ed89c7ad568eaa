"""The emulated CiA 402 drive as a master sees it on the bus: SYNC and PDOs with one cycle
of command delay, remapping rules, heartbeats and 0x6007, faults, EMCY and fault reset,
SDO errors, and the state machine under any sequence of controlwords. Every frame goes
over the deterministic wire of tests/emulated_wire.py.
"""

from __future__ import annotations

import math
from collections.abc import Iterator

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from drivers.can.emulator.drive_node import EmulatedDrive
from drivers.can.emulator.drive_states import DriveState, next_state, state_of_statusword
from drivers.can.emulator.node_faults import NodeFault
from drivers.sim.devices import SimulatedMotorDrive
from tests.emulated_wire import (
    COUNTS_PER_REV,
    CW_ENABLE,
    CW_FAULT_RESET,
    CW_SHUTDOWN,
    CW_SWITCH_ON,
    EMCY,
    HEARTBEAT,
    LIMIT_A,
    MAP_POSITION,
    MAP_STATUSWORD,
    MASTER_HEARTBEAT,
    MASTER_ID,
    MS,
    NODE_ID,
    RATED_A,
    RPDO1,
    SDO_REQUEST,
    SDO_RESPONSE,
    TPDO1,
    TPDO2,
    Wire,
    bring_up_drive,
    drive_config,
    emcy_code_of,
    make_motor,
    open_wire,
    remap,
    state_of,
    statusword_of,
)


@pytest.fixture
def wire() -> Iterator[Wire]:
    with open_wire() as w:
        yield w


# SYNC, PDOs and the one cycle of command delay ------------------------------------------


def test_tpdos_carry_the_state_as_of_each_sync(wire: Wire) -> None:
    motor = make_motor()
    bring_up_drive(wire, motor)
    motor.reset_encoder(0.0)
    motor.sample(-2.5, 0.001, 0)
    state = motor.read()
    tpdos = wire.sync()
    counts = round(state.position_rad * COUNTS_PER_REV / (2 * math.pi))
    assert statusword_of(tpdos[TPDO1]) & 0x6F == 0x27
    assert int.from_bytes(tpdos[TPDO1][2:], "little", signed=True) == counts
    rpm = int.from_bytes(tpdos[TPDO2][:4], "little", signed=True)
    assert rpm == round(state.velocity_rad_s * 60 / (2 * math.pi))
    assert rpm < 0


def test_an_rpdo_is_applied_at_the_next_sync_not_at_once(wire: Wire) -> None:
    motor = make_motor()
    bring_up_drive(wire, motor)
    wire.rpdo(CW_ENABLE, 250)
    assert motor.commanded_current_A == 0.0
    wire.sync()
    assert motor.commanded_current_A == pytest.approx(0.25 * RATED_A)
    motor.sample(0.0, 0.001, 0)
    tpdos = wire.sync()
    assert int.from_bytes(tpdos[TPDO2][4:], "little", signed=True) == 2000  # mA


def test_the_current_saturates_at_the_limit_and_says_so(wire: Wire) -> None:
    motor = make_motor()
    bring_up_drive(wire, motor)
    wire.rpdo(CW_ENABLE, -10_000)  # -80 A asked
    wire.sync()
    assert motor.commanded_current_A == -LIMIT_A
    assert statusword_of(wire.sync()[TPDO1]) & 0x0800


def test_pdos_run_only_in_operational(wire: Wire) -> None:
    drive = bring_up_drive(wire, make_motor())
    wire.send(0x000, bytes((0x80, 0)))  # all nodes to pre-operational
    assert TPDO1 not in wire.sync()
    wire.send(0x000, bytes((0x02, NODE_ID)))  # stopped while enabled: 0x6007 = 1 faults
    assert [emcy_code_of(f) for f in wire.take_id(EMCY)] == [0x8100]
    assert drive.state is DriveState.FAULT
    wire.send(SDO_REQUEST, bytes((0x40, 0x41, 0x60, 0, 0, 0, 0, 0)))
    assert wire.take() == []  # no SDO in stopped
    wire.send(0x000, bytes((0x01, NODE_ID)))
    assert TPDO1 in wire.sync()


def test_mapping_refused_unless_the_pdo_is_disabled_and_emptied(wire: Wire) -> None:
    wire.drive(make_motor())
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
    drive = bring_up_drive(wire, make_motor())
    wire.send(0x000, bytes((0x81, NODE_ID)))
    assert wire.take_id(HEARTBEAT) == [b"\x00"]
    assert drive.state is DriveState.SWITCH_ON_DISABLED
    assert wire.sdo_read(0x1A00, 0) == 1
    assert wire.sdo_read(0x1A00, 1) == MAP_STATUSWORD


# heartbeats ------------------------------------------------------------------------------


def test_heartbeat_producer_beats_at_its_period(wire: Wire) -> None:
    wire.drive(make_motor())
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
    motor = make_motor()
    drive = bring_up_drive(wire, motor)
    assert wire.sdo_write(0x1016, 1, MASTER_ID << 16 | 50, 4) is None
    assert wire.sdo_write(0x6007, 0, option, 2) is None
    wire.rpdo(CW_ENABLE, 400)
    wire.sync()
    assert motor.commanded_current_A > 0.0
    wire.send(MASTER_HEARTBEAT, b"\x05")
    wire.tick(50 * MS)
    assert drive.state is DriveState.OPERATION_ENABLED
    wire.tick(51 * MS)
    assert [emcy_code_of(f) for f in wire.take_id(EMCY)] == [0x8130]
    assert drive.state is state
    assert motor.commanded_current_A == 0.0
    assert state_of_statusword(statusword_of(wire.sync()[TPDO1])) is state


def test_beats_queued_behind_other_frames_count_before_the_consumer_times_out(
    wire: Wire,
) -> None:
    """After the emulator did not run for 60 ms, a SYNC and then the master's beat come
    out of the queue at once: the consumer is checked at the tick, after both."""
    motor = make_motor()
    drive = bring_up_drive(wire, motor)
    assert wire.sdo_write(0x1016, 1, MASTER_ID << 16 | 50, 4) is None
    wire.rpdo(CW_ENABLE, 400)
    wire.sync()
    wire.send(MASTER_HEARTBEAT, b"\x05")
    wire.now_ns = 60 * MS
    wire.sync()
    wire.send(MASTER_HEARTBEAT, b"\x05")
    wire.tick(60 * MS)
    assert drive.state is DriveState.OPERATION_ENABLED
    assert wire.take_id(EMCY) == []
    wire.tick(111 * MS)  # and then it is silent for more than 50 ms
    assert [emcy_code_of(f) for f in wire.take_id(EMCY)] == [0x8130]
    assert motor.commanded_current_A == 0.0


def enabled_at_400_per_mille(wire: Wire) -> tuple[SimulatedMotorDrive, EmulatedDrive]:
    """A drive brought up and enabled with 400 per mille of torque, one SYNC applied."""
    motor = make_motor()
    drive = bring_up_drive(wire, motor)
    wire.rpdo(CW_ENABLE, 400)
    wire.sync()
    return motor, drive


# faults and fault reset ------------------------------------------------------------------


def test_fault_sends_emcy_sets_the_fault_bit_and_resets_on_the_0x80_edge(wire: Wire) -> None:
    motor, drive = enabled_at_400_per_mille(wire)
    drive.inject(NodeFault.EMCY)
    (emcy,) = wire.take_id(EMCY)
    assert emcy_code_of(emcy) == 0x2310
    assert emcy[2] & 0x01  # error register: generic error
    assert motor.commanded_current_A == 0.0
    assert statusword_of(wire.sync()[TPDO1]) & 0x4F == 0x08
    wire.rpdo(CW_ENABLE, 400)  # a master that insists gets nothing
    wire.sync()
    assert motor.commanded_current_A == 0.0
    wire.rpdo(CW_FAULT_RESET)
    tpdos = wire.sync()  # sampled before the reset is applied
    assert statusword_of(tpdos[TPDO1]) & 0x4F == 0x08
    assert emcy_code_of(tpdos[EMCY]) == 0x0000  # the error is reset
    assert state_of(drive) is DriveState.SWITCH_ON_DISABLED
    for controlword in (CW_SHUTDOWN, CW_SWITCH_ON, CW_ENABLE):
        wire.rpdo(controlword, 400)
        wire.sync()
    assert state_of(drive) is DriveState.OPERATION_ENABLED
    assert motor.commanded_current_A == pytest.approx(0.4 * RATED_A)


def test_drive_silent_sends_nothing_but_still_obeys(wire: Wire) -> None:
    motor = make_motor()
    bring_up_drive(wire, motor)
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
    motor = make_motor()
    drive = bring_up_drive(wire, motor)
    motor.sample(0.5, 0.001, 0)
    before = wire.sync()
    drive.inject(NodeFault.STUCK)
    motor.sample(1.5, 0.001, 1 * MS)
    assert wire.sync()[TPDO1] == before[TPDO1]
    drive.inject(NodeFault.NONE)
    assert wire.sync()[TPDO1] != before[TPDO1]


def test_drive_bus_off_reports_stops_and_acts_per_0x6007(wire: Wire) -> None:
    motor, drive = enabled_at_400_per_mille(wire)
    drive.inject(NodeFault.BUS_OFF)
    assert wire.bus_off_reports == 1
    assert drive.state is DriveState.FAULT
    assert motor.commanded_current_A == 0.0
    assert wire.sync() == {}
    drive.inject(NodeFault.NONE)
    assert [emcy_code_of(f) for f in wire.take_id(EMCY)] == [0x8140]


def test_a_drive_refuses_nan() -> None:
    drive = EmulatedDrive(
        drive_config(),
        make_motor(),
        lambda _m: None,
        current_limit_A=LIMIT_A,
        torque_constant_Nm_per_A=0.03,
    )
    with pytest.raises(ValueError, match="NaN"):
        drive.inject(NodeFault.NAN)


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
        motor = make_motor()
        drive = wire.drive(motor)
        remap(wire)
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
            shown = state_of_statusword(statusword_of(tpdos[TPDO1]))
            assert shown is not None
            assert state_of_statusword(statusword_of(wire.sync()[TPDO1])) is drive.state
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

    wire.drive(make_motor())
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
    motor = make_motor()
    bring_up_drive(wire, motor)
    wire.send(RPDO1, bytes((CW_ENABLE, 0, 0xF4)))  # 3 bytes for a 4-byte mapping
    frames = wire.sync()
    assert emcy_code_of(frames[EMCY]) == 0x8210
    assert motor.commanded_current_A == 0.0
