"""Faults injected at the hardware boundary of the simulated rig, for tests and drills.

`FaultyDevices` wraps a rig's devices and, when told, makes one of them misbehave the
way real hardware does: a reading turns NaN, a device stops sending (its newest sample
keeps its old timestamp and so ages), a drive stops answering, a sensor reads an absurd
value, or every read stalls long enough to overrun the loop. A wrapper never hides the
age of what it wraps: every reading it passes on keeps the time its device sampled it.
The control server runs unchanged on top; it offers `inject` only when its backend has
`SimulationControls`. Dataflow position: the world, under `read sensors`.
"""

from __future__ import annotations

import math
import time
from enum import StrEnum
from types import TracebackType
from typing import Self

from drivers.interfaces import (
    AngleReading,
    AngleSensor,
    DriverNotAnsweringError,
    ForceReading,
    ForceSensor,
    MotorDrive,
    MotorDriveState,
    RigDevices,
)


class InjectedFault(StrEnum):
    NONE = "none"
    NAN_ANKLE_ANGLE = "nan_ankle_angle"
    """The ankle encoder reads NaN."""
    STALE_FORCE = "stale_force"
    """The load cell stops sending: its newest sample ages."""
    BOWDEN_DRIVE_SILENT = "bowden_drive_silent"
    """The Bowden drive stops answering."""
    CABLE_OVERLOAD = "cable_overload"
    """The load cell reads 5000 N."""
    PROSTHESIS_OVERLOAD = "prosthesis_overload"
    """The ankle encoder reads 20 deg off, so the spring torque reads about 280 Nm."""
    ANKLE_OUT_OF_RANGE = "ankle_out_of_range"
    """The ankle encoder reads 60 deg."""
    STALL = "stall"
    """Every read of the ankle drive takes 3 ms, so the loop overruns."""


class FaultSwitch:
    """The one fault in force; each wrapper looks at it on every read."""

    __slots__ = ("fault",)

    def __init__(self) -> None:
        self.fault = InjectedFault.NONE


class _Drive:
    def __init__(
        self, inner: MotorDrive, switch: FaultSwitch, silent_on: InjectedFault | None, stalls: bool
    ) -> None:
        self._inner = inner
        self._switch = switch
        self._silent_on = silent_on
        self._stalls = stalls

    @property
    def current_limit_A(self) -> float:
        return self._inner.current_limit_A

    def read(self) -> MotorDriveState:
        fault = self._switch.fault
        if fault is self._silent_on:
            raise DriverNotAnsweringError("drive did not answer within 1 ms")
        if fault is InjectedFault.STALL and self._stalls:
            time.sleep(0.003)
        return self._inner.read()

    def command_current(self, current_A: float) -> None:
        self._inner.command_current(current_A)

    def __enter__(self) -> Self:
        self._inner.__enter__()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self._inner.__exit__(exc_type, exc, tb)


class _AnkleEncoder:
    def __init__(self, inner: AngleSensor, switch: FaultSwitch) -> None:
        self._inner = inner
        self._switch = switch

    def read(self) -> AngleReading:
        fault = self._switch.fault
        reading = self._inner.read()
        if fault is InjectedFault.NAN_ANKLE_ANGLE:
            return AngleReading(math.nan, reading.time_ns)
        if fault is InjectedFault.PROSTHESIS_OVERLOAD:
            return AngleReading(reading.angle_rad - math.radians(20.0), reading.time_ns)
        if fault is InjectedFault.ANKLE_OUT_OF_RANGE:
            return AngleReading(math.radians(60.0), reading.time_ns)
        return reading


class _ForceSensor:
    def __init__(self, inner: ForceSensor, switch: FaultSwitch) -> None:
        self._inner = inner
        self._switch = switch
        self._last_sent: ForceReading | None = None
        """The newest sample the load cell sent before it went silent."""

    def read(self) -> ForceReading:
        fault = self._switch.fault
        if fault is InjectedFault.STALE_FORCE:
            if self._last_sent is None:
                self._last_sent = self._inner.read()
            return self._last_sent  # no new sample arrives: the old one ages
        self._last_sent = None
        reading = self._inner.read()
        if fault is InjectedFault.CABLE_OVERLOAD:
            return ForceReading(5000.0, reading.time_ns)
        return reading


class FaultyDevices:
    """A rig's devices with a switch that injects one fault at a time."""

    def __init__(self, devices: RigDevices) -> None:
        self.switch = FaultSwitch()
        silent = InjectedFault.BOWDEN_DRIVE_SILENT
        self.devices = RigDevices(
            ankle_drive=_Drive(devices.ankle_drive, self.switch, None, stalls=True),
            ankle_encoder=_AnkleEncoder(devices.ankle_encoder, self.switch),
            bowden_drive=_Drive(devices.bowden_drive, self.switch, silent, stalls=False),
            bowden_force_sensor=_ForceSensor(devices.bowden_force_sensor, self.switch),
            knee_encoder=devices.knee_encoder,
            shank_imu=devices.shank_imu,
        )

    def inject(self, fault: InjectedFault) -> None:
        self.switch.fault = fault
