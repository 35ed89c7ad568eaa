"""Error frames as SocketCAN reports them, whichever transport carries them.

A python-can error frame (`Message.is_error_frame`) carries the error class in its
arbitration id and the details in its data, with the bit values of Linux's
`include/uapi/linux/can/error.h`. SocketCAN delivers them from the controller (bus-off,
error-passive, restarts after `restart-ms`), and the local hub (drivers/can/hub.py)
injects the same ones, so a driver detects a bus error in one way on either.
Dataflow position: `read sensors`, when a driver drains a bus.
"""

from __future__ import annotations

import enum

ERROR_FRAME_LENGTH = 8


class ErrorClass(enum.IntFlag):
    """The class bits of an error frame's arbitration id (CAN_ERR_*)."""

    TX_TIMEOUT = 0x001
    LOST_ARBITRATION = 0x002
    CONTROLLER = 0x004
    """Details in data[1] (`ControllerStatus`)."""
    PROTOCOL = 0x008
    TRANSCEIVER = 0x010
    NO_ACK = 0x020
    BUS_OFF = 0x040
    BUS_ERROR = 0x080
    RESTARTED = 0x100
    """The controller left bus-off and is error-active again."""
    COUNTERS = 0x200
    """data[6] and data[7] hold the transmit and receive error counters."""


class ControllerStatus(enum.IntFlag):
    """data[1] of an error frame of class CONTROLLER (CAN_ERR_CRTL_*)."""

    RX_OVERFLOW = 0x01
    """Frames were lost: the receiver did not drain in time."""
    TX_OVERFLOW = 0x02
    RX_WARNING = 0x04
    TX_WARNING = 0x08
    RX_PASSIVE = 0x10
    TX_PASSIVE = 0x20
    ACTIVE = 0x40
    """Back to error-active."""


NO_STATUS = ControllerStatus(0)


def error_data(
    controller: ControllerStatus = NO_STATUS,
    tx_errors: int = 0,
    rx_errors: int = 0,
) -> bytes:
    """The 8 data bytes of an error frame: controller status, error counters."""
    return bytes((0, int(controller), 0, 0, 0, 0, tx_errors & 0xFF, rx_errors & 0xFF))


def is_bus_off(error_class: int) -> bool:
    return bool(error_class & ErrorClass.BUS_OFF)


def is_error_passive(error_class: int, data: bytes | bytearray) -> bool:
    passive = ControllerStatus.RX_PASSIVE | ControllerStatus.TX_PASSIVE
    return bool(error_class & ErrorClass.CONTROLLER and len(data) > 1 and data[1] & passive)


def describe(error_class: int, data: bytes | bytearray) -> str:
    """A readable line for an event or a log: `bus-off`, `controller: rx passive`, ..."""
    parts = [
        name.lower().replace("_", " ")
        for flag in ErrorClass
        if error_class & flag and (name := flag.name) is not None
    ]
    if error_class & ErrorClass.CONTROLLER and len(data) > 1:
        details = [
            name.lower().replace("_", " ")
            for flag in ControllerStatus
            if data[1] & flag and (name := flag.name) is not None
        ]
        if details:
            parts.append("(" + ", ".join(details) + ")")
    return " ".join(parts) or f"error class 0x{error_class:X}"
