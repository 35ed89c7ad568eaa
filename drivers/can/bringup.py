"""Bring-up of the CiA 402 drives over SDO and NMT, outside the tick, through canopen.

Explicit steps, each of which fails with a `DriveBringUpError` naming the drive, the
step and what the drive said (`ankle_drive: identity: 0x1018:02 is 0x1234, the config
says 0x60500000`):

    configure: nmt reset -> identity -> pdo mapping -> heartbeat -> abort connection
               option -> mode of operation -> interpolation period -> zero torque
               -> nmt start
    enable:    the CiA 402 state machine to operation enabled, by SDO

A node that does not answer an SDO within `SDO_TIMEOUT_S` is missing; an SDO abort is a
refusal and names its code. canopen runs here with one `can.Notifier` thread per
channel, on the backend's own buses; `stop` ends those threads before the first tick,
from which on the tick drains the buses itself. Nothing here runs in a tick.
Dataflow position: start-up of the loop process (`RigBackend.configure`, `enable`).
"""

from __future__ import annotations

import struct
import threading
import time
from collections.abc import Callable, Iterable
from typing import TypeVar

import can
import canopen
from canopen.sdo.exceptions import SdoAbortedError, SdoCommunicationError

from drivers.can.channel import CanChannel
from drivers.can.cia402 import (
    ABORT_CONNECTION_OPTION,
    CONSUMER_HEARTBEAT_TIME,
    CONTROLWORD,
    CURRENT_ACTUAL,
    HEARTBEAT_COB_ID_BASE,
    IDENTITY_PRODUCT_CODE,
    INTERPOLATION_PERIOD_INDEX,
    INTERPOLATION_PERIOD_VALUE,
    MODE_CYCLIC_SYNC_TORQUE,
    MODES_OF_OPERATION,
    MODES_OF_OPERATION_DISPLAY,
    PDO_COB_ID_DISABLED,
    POSITION_ACTUAL,
    PRODUCER_HEARTBEAT_TIME,
    RPDO_COMMUNICATION,
    RPDO_MAPPING,
    STATUSWORD,
    TARGET_TORQUE,
    TORQUE_OFFSET,
    TPDO_COMMUNICATION,
    TPDO_MAPPING,
    TRANSMISSION_TYPE_EVERY_SYNC,
    VELOCITY_ACTUAL,
    Controlword,
    NmtCommand,
    controlword_towards_enabled,
    drive_state,
    heartbeat_consumer_entry,
    is_operation_enabled,
)
from drivers.can.config import DriveConfig, MasterConfig

SDO_TIMEOUT_S = 0.3
"""One SDO attempt, no retry: a missing drive fails its bring-up in well under a second."""
BOOT_UP_TIMEOUT_S = 0.5
"""How long to wait for the boot-up message after reset communication."""
ENABLE_TIMEOUT_S = 1.0
"""From the first controlword to operation enabled."""
ABORT_CONNECTION_DISABLE_VOLTAGE = 2
"""0x6007 = 2: on the loss of the master's heartbeat the drive disables its power stage."""
INTERPOLATION_PERIOD_MS = 1
"""0x60C2: the SYNC period, the loop's 1 ms."""
NOTIFIER_CYCLE_S = 0.02
"""The canopen reader thread's poll, so that `stop` returns within it."""
RTR_NOT_ALLOWED = 1 << 30

Object = tuple[int, int]
_T = TypeVar("_T")


class BringUpError(RuntimeError):
    """A node or channel that could not be brought up; names it, the step and why."""

    def __init__(self, node: str, step: str, detail: str) -> None:
        super().__init__(f"{node}: {step}: {detail}")
        self.node = node
        self.step = step
        self.detail = detail


class DriveBringUpError(BringUpError):
    """A drive that did not answer, is not the configured one, or refused a setting."""


def _mapping_entry(obj: Object, bits: int) -> int:
    """A PDO mapping entry: index << 16 | sub-index << 8 | bits."""
    return obj[0] << 16 | obj[1] << 8 | bits


def _pdos(drive: DriveConfig) -> tuple[tuple[str, int, int, int, tuple[int, ...]], ...]:
    """(name, communication index, mapping index, COB-ID entry, mapping) of each PDO."""
    return (
        (
            "RPDO1",
            RPDO_COMMUNICATION,
            RPDO_MAPPING,
            drive.rpdo1_cob_id,
            (_mapping_entry(CONTROLWORD, 16), _mapping_entry(TARGET_TORQUE, 16)),
        ),
        (
            "TPDO1",
            TPDO_COMMUNICATION,
            TPDO_MAPPING,
            drive.tpdo1_cob_id | RTR_NOT_ALLOWED,
            (_mapping_entry(STATUSWORD, 16), _mapping_entry(POSITION_ACTUAL, 32)),
        ),
        (
            "TPDO2",
            TPDO_COMMUNICATION + 1,
            TPDO_MAPPING + 1,
            drive.tpdo2_cob_id | RTR_NOT_ALLOWED,
            (_mapping_entry(VELOCITY_ACTUAL, 32), _mapping_entry(CURRENT_ACTUAL, 32)),
        ),
    )


class DriveSetup:
    """One drive's SDO client and NMT, with every step's failure named."""

    def __init__(self, network: canopen.Network, drive: DriveConfig, master: MasterConfig) -> None:
        self.drive = drive
        self.name = drive.name
        self._master = master
        self._network = network
        self.node = canopen.RemoteNode(drive.node_id, canopen.ObjectDictionary())  # type: ignore[no-untyped-call]
        network.add_node(self.node)
        self.node.sdo.RESPONSE_TIMEOUT = SDO_TIMEOUT_S
        self.node.sdo.MAX_RETRIES = 1  # canopen counts the first attempt: no retry
        self._booted = threading.Event()

    def configure(self) -> None:
        """Every step from reset communication to NMT start; the drive is operational
        after it, its PDOs mapped, its heartbeat watched from the master's first beat."""
        self.reset_communication()
        self.check_identity()
        self.map_pdos()
        step = "heartbeat"
        self.write(step, PRODUCER_HEARTBEAT_TIME, self.drive.heartbeat_period_ms, "<H")
        consumer = heartbeat_consumer_entry(self._master.node_id, self.drive.heartbeat_timeout_ms)
        self.write(step, CONSUMER_HEARTBEAT_TIME, consumer, "<I")
        step = "abort connection option"
        self.write(step, ABORT_CONNECTION_OPTION, ABORT_CONNECTION_DISABLE_VOLTAGE, "<h")
        step = "mode of operation"
        self.write(step, MODES_OF_OPERATION, MODE_CYCLIC_SYNC_TORQUE, "<b")
        shown = self.read(step, MODES_OF_OPERATION_DISPLAY, "<b")
        if shown != MODE_CYCLIC_SYNC_TORQUE:
            raise DriveBringUpError(
                self.name, step, f"0x6061 shows mode {shown} after 0x6060 = 10 (CST)"
            )
        step = "interpolation period"
        self.write(step, INTERPOLATION_PERIOD_VALUE, INTERPOLATION_PERIOD_MS, "<B")
        self.write(step, INTERPOLATION_PERIOD_INDEX, -3, "<b")
        # a target torque left over from an earlier session must not act at enable
        self.write("zero torque", TARGET_TORQUE, 0, "<h")
        self.write("zero torque", TORQUE_OFFSET, 0, "<h")
        self.nmt("nmt start", NmtCommand.START)

    def reset_communication(self) -> None:
        """NMT reset communication: the drive's PDOs and heartbeats back to factory
        settings, then its boot-up message (pre-operational). A drive that sends none
        is found missing by the identity check's SDO."""
        cob_id = HEARTBEAT_COB_ID_BASE + self.drive.node_id
        self._booted.clear()
        self._network.subscribe(cob_id, self._on_heartbeat)
        try:
            self.nmt("nmt reset", NmtCommand.RESET_COMMUNICATION)
            self._booted.wait(BOOT_UP_TIMEOUT_S)
        finally:
            self._network.unsubscribe(cob_id, self._on_heartbeat)

    def check_identity(self) -> None:
        code = self.read("identity", IDENTITY_PRODUCT_CODE, "<I")
        if code != self.drive.product_code:
            raise DriveBringUpError(
                self.name,
                "identity",
                f"0x1018:02 is 0x{code:08X}, the config says 0x{self.drive.product_code:08X}",
            )

    def map_pdos(self) -> None:
        """RPDO1, TPDO1, TPDO2: disable by bit 31 of the COB-ID, map, every SYNC, enable."""
        step = "pdo mapping"
        for _, com, mapping, cob_id, entries in _pdos(self.drive):
            self.write(step, (com, 1), cob_id | PDO_COB_ID_DISABLED, "<I")
            self.write(step, (com, 2), TRANSMISSION_TYPE_EVERY_SYNC, "<B")
            self.write(step, (mapping, 0), 0, "<B")
            for sub, entry in enumerate(entries, start=1):
                self.write(step, (mapping, sub), entry, "<I")
            self.write(step, (mapping, 0), len(entries), "<B")
            self.write(step, (com, 1), cob_id, "<I")

    def enable(self) -> None:
        """Walk the CiA 402 state machine to operation enabled (a fault reset first if
        the drive is in fault), one controlword at a time, reading the statusword."""
        step = "enable"
        deadline_s = time.monotonic() + ENABLE_TIMEOUT_S
        statusword = self.read(step, STATUSWORD, "<H")
        previous = -1
        while not is_operation_enabled(statusword):
            state = drive_state(statusword)
            if time.monotonic() > deadline_s:
                raise DriveBringUpError(
                    self.name,
                    step,
                    f"statusword 0x{statusword:04X} ({state.value}) after {ENABLE_TIMEOUT_S} s",
                )
            controlword = controlword_towards_enabled(state)
            if controlword is None:
                time.sleep(0.01)  # not ready or fault reaction: the drive moves on itself
            else:
                if controlword is Controlword.FAULT_RESET and previous & Controlword.FAULT_RESET:
                    self.write(step, CONTROLWORD, 0, "<H")  # a rising edge resets
                self.write(step, CONTROLWORD, controlword, "<H")
                previous = controlword
            statusword = self.read(step, STATUSWORD, "<H")

    # SDO and NMT, with the step named -------------------------------------------------

    def write(self, step: str, obj: Object, value: int, fmt: str) -> None:
        index, sub = obj
        what = f"writing 0x{index:04X}:{sub:02X} = 0x{value & 0xFFFF_FFFF:X}"
        self._sdo(step, what, lambda: self.node.sdo.download(index, sub, struct.pack(fmt, value)))

    def read(self, step: str, obj: Object, fmt: str) -> int:
        index, sub = obj
        what = f"reading 0x{index:04X}:{sub:02X}"
        data = self._sdo(step, what, lambda: self.node.sdo.upload(index, sub))
        size = struct.calcsize(fmt)
        if len(data) < size:
            raise DriveBringUpError(
                self.name, step, f"{what}: {len(data)} bytes, expected {size} ({data.hex()})"
            )
        value: int = struct.unpack_from(fmt, data)[0]
        return value

    def nmt(self, step: str, command: NmtCommand) -> None:
        try:
            self.node.nmt.send_command(command)
        except can.CanError as error:
            raise DriveBringUpError(
                self.name, step, f"sending NMT {command.name}: {error}"
            ) from None

    def _sdo(self, step: str, what: str, transfer: Callable[[], _T]) -> _T:
        try:
            return transfer()
        except SdoAbortedError as error:
            raise DriveBringUpError(
                self.name, step, f"{what} refused: SDO abort 0x{error.code:08X} ({error})"
            ) from None
        except SdoCommunicationError as error:
            raise DriveBringUpError(
                self.name,
                step,
                f"{what}: no answer within {SDO_TIMEOUT_S} s ({error}); is node "
                f"{self.drive.node_id} on channel {self.drive.channel!r} and powered?",
            ) from None
        except can.CanError as error:
            raise DriveBringUpError(self.name, step, f"{what}: {error}") from None

    def _on_heartbeat(self, can_id: int, data: bytearray, timestamp: float) -> None:
        if len(data) == 1 and data[0] == 0:
            self._booted.set()


class DriveBringUp:
    """canopen on the drives' channels, for the steps before the first tick."""

    def __init__(
        self, channels: Iterable[CanChannel], drives: Iterable[DriveConfig], master: MasterConfig
    ) -> None:
        self._networks: dict[str, canopen.Network] = {}
        for channel in channels:
            network = canopen.Network(channel.bus)
            network.notifier = can.Notifier(channel.bus, network.listeners, NOTIFIER_CYCLE_S)
            self._networks[channel.name] = network
        self.drives = [DriveSetup(self._networks[d.channel], d, master) for d in drives]

    def configure(self) -> None:
        for drive in self.drives:
            drive.configure()

    def enable(self) -> None:
        for drive in self.drives:
            drive.enable()

    def stop(self) -> None:
        """End canopen's reader threads; the buses stay open for the tick's drain."""
        for network in self._networks.values():
            if network.notifier is not None:
                network.notifier.stop(1.0)
                network.notifier = None
        self._networks.clear()
