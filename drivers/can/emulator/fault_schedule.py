"""The fault schedule of the device emulator: `NODE:KIND@SECONDS`, parsed and checked.

    imu:silent@0.2            the IMU node stops sending 0.2 s after the first SYNC
    ankle_drive:emcy@1.5      the ankle drive goes to FAULT with an EMCY
    load_cell:none@3          clears the load cell's fault

NODE is a node's role (drivers.can.config.NODE_NAMES), KIND a `NodeFault` value
(node_faults.py: silent, emcy, stuck, nan, bus-off, or none to clear), SECONDS counts
from the emulator's first SYNC on CLOCK_MONOTONIC. A drive refuses `nan` here, at parse
time, since its PDOs carry integers. Dataflow position: the emulator's start-up.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from drivers.can.config import DRIVE_ROLES, NODE_NAMES
from drivers.can.emulator.node_faults import NodeFault

FORMAT = "NODE:KIND@SECONDS"
KINDS = tuple(fault.value for fault in NodeFault if fault is not NodeFault.NONE)
"""The kinds a fault may be; `none` clears one as well."""


@dataclass(frozen=True, slots=True)
class ScheduledFault:
    node: str
    fault: NodeFault
    after_first_sync_s: float

    @property
    def label(self) -> str:
        """`imu:silent`, as the argument named it."""
        return f"{self.node}:{self.fault.value}"


def parse_fault(text: str) -> ScheduledFault:
    """One `--fault` argument; ValueError saying what is wrong with it otherwise."""
    head, at, seconds_text = text.rpartition("@")
    node, colon, kind = head.partition(":")
    if not (at and colon and node and kind and seconds_text):
        raise ValueError(f"{text!r} is not {FORMAT} (e.g. imu:silent@0.2)")
    if node not in NODE_NAMES:
        raise ValueError(f"{text!r}: node {node!r} is not one of {', '.join(NODE_NAMES)}")
    try:
        fault = NodeFault(kind)
    except ValueError:
        raise ValueError(
            f"{text!r}: kind {kind!r} is not one of {', '.join(KINDS)} (or none)"
        ) from None
    if fault is NodeFault.NAN and node in DRIVE_ROLES:
        raise ValueError(f"{text!r}: a drive's PDOs carry integers, it cannot send NaN")
    try:
        seconds = float(seconds_text)
    except ValueError:
        raise ValueError(f"{text!r}: {seconds_text!r} is not a number of seconds") from None
    if not (math.isfinite(seconds) and seconds >= 0.0):
        raise ValueError(f"{text!r}: the time must be a finite number of seconds >= 0")
    return ScheduledFault(node, fault, seconds)
