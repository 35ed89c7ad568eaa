"""Calibration of the rig: offsets from a run of readings taken while idle and still.

The operator puts the rig in the reference pose: the cable slack, the shank still, the
foot neutral (ankle 0 rad) and unloaded (zero spring torque), the knee extended (0 rad),
and sends `calibrate`. The loop then collects `CalibrationLimits.duration_s` of ticks
(`CalibrationRun.add`, one row per tick, without waiting) and computes:

    load-cell tare        mean force (the cable is slack, so all of it is offset)
    gyroscope bias        mean angular velocity (the shank is still)
    ankle, knee offsets   mean angle minus the reference pose's angle (0 rad)
    motor encoder zero    where the series spring's torque is zero, eq. (2):
                          M_P = k_P (q_P (phi_raw - zero) + alpha) = 0
                          -> zero = mean(phi_raw + alpha / q_P), alpha calibrated

A run is refused, saying why, when a reading was not finite or stale, or when the rig
was not still: the spread of the gyroscope, of either joint angle, of the spring torque
or of the cable force beyond its limit, or a tare or bias too large to be an offset.
The backend sees calibrated readings (raw - offset), so a run is turned back into raw
readings with the offsets applied while it was taken (`CalibrationRun.raw`).
`Calibrator` is the procedure on one backend, from the command to its end: it tells a
simulated wearer to hold the pose, collects, computes, hands the offsets to the
backend's `RigCalibration` (which applies and keeps them) and reports each step.
Dataflow position: the end of the tick, while a calibration runs.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from datetime import UTC, datetime

import numpy as np
from numpy.typing import NDArray

from drivers.interfaces import Calibration, CalibrationOffsets, RigBackend
from server.sensing import SensorFrame

POSE = (
    "the cable slack, the shank still and the foot in the reference pose (ankle 0 rad: "
    "neutral, knee 0 rad: extended, the foot unloaded)"
)
_COLUMNS = ("load_cell_N", "gyro_rad_s", "prosthesis_motor_rad", "ankle_rad", "knee_rad")


class CalibrationRefusedError(ValueError):
    """A run that gives no calibration; the message says why, for the operator."""


@dataclass(frozen=True, slots=True)
class CalibrationLimits:
    """How long a calibration collects and how still the rig must be meanwhile."""

    duration_s: float = 0.5
    gyro_spread_max_rad_s: float = 0.1
    """Standard deviation of the gyroscope: its noise is about 0.02 rad/s; walking, 1."""
    gyro_bias_max_rad_s: float = 0.2
    """A larger mean is a moving shank or a broken gyroscope, not a bias."""
    angle_span_max_rad: float = math.radians(1.0)
    """Largest minus smallest angle of either joint encoder."""
    spring_torque_span_max_Nm: float = 2.0
    """Largest minus smallest spring torque: a foot that was loaded or moved."""
    force_spread_max_N: float = 10.0
    """Standard deviation of the load cell: a cable that is not slack tugs."""
    tare_max_N: float = 100.0
    """A larger reading is a cable under tension, not the load cell's offset."""
    sample_age_max_s: float = 0.005
    """The oldest reading of any tick of the run (the safety gate's stale limit)."""


@dataclass(frozen=True, slots=True)
class RawRun:
    """A run of raw readings, one per tick, in SI."""

    load_cell_N: NDArray[np.float64]
    gyro_rad_s: NDArray[np.float64]
    prosthesis_motor_rad: NDArray[np.float64]
    """Motor side, before the gear ratio q_P."""
    ankle_rad: NDArray[np.float64]
    knee_rad: NDArray[np.float64]
    oldest_sample_age_s: float = 0.0
    """The oldest reading's age over every tick of the run."""


def load_cell_tare_N(force_N: NDArray[np.float64]) -> float:
    """With the cable slack the load cell reads its offset alone."""
    return float(np.mean(force_N))


def gyro_bias_rad_s(angular_velocity_rad_s: NDArray[np.float64]) -> float:
    """With the shank still the gyroscope reads its bias alone."""
    return float(np.mean(angular_velocity_rad_s))


def pose_offset_rad(angle_rad: NDArray[np.float64], reference_rad: float = 0.0) -> float:
    """A joint encoder's offset: its mean reading minus the reference pose's angle."""
    return float(np.mean(angle_rad)) - reference_rad


def motor_zero_rad(
    motor_rad: NDArray[np.float64], ankle_rad: NDArray[np.float64], gear_ratio: float
) -> float:
    """The motor angle of zero spring torque, eq. (2): q_P (phi - zero) + alpha = 0, with
    `ankle_rad` the calibrated ankle angle of the same ticks."""
    return float(np.mean(motor_rad + ankle_rad / gear_ratio))


def offsets_from_run(
    run: RawRun, gear_ratio: float, spring_stiffness_Nm_per_rad: float, limits: CalibrationLimits
) -> CalibrationOffsets:
    """The offsets of a run of raw readings; CalibrationRefusedError says why there are none."""
    columns = {name: getattr(run, name) for name in _COLUMNS}
    if any(len(values) == 0 for values in columns.values()):
        raise CalibrationRefusedError("no readings were collected")
    for name, values in columns.items():
        if not np.all(np.isfinite(values)):
            raise CalibrationRefusedError(f"the readings were not finite ({_DEVICES[name]})")
    if run.oldest_sample_age_s > limits.sample_age_max_s:
        raise CalibrationRefusedError(
            f"the readings were stale: one was {run.oldest_sample_age_s * 1e3:.1f} ms old "
            f"(at most {limits.sample_age_max_s * 1e3:g} ms)"
        )
    gyro_spread = float(np.std(run.gyro_rad_s))
    if gyro_spread > limits.gyro_spread_max_rad_s:
        raise CalibrationRefusedError(
            f"the shank moved: the gyroscope's spread was {gyro_spread:.3f} rad/s "
            f"(at most {limits.gyro_spread_max_rad_s:g} rad/s)"
        )
    for joint, values in (("ankle", run.ankle_rad), ("knee", run.knee_rad)):
        span = float(np.ptp(values))
        if span > limits.angle_span_max_rad:
            raise CalibrationRefusedError(
                f"the {joint} moved by {span:.4f} rad (at most {limits.angle_span_max_rad:.4f})"
            )
    ankle = pose_offset_rad(run.ankle_rad)
    knee = pose_offset_rad(run.knee_rad)
    alpha = run.ankle_rad - ankle
    spring_Nm = spring_stiffness_Nm_per_rad * (gear_ratio * run.prosthesis_motor_rad + alpha)
    spring_span = float(np.ptp(spring_Nm))
    if spring_span > limits.spring_torque_span_max_Nm:
        raise CalibrationRefusedError(
            f"the foot was loaded or the motor moved: the spring torque varied by "
            f"{spring_span:.2f} Nm (at most {limits.spring_torque_span_max_Nm:g} Nm)"
        )
    force_spread = float(np.std(run.load_cell_N))
    if force_spread > limits.force_spread_max_N:
        raise CalibrationRefusedError(
            f"the cable force varied (spread {force_spread:.1f} N, at most "
            f"{limits.force_spread_max_N:g} N): is the cable slack?"
        )
    tare = load_cell_tare_N(run.load_cell_N)
    if abs(tare) > limits.tare_max_N:
        raise CalibrationRefusedError(
            f"the load cell read {tare:.1f} N: the cable is not slack (a tare is at most "
            f"{limits.tare_max_N:g} N)"
        )
    bias = gyro_bias_rad_s(run.gyro_rad_s)
    if abs(bias) > limits.gyro_bias_max_rad_s:
        raise CalibrationRefusedError(
            f"the gyroscope read {bias:.3f} rad/s on average: the shank was turning (a bias "
            f"is at most {limits.gyro_bias_max_rad_s:g} rad/s)"
        )
    return CalibrationOffsets(
        load_cell_N=tare,
        gyro_bias_rad_s=bias,
        prosthesis_motor_rad=motor_zero_rad(run.prosthesis_motor_rad, alpha, gear_ratio),
        ankle_encoder_rad=ankle,
        knee_encoder_rad=knee,
    )


_DEVICES = {
    "load_cell_N": "bowden_force_sensor",
    "gyro_rad_s": "shank_imu",
    "prosthesis_motor_rad": "ankle_drive",
    "ankle_rad": "ankle_encoder",
    "knee_rad": "knee_encoder",
}


class CalibrationRun:
    """The readings of a calibration in progress, one row per tick, preallocated."""

    __slots__ = ("_rows", "count", "oldest_sample_age_s", "who")

    def __init__(self, ticks: int, who: str) -> None:
        self._rows = np.zeros((ticks, len(_COLUMNS)))
        self.count = 0
        self.oldest_sample_age_s = 0.0
        self.who = who

    @property
    def full(self) -> bool:
        return self.count == len(self._rows)

    def add(self, frame: SensorFrame, sample_age_s: float) -> None:
        """This tick's readings, as the server sees them (calibrated by the old offsets)."""
        row = self._rows[self.count]
        row[0] = frame.bowden_force_N
        row[1] = frame.shank_angular_velocity_rad_s
        row[2] = frame.prosthesis_motor_angle_rad
        row[3] = frame.ankle_angle_rad
        row[4] = frame.knee_angle_rad
        self.count += 1
        self.oldest_sample_age_s = max(self.oldest_sample_age_s, sample_age_s)

    def raw(self, applied: CalibrationOffsets) -> RawRun:
        """The run as the devices read it: each reading plus the offset applied to it."""
        rows = self._rows[: self.count]
        return RawRun(
            load_cell_N=rows[:, 0] + applied.load_cell_N,
            gyro_rad_s=rows[:, 1] + applied.gyro_bias_rad_s,
            prosthesis_motor_rad=rows[:, 2] + applied.prosthesis_motor_rad,
            ankle_rad=rows[:, 3] + applied.ankle_encoder_rad,
            knee_rad=rows[:, 4] + applied.knee_encoder_rad,
            oldest_sample_age_s=self.oldest_sample_age_s,
        )


def describe_offsets(offsets: CalibrationOffsets) -> list[str]:
    """One line per offset, with its unit, for the events."""
    return [
        f"load-cell tare {offsets.load_cell_N:.3f} N",
        f"gyroscope bias {offsets.gyro_bias_rad_s:.5f} rad/s",
        f"prosthesis motor encoder zero {offsets.prosthesis_motor_rad:.5f} rad (motor side)",
        f"ankle encoder offset {offsets.ankle_encoder_rad:.5f} rad",
        f"knee encoder offset {offsets.knee_encoder_rad:.5f} rad",
    ]


class Calibrator:
    """One backend's calibration procedure; `report(detail, who)` emits each step."""

    def __init__(
        self,
        backend: RigBackend,
        limits: CalibrationLimits,
        period_s: float,
        report: Callable[[str, str], None],
    ) -> None:
        self._backend = backend
        self._limits = limits
        self._ticks = max(1, round(limits.duration_s / period_s))
        self._report = report
        self._run: CalibrationRun | None = None
        self.changed = True
        """Set when `status` may have changed; the loop process clears it."""

    @property
    def running(self) -> bool:
        return self._run is not None

    def start(self, who: str) -> str:
        """Begin collecting (the rig is idle); returns why not, or "" when started."""
        if self._run is not None:
            return "calibrate refused: a calibration is running"
        if self._backend.calibration is None:
            self._report(f"nothing to zero on the {self._backend.kind} rig", who)
            return ""
        self._run = CalibrationRun(self._ticks, who)
        self.changed = True
        simulation = self._backend.simulation
        if simulation is not None:  # the simulated wearer does as the operator asks
            simulation.hold_reference_pose(True)
        duration = self._limits.duration_s
        self._report(f"calibration started by {who}: hold {POSE} for {duration:g} s", who)
        return ""

    def status(self) -> tuple[bool | None, str]:
        """(calibrated, where it came from) for the status; None: nothing to zero."""
        calibration = self._backend.calibration
        if calibration is None:
            return None, "nothing to zero"
        summary = calibration.summary
        if self._run is not None:
            summary = f"calibrating; until done: {summary}"
        return calibration.calibrated, summary

    def tick(self, frame: SensorFrame, sample_age_s: float, abort: str) -> None:
        """This tick's row, or the end of the run: `abort` says why it cannot go on."""
        run = self._run
        if run is None:
            return
        if abort:
            self._end(run, abort)
            return
        run.add(frame, sample_age_s)
        if run.full:
            self._finish(run)

    def _finish(self, run: CalibrationRun) -> None:
        calibration = self._backend.calibration
        assert calibration is not None
        applied = calibration.calibration
        before = applied.offsets if applied is not None else CalibrationOffsets()
        ankle = self._backend.ankle
        try:
            offsets = offsets_from_run(
                run.raw(before),
                ankle.gear_ratio_rad_per_rad,
                ankle.spring_stiffness_Nm_per_rad,
                self._limits,
            )
        except CalibrationRefusedError as refused:
            self._end(run, str(refused))
            return
        for line in describe_offsets(offsets):
            self._report(line, run.who)
        taken_at = datetime.now(UTC).isoformat(timespec="seconds")
        try:
            where = calibration.apply(Calibration(offsets, taken_at))
        except OSError as error:
            self._end(run, None, f"calibration done, but not saved: {error}")
            return
        self._end(run, None, f"calibration done: kept in {where or 'memory only'}")

    def _end(self, run: CalibrationRun, refused: str | None, done: str = "") -> None:
        self._run = None
        self.changed = True
        simulation = self._backend.simulation
        if simulation is not None:
            simulation.hold_reference_pose(False)
        if refused is not None:
            calibration = self._backend.calibration
            kept = "the rig stays uncalibrated"
            if calibration is not None and calibration.calibrated:
                kept = "the calibration before it stays"
            done = f"calibration failed: {refused}; {kept}"
        self._report(done, run.who)
