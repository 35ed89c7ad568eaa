"""The bypass rig's devices and backend: the hardware boundary of the biarticular rig.

Every device of the rig, simulated or on the CAN bus, implements one of these small
interfaces. The control stack sees only these readings (SI units, sensor frames) and
writes only motor currents; it never sees simulator internals. Each reading carries the
time its device sampled it (`time_ns`, on the backend's clock `RigBackend.now_ns`), so
the server sees the age of every device on its own. A `RigBackend` is one rig's devices
with their lifecycle; what only a simulator can do is the optional `SimulationControls`,
and a backend whose readings are zeroed by a calibration offers `RigCalibration`.
Dataflow position: `read sensors` and `write commands` of the server loop.
"""

from __future__ import annotations

from dataclasses import dataclass
from types import TracebackType
from typing import Protocol, Self

import numpy as np
from numpy.typing import NDArray

from drivers.params.ankle_prosthesis import AnkleProsthesisParams
from drivers.params.bowden_actuator import BowdenActuatorParams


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
    time_ns: int = 0
    """When the drive sampled this, on the backend's clock."""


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
    time_ns: int = 0
    """When the IMU sampled this, on the backend's clock."""


@dataclass(frozen=True, slots=True)
class AngleReading:
    """One reading of an absolute joint encoder."""

    angle_rad: float
    time_ns: int = 0
    """When the encoder sampled this, on the backend's clock."""


@dataclass(frozen=True, slots=True)
class ForceReading:
    """One reading of the load cell."""

    force_N: float
    time_ns: int = 0
    """When the load cell sampled this, on the backend's clock."""


class MotorDrive(Protocol):
    """A current-mode motor drive: read encoder state, command current.

    Used as a context manager: leaving the block always commands zero current, whatever
    exception ends it.
    """

    @property
    def current_limit_A(self) -> float:
        """The drive's own hardware current limit; commands beyond it are saturated."""
        ...

    def read(self) -> MotorDriveState:
        """The newest sample; never waits for a new one."""
        ...

    def command_current(self, current_A: float) -> None:
        """The current for this cycle. The server calls it once per tick, after every
        check; a CAN drive puts it on the wire here, so it must not block either."""
        ...

    def __enter__(self) -> Self: ...

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None: ...


class AngleSensor(Protocol):
    """An absolute joint encoder (ankle of the prosthesis, knee of the orthosis)."""

    def read(self) -> AngleReading: ...


class ForceSensor(Protocol):
    """The load cell at the heel end of the Bowden cable."""

    def read(self) -> ForceReading: ...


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


@dataclass(frozen=True, slots=True)
class BackendFault:
    """What a backend found wrong on its bus this cycle, beyond what the readings show."""

    code: str
    """"drive_fault" (an EMCY, a drive's statusword fault bit) or "bus_error" (error
    passive, bus-off, a full transmit queue, too many malformed or unexpected frames)."""
    detail: str
    """Names the device and what it said, e.g. "ankle_drive: EMCY 0x2310 (overcurrent)"."""


@dataclass(frozen=True, slots=True)
class LegSegments:
    """The wearer's leg in the rig, as the backend knows it (for drawing and reports)."""

    thigh_length_m: float
    """Hip to knee axis."""
    shank_length_m: float
    """Knee axis to ankle axis."""


DEVICE_NAMES = (
    "ankle_drive",
    "ankle_encoder",
    "bowden_drive",
    "bowden_force_sensor",
    "knee_encoder",
    "shank_imu",
)
"""The roles of `RigDevices`, in the order the server reads them."""


@dataclass(frozen=True, slots=True)
class CalibrationOffsets:
    """What a backend subtracts from each raw reading before the server sees it
    (calibrated = raw - offset), in the readings' own units."""

    load_cell_N: float = 0.0
    """The load cell's tare: its reading with the cable slack."""
    gyro_bias_rad_s: float = 0.0
    """The gyroscope's reading with the shank still."""
    prosthesis_motor_rad: float = 0.0
    """The prosthesis motor encoder (motor side) where the series spring's torque is zero."""
    ankle_encoder_rad: float = 0.0
    """The ankle encoder's reading in the reference pose (0 rad: neutral)."""
    knee_encoder_rad: float = 0.0
    """The knee encoder's reading in the reference pose (0 rad: extended)."""


@dataclass(frozen=True, slots=True)
class Calibration:
    """One calibration of a rig: its offsets and when they were taken."""

    offsets: CalibrationOffsets
    taken_at: str
    """ISO 8601 in UTC, e.g. "2026-03-02T10:15:00+00:00"; "as built" for a simulator's."""


@dataclass(slots=True)
class BusCounts:
    """What a backend counts of its bus since it opened, updated in place by `sync`;
    always zero for a simulator. The server's status shows them (`drivers`)."""

    late_frames: int = 0
    """Expected frames not in when their cycle's drain ended (read a cycle late, or
    never: then the device goes stale)."""
    short_cycles: int = 0
    """Cycles whose drain ended with some expected frame still out."""
    bad_frames: int = 0
    """Frames of a wrong length or an unexpected ID."""


class RigCalibration(Protocol):
    """The capability of a backend whose readings are zeroed by a calibration.

    The server collects a run of readings while idle, computes the offsets and hands
    them here (server/calibration.py); the backend applies them in its decoding, so
    every reading the server sees is calibrated, and keeps them (the CAN rig in a file
    next to its RIG.toml). `start` is refused while `calibrated` is False."""

    @property
    def calibrated(self) -> bool: ...

    @property
    def calibration(self) -> Calibration | None:
        """The calibration applied now; None: the readings are raw."""
        ...

    @property
    def summary(self) -> str:
        """For the status: where the calibration came from, or why there is none."""
        ...

    def apply(self, calibration: Calibration) -> str:
        """Subtract its offsets from every reading from the next one on, and keep it.
        Returns where it was kept (a file, or "" in memory only); raises OSError when it
        could not be saved, with the offsets applied all the same."""
        ...


class WearerGait(Protocol):
    """A normative gait at one speed, on a uniform phase grid: what a simulated wearer
    walks by. The server's normative curves implement it; the simulator only reads it."""

    @property
    def stride_time_s(self) -> float: ...
    @property
    def toe_off_phase(self) -> float: ...
    @property
    def ankle_angle_rad(self) -> NDArray[np.float64]: ...
    @property
    def ankle_angle_rad_per_phase(self) -> NDArray[np.float64]: ...
    @property
    def ankle_moment_Nm_per_kg(self) -> NDArray[np.float64]: ...
    @property
    def knee_angle_rad(self) -> NDArray[np.float64]: ...
    @property
    def knee_angle_rad_per_phase(self) -> NDArray[np.float64]: ...
    @property
    def thigh_angle_rad(self) -> NDArray[np.float64]: ...
    @property
    def thigh_angle_rad_per_phase(self) -> NDArray[np.float64]: ...
    @property
    def thigh_angle_rad_per_phase2(self) -> NDArray[np.float64]: ...
    @property
    def knee_angle_rad_per_phase2(self) -> NDArray[np.float64]: ...


@dataclass(frozen=True, slots=True)
class SimulationTruth:
    """What only a simulator knows, for test harnesses and offline reports; never
    for the controllers."""

    time_s: float
    stance: bool
    """The simulated foot is on the ground."""
    stride_index: int
    """Touchdowns of the wearer so far."""
    stride_time_s: float
    """The wearer's stride time now."""
    gait_phase: float
    """The wearer's true phase in its stride, 0 at its touchdown."""


class SimulationControls(Protocol):
    """The capability of a simulated backend: drills and wearer changes.

    The server uses it only when a backend offers it (`RigBackend.simulation`)."""

    @property
    def faults(self) -> tuple[str, ...]:
        """The fault drills `inject` accepts; "none" clears the present one."""
        ...

    def inject(self, fault: str) -> None: ...

    def change_gait(self, gait: WearerGait) -> None:
        """The wearer walks by another gait (a new speed) from its next stride."""
        ...

    def set_user_mass(self, mass_kg: float) -> None: ...

    def hold_reference_pose(self, hold: bool) -> None:
        """The wearer does what an operator asks before a calibration: stands with the
        knee extended, the shank still, the foot neutral and unloaded, the cable slack
        (True), or walks on from where it stopped (False)."""
        ...

    @property
    def poses(self) -> tuple[str, ...]:
        """The poses `take_pose` accepts (contract/experiments.py, Pose)."""
        ...

    def take_pose(self, pose: str) -> None:
        """The wearer takes a pose an identification experiment asks of the operator
        (the foot unloaded, the cable detached, standing with the knee straight or bent)
        or walks on (`walking`), the rig placed at rest in it; ValueError for any other."""
        ...

    def truth(self) -> SimulationTruth: ...

    def plant_truth(self) -> dict[str, dict[str, float]]:
        """The simulated plant's true device parameters (the nominal ones, perturbed by
        any mismatch): tables `ankle` and `bowden` keyed by the field names of
        drivers/params/, in their SI units; for comparing an identification with."""
        ...


class RigBackend(Protocol):
    """One rig's devices and their lifecycle: the server's only way to the hardware.

    open -> configure -> calibrate -> enable, then per tick `sync` and the devices'
    reads and writes, then close. Every step outside the tick may take its time and
    fails with an error that names the device and the step; nothing in the tick waits.
    Used as a context manager: leaving it closes, whatever exception ends the block.
    """

    @property
    def kind(self) -> str:
        """ "sim" or "can": what the status reports as the drivers."""
        ...

    @property
    def devices(self) -> RigDevices: ...

    @property
    def ankle(self) -> AnkleProsthesisParams:
        """The nominal parameters the controllers are designed for."""
        ...

    @property
    def bowden(self) -> BowdenActuatorParams: ...

    @property
    def segments(self) -> LegSegments:
        """The wearer's thigh and shank: the simulated wearer's, or the config's."""
        ...

    @property
    def simulation(self) -> SimulationControls | None:
        """The simulator's drills and wearer changes; None on hardware."""
        ...

    @property
    def calibration(self) -> RigCalibration | None:
        """The offsets of its readings; None: nothing to zero, calibrated as built."""
        ...

    def open(self) -> None:
        """Reach every device (a simulator builds its world)."""
        ...

    def configure(self) -> None: ...

    def calibrate(self) -> None:
        """Apply the calibration kept from an earlier run, if any (the CAN rig's file);
        taking a new one is the server's `calibrate` command (`RigCalibration`)."""
        ...

    def enable(self) -> None:
        """Bring every drive to the state in which it takes currents."""
        ...

    def sync(self, t_s: float) -> None:
        """At the top of each tick, for the deadline at `t_s` since the loop started:
        a simulator lets its world run up to it, a CAN backend sends SYNC and drains."""
        ...

    def now_ns(self) -> int:
        """The clock of the readings' `time_ns`; their age is `now_ns() - time_ns`."""
        ...

    @property
    def counts(self) -> BusCounts:
        """Its bus's counts (one object, updated in place)."""
        ...

    def check(self) -> BackendFault | None:
        """After this tick's reads: a fault the bus itself reported, else None. Latched
        by the backend until `clear_faults`; never waits."""
        ...

    def clear_faults(self) -> None:
        """The operator's reset: forget latched faults (a drive in fault is asked to
        reset at its next enable)."""
        ...

    def close(self) -> None:
        """Leave every drive at zero current and release the devices."""
        ...

    def __enter__(self) -> Self: ...

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None: ...
