"""An emulated CiA 402 drive of the maxon EPOS4 class, in front of a simulated motor drive.

What the master sees on the bus is what a real drive would send: a boot-up heartbeat,
an SDO server on its object dictionary (`drive_objects.py`), NMT, synchronous PDOs
(TPDOs sampled at each SYNC, RPDOs applied at the next one: one cycle of command
delay), the CiA 402 state machine (`drive_states.py`), a heartbeat producer and
consumer, and EMCY frames. Behind it, the target torque becomes a current command on a
`MotorSide` (SimulatedMotorDrive satisfies it): per mille of the nominal current
(0x3001:01), only in operation enabled and CST mode, saturated at 0x3001:02, zero
otherwise. The node is driven by its owner, `on_frame` and `tick`, with injected time.
Dataflow position: the world, behind the bus; the master's drivers in front of it.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Callable
from enum import IntEnum
from typing import Protocol

import can

from drivers.can.config import DriveConfig
from drivers.can.emulator.drive_objects import DriveObjects
from drivers.can.emulator.drive_states import CW_FAULT_RESET, DriveState, next_state
from drivers.can.emulator.node_faults import NodeFault
from drivers.can.emulator.object_dictionary import SdoAbortCode, SdoAbortError
from drivers.can.emulator.pdo_channels import PdoLayout
from drivers.can.emulator.sdo_server import SdoServer
from drivers.interfaces import MotorDriveState

NMT_COB_ID = 0x000
SYNC_COB_ID = 0x080
MODE_CST = 10


class NmtState(IntEnum):
    """NMT states, by the byte the heartbeat carries."""

    INITIALISING = 0x00
    STOPPED = 0x04
    OPERATIONAL = 0x05
    PRE_OPERATIONAL = 0x7F


class EmcyCode(IntEnum):
    """The CiA 301 / 402 error codes this drive reports."""

    NO_ERROR = 0x0000
    OVER_CURRENT = 0x2310
    """Continuous over-current, device output side: the default injected fault."""
    COMMUNICATION = 0x8100
    HEARTBEAT_LOST = 0x8130
    BUS_OFF_RECOVERED = 0x8140
    PDO_LENGTH = 0x8210
    PDO_LENGTH_EXCEEDED = 0x8220


ERROR_GENERIC = 0x01
ERROR_CURRENT = 0x02
ERROR_COMMUNICATION = 0x10


class MotorSide(Protocol):
    """The drive's power stage and encoder in the simulated world."""

    def read(self) -> MotorDriveState: ...

    def command_current(self, current_A: float) -> None: ...


Send = Callable[[can.Message], None]


class EmulatedDrive:
    """One CiA 402 drive on the bus: `power_on`, then `on_frame` and `tick`."""

    def __init__(
        self,
        config: DriveConfig,
        motor: MotorSide,
        send: Send,
        *,
        current_limit_A: float,
        torque_constant_Nm_per_A: float,
        on_bus_off: Callable[[], None] | None = None,
    ) -> None:
        self.config = config
        self.node_id = config.node_id
        self._motor = motor
        self._send_frame = send
        self._on_bus_off = on_bus_off
        self.state = DriveState.NOT_READY_TO_SWITCH_ON
        self.nmt = NmtState.INITIALISING
        self.fault = NodeFault.NONE
        self.error_register = 0
        self.saturated = False
        self.commanded_current_A = 0.0
        self._powered = False
        self._now_ns = 0
        """The time of the frame or tick being handled, for writes that start a timer."""
        self._controlword = 0
        self._next_heartbeat_ns: int | None = None
        self._master_seen_ns: int | None = None
        """When the master's heartbeat last arrived; None while not monitored."""
        self._counts_per_rad = config.encoder_counts_per_rev / (2.0 * math.pi)
        self.objects = DriveObjects(self, config, current_limit_A, torque_constant_Nm_per_A)
        self.od = self.objects.od
        od = self.od
        # the objects read on every frame, looked up once (an NMT reset changes their
        # values, never the entries)
        self._mode = od.entry(0x6060, 0)
        self._target_torque = od.entry(0x6071, 0)
        self._torque_offset = od.entry(0x60B2, 0)
        self._rated_current = od.entry(0x3001, 1)
        self._max_current = od.entry(0x3001, 2)
        self._heartbeat_period = od.entry(0x1017, 0)
        self._heartbeat_consumer = od.entry(0x1016, 1)
        self._sdo = SdoServer(self.od, self._sdo_respond)
        self._pending: dict[int, bytes] = {}
        """Synchronous RPDO data by PDO number, applied at the next SYNC."""
        self._last_tpdo: dict[int, bytes] = {}

    # what the owner calls ---------------------------------------------------------------

    def power_on(self, now_ns: int) -> None:
        """Switch the drive on: self-test, boot-up message, pre-operational."""
        self._powered = True
        self._now_ns = now_ns
        self._reset_application()
        self._boot()

    def on_frame(self, msg: can.Message, now_ns: int) -> None:
        if not self._powered or self.fault is NodeFault.BUS_OFF:
            return
        if msg.is_error_frame or msg.is_remote_frame or msg.is_extended_id:
            return
        self._timers(now_ns, consumer=False)  # the consumer: in tick, after the drain
        can_id, data = msg.arbitration_id, bytes(msg.data)
        if can_id == NMT_COB_ID:
            self._on_nmt(data, now_ns)
        elif self.nmt is NmtState.STOPPED:
            pass  # only NMT and error control work in stopped
        elif can_id == SYNC_COB_ID:
            self._on_sync()
        elif can_id == self.config.sdo_request_cob_id:
            self._sdo.on_request(data, now_ns)
        elif self.nmt is NmtState.OPERATIONAL:
            self._on_rpdo(can_id, data)
        self._master_heartbeat(can_id, now_ns)
        self._update_current()

    def tick(self, now_ns: int) -> None:
        """The drive's timers: heartbeat producer and consumer, SDO timeout."""
        if not self._powered or self.fault is NodeFault.BUS_OFF:
            return
        self._timers(now_ns)
        self._update_current()

    def next_timer_ns(self) -> int | None:
        """When the heartbeat consumer times out (the master's heartbeat lost), if it
        watches one: the owner calls `tick` then, as a drive's timer fires on time."""
        if not self._powered or self.fault is NodeFault.BUS_OFF:
            return None
        seen = self._master_seen_ns
        timeout_ns = (self._heartbeat_consumer.read() & 0xFFFF) * 1_000_000
        return seen + timeout_ns + 1 if seen is not None and timeout_ns else None

    def inject(self, fault: NodeFault, emcy_code: int = EmcyCode.OVER_CURRENT) -> None:
        """Show a fault from now on (NONE clears it); see node_faults.py."""
        if fault is NodeFault.NAN:
            raise ValueError(f"drive {self.config.name}: its PDOs carry integers, no NaN")
        previous, self.fault = self.fault, fault
        if fault is NodeFault.EMCY:
            self._enter_fault(emcy_code, ERROR_GENERIC | ERROR_CURRENT)
        elif fault is NodeFault.BUS_OFF:
            self._master_seen_ns = None
            self._connection_lost(EmcyCode.COMMUNICATION, always=True)
            if self._on_bus_off is not None:
                self._on_bus_off()
        elif fault is NodeFault.NONE and previous is NodeFault.BUS_OFF:
            self._emcy(EmcyCode.BUS_OFF_RECOVERED)
        self._update_current()

    def refuse_writes(self, index: int, subindex: int) -> None:
        """Answer every write of this object with an SDO abort (invalid value), as a
        drive whose firmware does not take the setting would: a drill of bring-up's
        refusal. KeyError if the drive has no such writable object."""
        try:
            entry = self.od.entry(index, subindex)
        except SdoAbortError:
            raise KeyError(f"0x{index:04X}:{subindex:02X} is not an object of the drive") from None
        if not entry.access.writable:
            raise KeyError(f"0x{index:04X}:{subindex:02X} is not writable")
        where = f"0x{index:04X}:{subindex:02X}"

        def refuse(_value: int) -> None:
            raise SdoAbortError(SdoAbortCode.INVALID_VALUE, f"{where}: refused (--refuse)")

        entry.check = refuse

    # what the objects read and write ----------------------------------------------------

    def position_counts(self) -> int:
        counts = round(self._motor.read().position_rad * self._counts_per_rad)
        return (counts + (1 << 31)) % (1 << 32) - (1 << 31)  # the drive's counter wraps

    def velocity_rpm(self) -> int:
        return _clamp_i32(round(self._motor.read().velocity_rad_s * 60.0 / (2.0 * math.pi)))

    def current_mA(self) -> int:
        return _clamp_i32(round(self._motor.read().current_A * 1000.0))

    def on_controlword(self, controlword: int) -> None:
        previous, self._controlword = self._controlword, controlword
        if controlword & CW_FAULT_RESET and not previous & CW_FAULT_RESET:
            self._fault_reset()
        self.state = next_state(self.state, controlword, previous)
        self._update_current()

    def on_heartbeat_written(self, _value: int) -> None:
        """0x1016 or 0x1017 changed: the producer restarts one period from now, the
        consumer at the master's next heartbeat."""
        self._master_seen_ns = None
        period_ns = self._heartbeat_period.read() * 1_000_000
        self._next_heartbeat_ns = self._now_ns + period_ns if period_ns else None

    # NMT ------------------------------------------------------------------------------

    def _on_nmt(self, data: bytes, now_ns: int) -> None:
        if len(data) != 2 or data[1] not in (0, self.node_id):
            return
        command = data[0]
        if command == 0x01:
            self.nmt = NmtState.OPERATIONAL
            for pdo in self.objects.tpdos:
                pdo.syncs_since_sent = 0
        elif command == 0x02:
            self._connection_lost(EmcyCode.COMMUNICATION, always=False)
            self.nmt = NmtState.STOPPED
        elif command == 0x80:
            self.nmt = NmtState.PRE_OPERATIONAL
        elif command == 0x81:
            self._reset_application()
            self._boot()
        elif command == 0x82:
            self._connection_lost(EmcyCode.COMMUNICATION, always=False)
            self._reset_communication()
            self._boot()

    def _reset_application(self) -> None:
        self.od.reset(0x2000, 0xFFFF)
        self._reset_communication()
        self.state = DriveState.NOT_READY_TO_SWITCH_ON
        self._controlword = 0
        self.error_register = 0
        if self.fault is NodeFault.EMCY:
            self.fault = NodeFault.NONE
        self._update_current()

    def _reset_communication(self) -> None:
        self.od.reset(0x1000, 0x1FFF)
        self._sdo.reset()
        self._pending.clear()
        self._last_tpdo.clear()
        self._master_seen_ns = None

    def _boot(self) -> None:
        self.nmt = NmtState.INITIALISING
        if self.state is DriveState.NOT_READY_TO_SWITCH_ON:
            self.state = DriveState.SWITCH_ON_DISABLED  # 1: the self-test passes at once
        self._send(self.config.heartbeat_cob_id, b"\x00")
        self.nmt = NmtState.PRE_OPERATIONAL
        self._next_heartbeat_ns = None

    # SYNC and PDOs ------------------------------------------------------------------------

    def _on_sync(self) -> None:
        if self.nmt is not NmtState.OPERATIONAL:
            return
        for pdo in self.objects.tpdos:  # sampled as of this SYNC, before any new command
            tpdo = pdo.layout()
            if tpdo.valid and pdo.due(tpdo.trans_type):
                data = tpdo.pack()
                if self.fault is NodeFault.STUCK:
                    data = self._last_tpdo.setdefault(pdo.number, data)
                self._last_tpdo[pdo.number] = data
                self._send(tpdo.cob_id, data)
        for pdo in self.objects.rpdos:
            if pdo.number in self._pending:
                data = self._pending.pop(pdo.number)
                rpdo = pdo.layout()
                if rpdo.valid:
                    self._apply_rpdo(rpdo, data)

    def _on_rpdo(self, can_id: int, data: bytes) -> None:
        for pdo in self.objects.rpdos:
            rpdo = pdo.layout()
            if rpdo.valid and rpdo.cob_id == can_id:
                if rpdo.synchronous:
                    self._pending[pdo.number] = data
                else:
                    self._apply_rpdo(rpdo, data)

    def _apply_rpdo(self, rpdo: PdoLayout, data: bytes) -> None:
        values = rpdo.unpack(data)
        if values is None:
            too_long = len(data) > rpdo.codec.size
            self._emcy(EmcyCode.PDO_LENGTH_EXCEEDED if too_long else EmcyCode.PDO_LENGTH)
            return
        for entry, value in zip(rpdo.entries, values, strict=True):
            # a value the drive refuses is dropped, as an SDO write of it would be
            with contextlib.suppress(SdoAbortError):
                self.od.write(entry, value)

    # heartbeat ------------------------------------------------------------------------

    def _timers(self, now_ns: int, *, consumer: bool = True) -> None:
        self._now_ns = now_ns
        self._sdo.tick(now_ns)
        period_ns = self._heartbeat_period.read() * 1_000_000
        if period_ns == 0:
            self._next_heartbeat_ns = None
        elif self._next_heartbeat_ns is None:
            self._next_heartbeat_ns = now_ns + period_ns
        elif now_ns >= self._next_heartbeat_ns:
            self._send(self.config.heartbeat_cob_id, bytes((self.nmt,)))
            self._next_heartbeat_ns += period_ns
            if self._next_heartbeat_ns <= now_ns:  # after a long gap: no burst of beats
                self._next_heartbeat_ns = now_ns + period_ns
        if not consumer:
            return
        timeout_ns = (self._heartbeat_consumer.read() & 0xFFFF) * 1_000_000
        seen = self._master_seen_ns
        if timeout_ns and seen is not None and now_ns - seen > timeout_ns:
            self._master_seen_ns = None  # lost once; monitoring resumes at the next beat
            self._heartbeat_lost()

    def _master_heartbeat(self, can_id: int, now_ns: int) -> None:
        consumer = self._heartbeat_consumer.read()
        if consumer & 0xFFFF and can_id == 0x700 + (consumer >> 16 & 0x7F):
            self._master_seen_ns = now_ns

    def _heartbeat_lost(self) -> None:
        if self.od.value(0x6007) == 1:
            self._enter_fault(EmcyCode.HEARTBEAT_LOST, ERROR_GENERIC | ERROR_COMMUNICATION)
        else:
            self.error_register |= ERROR_GENERIC | ERROR_COMMUNICATION
            self._emcy(EmcyCode.HEARTBEAT_LOST)
            self._connection_lost(EmcyCode.HEARTBEAT_LOST, always=True)
        self._update_current()

    def _connection_lost(self, code: int, *, always: bool) -> None:
        """Act per 0x6007 (abort connection option code) on a lost connection: a
        heartbeat or the bus itself (`always`), or the master's NMT stop or reset of
        communication, which matter only while operation is enabled."""
        if not always and self.state is not DriveState.OPERATION_ENABLED:
            return
        option = self.od.value(0x6007)
        state = self.state
        if option == 1 and state is not DriveState.FAULT:
            self._enter_fault(code, ERROR_GENERIC | ERROR_COMMUNICATION)
        elif option == 2 and state not in (DriveState.FAULT, DriveState.NOT_READY_TO_SWITCH_ON):
            self.state = DriveState.SWITCH_ON_DISABLED
        elif option == 3 and state is DriveState.OPERATION_ENABLED:
            self.state = DriveState.QUICK_STOP_ACTIVE
        elif option == 3 and state in (DriveState.READY_TO_SWITCH_ON, DriveState.SWITCHED_ON):
            self.state = DriveState.SWITCH_ON_DISABLED
        self._update_current()

    # faults and EMCY ------------------------------------------------------------------

    def _enter_fault(self, code: int, register: int) -> None:
        self.state = DriveState.FAULT  # through fault reaction active, which takes no time
        self.error_register |= register
        self._update_current()
        self._emcy(code)

    def _fault_reset(self) -> None:
        if self.fault is NodeFault.EMCY:
            self.fault = NodeFault.NONE
        if self.error_register:
            self.error_register = 0
            self._emcy(EmcyCode.NO_ERROR)

    def _emcy(self, code: int) -> None:
        if self.nmt in (NmtState.PRE_OPERATIONAL, NmtState.OPERATIONAL):
            payload = code.to_bytes(2, "little") + bytes((self.error_register, 0, 0, 0, 0, 0))
            self._send(self.config.emcy_cob_id, payload)

    # the current ----------------------------------------------------------------------

    def _update_current(self) -> None:
        current_A = 0.0
        saturated = False
        if self.state is DriveState.OPERATION_ENABLED and self._mode.read() == MODE_CST:
            per_mille = self._target_torque.read() + self._torque_offset.read()
            demand_A = per_mille * self._rated_current.read() * 1e-6  # per mille of mA
            limit_A = self._max_current.read() * 1e-3
            saturated = abs(demand_A) > limit_A
            current_A = max(-limit_A, min(limit_A, demand_A))
        self.saturated = saturated
        self.commanded_current_A = current_A
        self._motor.command_current(current_A)

    # frames out -----------------------------------------------------------------------

    def _sdo_respond(self, data: bytes) -> None:
        self._send(self.config.sdo_response_cob_id, data)

    def _send(self, can_id: int, data: bytes) -> None:
        if self.fault in (NodeFault.SILENT, NodeFault.BUS_OFF):
            return
        self._send_frame(can.Message(arbitration_id=can_id, data=data, is_extended_id=False))


def _clamp_i32(value: int) -> int:
    return max(-(1 << 31), min((1 << 31) - 1, value))
