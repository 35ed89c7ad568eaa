"""The CiA 402 device state machine of the emulated drive: controlword in, state out.

Pure functions, so that property tests can drive them with any controlword sequence.
The transitions are those of CiA 402-2 (numbers in the comments); the fault reaction
takes no time here (the current is zeroed at once), so FAULT_REACTION_ACTIVE is passed
through, never rested in. Quick stop in CST mode zeroes the current at once and stays in
QUICK_STOP_ACTIVE (quick stop option codes 5-8), from which "enable operation" returns
to OPERATION_ENABLED and "disable voltage" leaves. Dataflow position: inside the
emulated drive, between its controlword (0x6040) and statusword (0x6041).
"""

from __future__ import annotations

from enum import Enum


class DriveState(Enum):
    NOT_READY_TO_SWITCH_ON = "not ready to switch on"
    SWITCH_ON_DISABLED = "switch on disabled"
    READY_TO_SWITCH_ON = "ready to switch on"
    SWITCHED_ON = "switched on"
    OPERATION_ENABLED = "operation enabled"
    QUICK_STOP_ACTIVE = "quick stop active"
    FAULT_REACTION_ACTIVE = "fault reaction active"
    FAULT = "fault"


STATE_BITS: dict[DriveState, tuple[int, int]] = {
    DriveState.NOT_READY_TO_SWITCH_ON: (0x4F, 0x00),
    DriveState.SWITCH_ON_DISABLED: (0x4F, 0x40),
    DriveState.READY_TO_SWITCH_ON: (0x6F, 0x21),
    DriveState.SWITCHED_ON: (0x6F, 0x23),
    DriveState.OPERATION_ENABLED: (0x6F, 0x27),
    DriveState.QUICK_STOP_ACTIVE: (0x6F, 0x07),
    DriveState.FAULT_REACTION_ACTIVE: (0x4F, 0x0F),
    DriveState.FAULT: (0x4F, 0x08),
}
"""(mask, value) of the statusword in each state, CiA 402-2 table 30."""

SW_VOLTAGE_ENABLED = 0x0010
"""Bit 4: the power stage has its supply (switched on and above)."""
SW_REMOTE = 0x0200
"""Bit 9: the controlword is processed (always so: the drive is driven over CAN only)."""
SW_INTERNAL_LIMIT = 0x0800
"""Bit 11: the current command was saturated at the current limit."""
SW_FOLLOWS_COMMAND = 0x1000
"""Bit 12 in CST: the drive follows the target torque (operation enabled)."""

_POWERED = (
    DriveState.SWITCHED_ON,
    DriveState.OPERATION_ENABLED,
    DriveState.QUICK_STOP_ACTIVE,
    DriveState.FAULT_REACTION_ACTIVE,
)

CW_FAULT_RESET = 0x0080


def state_bits(state: DriveState) -> int:
    """Statusword bits 0-6 in a state, with bit 4 where the power stage is supplied."""
    bits = STATE_BITS[state][1]
    if state in _POWERED:
        bits |= SW_VOLTAGE_ENABLED
    return bits


def state_of_statusword(statusword: int) -> DriveState | None:
    """The state a statusword shows, as a master decodes it; None for no valid state."""
    found = [s for s, (mask, value) in STATE_BITS.items() if statusword & mask == value]
    return found[0] if len(found) == 1 else None


class _Command(Enum):
    DISABLE_VOLTAGE = "disable voltage"
    QUICK_STOP = "quick stop"
    SHUTDOWN = "shutdown"
    SWITCH_ON = "switch on"
    """0x07: also "disable operation" from operation enabled."""
    ENABLE_OPERATION = "enable operation"
    """0x0F: also "switch on + enable operation" from ready to switch on."""


def _command(controlword: int) -> _Command | None:
    """The command a controlword gives, CiA 402-2 table 28; none while bit 7 is set."""
    if controlword & CW_FAULT_RESET:
        return None
    if controlword & 0x02 == 0:
        return _Command.DISABLE_VOLTAGE
    if controlword & 0x06 == 0x02:
        return _Command.QUICK_STOP
    if controlword & 0x07 == 0x06:
        return _Command.SHUTDOWN
    return _Command.ENABLE_OPERATION if controlword & 0x08 else _Command.SWITCH_ON


_S = DriveState
_C = _Command
_TRANSITIONS: dict[tuple[DriveState, _Command], DriveState] = {
    (_S.SWITCH_ON_DISABLED, _C.SHUTDOWN): _S.READY_TO_SWITCH_ON,  # 2
    (_S.READY_TO_SWITCH_ON, _C.DISABLE_VOLTAGE): _S.SWITCH_ON_DISABLED,  # 7
    (_S.READY_TO_SWITCH_ON, _C.QUICK_STOP): _S.SWITCH_ON_DISABLED,  # 7
    (_S.READY_TO_SWITCH_ON, _C.SWITCH_ON): _S.SWITCHED_ON,  # 3
    (_S.READY_TO_SWITCH_ON, _C.ENABLE_OPERATION): _S.OPERATION_ENABLED,  # 3 + 4
    (_S.SWITCHED_ON, _C.DISABLE_VOLTAGE): _S.SWITCH_ON_DISABLED,  # 10
    (_S.SWITCHED_ON, _C.QUICK_STOP): _S.SWITCH_ON_DISABLED,  # 10
    (_S.SWITCHED_ON, _C.SHUTDOWN): _S.READY_TO_SWITCH_ON,  # 6
    (_S.SWITCHED_ON, _C.ENABLE_OPERATION): _S.OPERATION_ENABLED,  # 4
    (_S.OPERATION_ENABLED, _C.DISABLE_VOLTAGE): _S.SWITCH_ON_DISABLED,  # 9
    (_S.OPERATION_ENABLED, _C.QUICK_STOP): _S.QUICK_STOP_ACTIVE,  # 11
    (_S.OPERATION_ENABLED, _C.SHUTDOWN): _S.READY_TO_SWITCH_ON,  # 8
    (_S.OPERATION_ENABLED, _C.SWITCH_ON): _S.SWITCHED_ON,  # 5
    (_S.QUICK_STOP_ACTIVE, _C.DISABLE_VOLTAGE): _S.SWITCH_ON_DISABLED,  # 12
    (_S.QUICK_STOP_ACTIVE, _C.ENABLE_OPERATION): _S.OPERATION_ENABLED,  # 16
}
"""Transitions by command; NOT_READY_TO_SWITCH_ON, FAULT_REACTION_ACTIVE and FAULT
have none: only the drive itself, or a fault reset, leaves them."""


def next_state(state: DriveState, controlword: int, previous_controlword: int) -> DriveState:
    """The state after the drive processes `controlword` (the previous one gives the
    fault-reset edge). A command that has no transition from `state` leaves it."""
    if state is DriveState.FAULT:
        rising = controlword & CW_FAULT_RESET and not previous_controlword & CW_FAULT_RESET
        return DriveState.SWITCH_ON_DISABLED if rising else state  # 15
    command = _command(controlword)
    if command is None:
        return state
    return _TRANSITIONS.get((state, command), state)
