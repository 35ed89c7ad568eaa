"""The hardware boundary: what a controller may read from and write to the rig.

Every device of the rig, simulated or on the CAN bus, implements one of these small
interfaces. The control stack sees only these readings (SI units, sensor frames) and
writes only motor currents; it never sees simulator internals. Dataflow position:
`read sensors` and `write commands` of the server loop.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from types import TracebackType
from typing import Protocol, Self


class DriverNotAnsweringError(RuntimeError):
    """A device did not answer in time (a CAN node gone silent, a cable pulled)."""


@dataclass(frozen=True, slots=True)
class MotorDriveState:
    """One reading of a current-mode motor drive with an incremental encoder."""

    position_rad: float
    """Motor shaft angle from the encoder, quantised to its counts."""
    velocity_rad_s: float
    """Motor shaft velocity as the drive estimates it from the encoder."""
    current_A: float
    """Measured motor current (after the drive's own current limit)."""


@dataclass(frozen=True, slots=True)
class ImuSample:
    """One reading of the shank IMU, sagittal plane only.

    The gyroscope axis is oriented so that `angular_velocity_rad_s` is positive when the
    shank's distal end moves backward: positive in stance, a large negative lobe in swing,
    a negative-to-positive crossing at the end of swing (docs/conventions.md).
    """

    angular_velocity_rad_s: float
    accel_forward_m_s2: float
    """Specific force along the shank's forward axis (sensor frame)."""
    accel_along_shank_m_s2: float
    """Specific force along the shank's long axis, proximal positive (about +9.81 standing)."""


class MotorDrive(Protocol):
    """A current-mode motor drive: read encoder state, command current.

    Used as a context manager: leaving the block always commands zero current, whatever
    exception ends it.
    """

    @property
    def current_limit_A(self) -> float:
        """The drive's own hardware current limit; commands beyond it are saturated."""
        ...

    def read(self) -> MotorDriveState: ...

    def command_current(self, current_A: float) -> None: ...

    def __enter__(self) -> Self: ...

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None: ...


class AngleSensor(Protocol):
    """An absolute joint encoder (ankle of the prosthesis, knee of the orthosis)."""

    def read_angle_rad(self) -> float: ...


class ForceSensor(Protocol):
    """The load cell at the heel end of the Bowden cable."""

    def read_force_N(self) -> float: ...


class Imu(Protocol):
    """The 6-axis IMU in the prosthesis shank, reduced to the sagittal plane."""

    def read(self) -> ImuSample: ...


@dataclass(frozen=True, slots=True)
class RigDevices:
    """Everything the control stack talks to, by role.

    Angles follow docs/conventions.md: ankle dorsiflexion positive, knee flexion positive.
    """

    ankle_drive: MotorDrive
    ankle_encoder: AngleSensor
    bowden_drive: MotorDrive
    bowden_force_sensor: ForceSensor
    knee_encoder: AngleSensor
    shank_imu: Imu
    sample_age_s: Callable[[], float] = lambda: 0.0
    """Age of the oldest of the devices' newest samples: a CAN driver's time since the
    last frame of its slowest node. Read once per tick, after the readings."""
