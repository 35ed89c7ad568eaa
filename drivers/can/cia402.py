"""CiA 301 / CiA 402 vocabulary of the rig's drives (maxon EPOS4 class): object indices,
NMT and heartbeat codes, controlword values, statusword decoding and EMCY frames.

The numbers are those of /work/shared/can/NOTES.md and the CiA 402 drive profile; the
drivers' bring-up (SDO) names objects by these constants, and the tick decodes the
statusword with `drive_state`, one table look-up. PDO layouts are in drivers/can/pdo.py.
Dataflow position: bring-up, and the statusword of every TPDO1 in the tick.
"""

from __future__ import annotations

import enum
import struct
from dataclasses import dataclass

# -- Object dictionary (index, subindex) ---------------------------------------------------

IDENTITY_PRODUCT_CODE = (0x1018, 0x02)
"""Checked against `DriveConfig.product_code` at bring-up."""
CONSUMER_HEARTBEAT_TIME = (0x1016, 0x01)
"""`heartbeat_consumer_entry(master_id, ms)`: the drive watches the master's heartbeat."""
PRODUCER_HEARTBEAT_TIME = (0x1017, 0x00)
"""The drive's own heartbeat period, ms (UNSIGNED16)."""
ABORT_CONNECTION_OPTION = (0x6007, 0x00)
"""What the drive does when the master's heartbeat stops."""
RPDO_COMMUNICATION = 0x1400
"""+ n for RPDO n+1; subindex 1 the COB-ID (bit 31 disables), 2 the transmission type."""
RPDO_MAPPING = 0x1600
TPDO_COMMUNICATION = 0x1800
TPDO_MAPPING = 0x1A00
PDO_COB_ID_DISABLED = 1 << 31
"""Bit 31 of a PDO's COB-ID entry: clear it to enable the PDO, set it before remapping."""
TRANSMISSION_TYPE_EVERY_SYNC = 1
CONTROLWORD = (0x6040, 0x00)
STATUSWORD = (0x6041, 0x00)
MODES_OF_OPERATION = (0x6060, 0x00)
MODES_OF_OPERATION_DISPLAY = (0x6061, 0x00)
TARGET_TORQUE = (0x6071, 0x00)
"""INTEGER16, per mille of the rated torque (0x6076)."""
MOTOR_RATED_TORQUE = (0x6076, 0x00)
TORQUE_OFFSET = (0x60B2, 0x00)
POSITION_ACTUAL = (0x6064, 0x00)
"""INTEGER32, encoder increments."""
VELOCITY_ACTUAL = (0x606C, 0x00)
"""INTEGER32, rpm unless 0x60A9 says otherwise."""
CURRENT_ACTUAL_AVERAGED = (0x30D1, 0x01)
"""INTEGER32, mA (maxon-specific)."""
CURRENT_ACTUAL = (0x30D1, 0x02)
"""INTEGER32, mA (maxon-specific): what TPDO2 maps."""
MOTOR_NOMINAL_CURRENT = (0x3001, 0x01)
"""mA: the current of 1000 per mille."""
MOTOR_OUTPUT_CURRENT_LIMIT = (0x3001, 0x02)
"""mA."""
MOTOR_TORQUE_CONSTANT = (0x3001, 0x05)
INTERPOLATION_PERIOD_VALUE = (0x60C2, 0x01)
INTERPOLATION_PERIOD_INDEX = (0x60C2, 0x02)
"""With :01 = 1 and :02 = -3 the period is 1 ms."""

MODE_CYCLIC_SYNC_POSITION = 8
MODE_CYCLIC_SYNC_TORQUE = 10
"""CST: the mode the rig runs in; the target torque comes with every SYNC."""


def heartbeat_consumer_entry(master_node_id: int, timeout_ms: int) -> int:
    """The value of 0x1016:01 that makes a drive watch the master's heartbeat."""
    return (master_node_id & 0x7F) << 16 | (timeout_ms & 0xFFFF)


# -- CiA 301 communication objects ---------------------------------------------------------

NMT_COB_ID = 0x000
SYNC_COB_ID = 0x080
EMCY_COB_ID_BASE = 0x080
"""+ node id."""
HEARTBEAT_COB_ID_BASE = 0x700
"""+ node id; one data byte, the NMT state."""


class NmtCommand(enum.IntEnum):
    """The first byte of an NMT frame (COB-ID 0); the second is the node id, 0 for all."""

    START = 0x01
    STOP = 0x02
    ENTER_PRE_OPERATIONAL = 0x80
    RESET_NODE = 0x81
    RESET_COMMUNICATION = 0x82


class NmtState(enum.IntEnum):
    """The data byte of a heartbeat (bit 7, the toggle bit of node guarding, masked)."""

    BOOT_UP = 0x00
    STOPPED = 0x04
    OPERATIONAL = 0x05
    PRE_OPERATIONAL = 0x7F


def nmt_frame(command: NmtCommand, node_id: int) -> bytes:
    """The two data bytes of an NMT command to one node (or to all with node 0)."""
    return bytes((command, node_id & 0x7F))


# -- Controlword and statusword (CiA 402 state machine) ------------------------------------


class Controlword(enum.IntEnum):
    """The controlword values that walk the CiA 402 state machine."""

    DISABLE_VOLTAGE = 0x00
    QUICK_STOP = 0x02
    SHUTDOWN = 0x06
    """-> ready to switch on."""
    SWITCH_ON = 0x07
    """-> switched on; also "disable operation" from operation enabled."""
    ENABLE_OPERATION = 0x0F
    """-> operation enabled: the drive follows its target torque."""
    FAULT_RESET = 0x80
    """Its rising edge clears a fault (-> switch on disabled)."""


class DriveState(enum.Enum):
    """The CiA 402 states, as the statusword reports them."""

    NOT_READY_TO_SWITCH_ON = "not ready to switch on"
    SWITCH_ON_DISABLED = "switch on disabled"
    READY_TO_SWITCH_ON = "ready to switch on"
    SWITCHED_ON = "switched on"
    OPERATION_ENABLED = "operation enabled"
    QUICK_STOP_ACTIVE = "quick stop active"
    FAULT_REACTION_ACTIVE = "fault reaction active"
    FAULT = "fault"


STATUS_STATE_MASK = 0x6F
"""Bits 0-3, 5, 6: ready to switch on, switched on, operation enabled, fault, quick stop,
switch on disabled. Bit 5 (quick stop) does not matter in the states masked with 0x4F."""
STATUS_VOLTAGE_ENABLED = 0x0010
STATUS_WARNING = 0x0080
STATUS_REMOTE = 0x0200
STATUS_TARGET_REACHED = 0x0400
STATUS_INTERNAL_LIMIT_ACTIVE = 0x0800


def _state_of_bits(bits: int) -> DriveState:
    """The state of `sw & 0x6F`, by the patterns of CiA 402 (table of statusword bits)."""
    by_0x4f = {
        0x00: DriveState.NOT_READY_TO_SWITCH_ON,
        0x40: DriveState.SWITCH_ON_DISABLED,
        0x0F: DriveState.FAULT_REACTION_ACTIVE,
        0x08: DriveState.FAULT,
    }
    by_0x6f = {
        0x21: DriveState.READY_TO_SWITCH_ON,
        0x23: DriveState.SWITCHED_ON,
        0x27: DriveState.OPERATION_ENABLED,
        0x07: DriveState.QUICK_STOP_ACTIVE,
    }
    if bits & 0x4F in by_0x4f:
        return by_0x4f[bits & 0x4F]
    # Patterns that CiA 402 leaves undefined count as not ready: nothing to enable.
    return by_0x6f.get(bits, DriveState.NOT_READY_TO_SWITCH_ON)


_STATE_BY_BITS = tuple(_state_of_bits(bits) for bits in range(0x80))
"""Indexed by `sw & 0x6F`: decoding a statusword in the tick is one look-up."""


def drive_state(statusword: int) -> DriveState:
    """The CiA 402 state a statusword reports."""
    return _STATE_BY_BITS[statusword & STATUS_STATE_MASK]


def is_operation_enabled(statusword: int) -> bool:
    return statusword & 0x6F == 0x27


def is_fault(statusword: int) -> bool:
    """Fault proper; the fault reaction before it (`sw & 0x4F == 0x0F`) is not yet one."""
    return statusword & 0x4F == 0x08


_NEXT_TOWARDS_ENABLED = {
    DriveState.NOT_READY_TO_SWITCH_ON: None,
    DriveState.SWITCH_ON_DISABLED: Controlword.SHUTDOWN,
    DriveState.READY_TO_SWITCH_ON: Controlword.SWITCH_ON,
    DriveState.SWITCHED_ON: Controlword.ENABLE_OPERATION,
    DriveState.OPERATION_ENABLED: Controlword.ENABLE_OPERATION,
    DriveState.QUICK_STOP_ACTIVE: Controlword.DISABLE_VOLTAGE,
    DriveState.FAULT_REACTION_ACTIVE: None,
    DriveState.FAULT: Controlword.FAULT_RESET,
}


def controlword_towards_enabled(state: DriveState) -> Controlword | None:
    """The controlword that takes a drive one step towards operation enabled; None
    where the drive moves on by itself (not ready, fault reaction) and must be awaited.
    After FAULT_RESET the drive is switch on disabled: the walk goes on from there."""
    return _NEXT_TOWARDS_ENABLED[state]


# -- EMCY ----------------------------------------------------------------------------------

EMCY = struct.Struct("<HB5s")
"""Error code (u16), error register (u8, 0x1001), 5 manufacturer-specific bytes."""
EMCY_ERROR_RESET = 0x0000
"""The error code of the EMCY a drive sends when its errors are cleared."""


@dataclass(frozen=True, slots=True)
class Emcy:
    """One emergency frame; rare, so a plain object per frame is fine."""

    error_code: int
    error_register: int
    manufacturer: bytes

    @property
    def is_reset(self) -> bool:
        return self.error_code == EMCY_ERROR_RESET

    def __str__(self) -> str:
        return (
            f"EMCY 0x{self.error_code:04X}, register 0x{self.error_register:02X}, "
            f"manufacturer {self.manufacturer.hex()}"
        )


def decode_emcy(data: bytes | bytearray) -> Emcy:
    """An EMCY frame's 8 data bytes; a shorter frame is padded with zeros, as some
    drives send fewer manufacturer bytes."""
    if len(data) < 3:
        raise ValueError(f"an EMCY frame has at least 3 data bytes, not {len(data)}")
    code, register, manufacturer = EMCY.unpack(bytes(data[:8]).ljust(8, b"\0"))
    return Emcy(code, register, manufacturer)


def encode_emcy(error_code: int, error_register: int, manufacturer: bytes = b"") -> bytes:
    """The 8 data bytes of an EMCY (the device emulator's side)."""
    if len(manufacturer) > 5:
        raise ValueError(f"at most 5 manufacturer bytes, not {len(manufacturer)}")
    return EMCY.pack(error_code, error_register, manufacturer)
