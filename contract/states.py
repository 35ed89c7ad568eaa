"""The enumerated words of the contract: rig states, event kinds and fault codes.

Status, events, replies and recordings carry these as strings on the bus (a StrEnum
encodes as its value), so a client that knows only JSON reads them as before, and a
typed client decodes them into these enums and learns of an unknown word at once.
"""

from __future__ import annotations

from enum import StrEnum


class RigState(StrEnum):
    """The rig's state machine (docs/server.md)."""

    IDLE = "idle"
    """Currents zero; everything measured and published."""
    RUNNING = "running"
    """The controllers drive both actuators; currents fade in after start."""
    STOPPING = "stopping"
    """Currents fade to zero over the stop ramp, then idle."""
    ESTOP = "estop"
    """Zero current, latched until reset."""
    FAULT = "fault"
    """Zero current after a fault, latched until reset."""
    EXPERIMENT = "experiment"
    """An identification experiment drives the actuators (server/experiments/); it ends
    by itself, by stop or by E-STOP, back to idle."""
    HOMING = "homing"
    """The test robot drives its stages slowly onto their limit switches to find its
    zero (rig type `testrobot`); it ends by itself back to idle, or in a fault."""


class EventKind(StrEnum):
    """What an `Event` reports."""

    STATE = "state"
    FAULT = "fault"
    PARAM = "param"
    MARKER = "marker"
    COMMAND = "command"
    CALIBRATION = "calibration"
    """A calibration's start, each offset it found, and its end or failure."""
    EXPERIMENT = "experiment"
    """An experiment's begin, each part and step, each rest and its end
    (contract/experiments.py)."""


class FaultCode(StrEnum):
    """Why the rig latched a fault; a status's `faults` are `code: detail`."""

    NON_FINITE_SENSOR = "non_finite_sensor"
    STALE_SENSOR = "stale_sensor"
    DRIVER_NOT_ANSWERING = "driver_not_answering"
    OVERRUNS = "overruns"
    TORQUE_LIMIT = "torque_limit"
    CABLE_FORCE_LIMIT = "cable_force_limit"
    ANKLE_RANGE = "ankle_range"
    DEADMAN = "deadman"
    INTERNAL = "internal_error"
    DRIVE_FAULT = "drive_fault"
    """A drive reported a fault: an EMCY frame, or its statusword's fault bit."""
    LIMIT_SWITCH = "limit_switch"
    """The test robot: a stage reached an end switch outside homing."""
    TRACKING_ERROR = "tracking_error"
    """The test robot: a stage is further from its reference than the rig allows."""
    GROUND_FORCE_LIMIT = "ground_force_limit"
    """The test robot: the foot's load cell reads more than the rig allows."""
    HOMING_FAILED = "homing_failed"
    """The test robot: a switch was not found within the stage's travel and time."""
    BUS_ERROR = "bus_error"
    """The CAN bus: error passive, bus-off, a full transmit queue, or too many malformed
    or unexpected frames."""


TESTROBOT_FAULT_CODES = frozenset(
    {
        FaultCode.LIMIT_SWITCH,
        FaultCode.TRACKING_ERROR,
        FaultCode.GROUND_FORCE_LIMIT,
        FaultCode.HOMING_FAILED,
    }
)
"""The test robot's own fault codes; no other rig type latches them."""
