"""Simulated devices: what the real encoders, drives, load cell and IMU would report.

Each device reads the plant and wearer through its sensor model (quantisation, filtering,
noise, bias) and implements the interface of `drivers.interfaces`, exactly like the CAN
devices will. `sample()` is the device's own 1 kHz sampling, called by the simulated rig
after the physics step. Each has the zero a calibration sets (`offset_rad`, `tare_N`,
`bias_offset_rad_s`: subtracted from what it reports; 0 as built).
Dataflow position: `read sensors` / `write commands`.
"""

from __future__ import annotations

import math
import random
from types import TracebackType
from typing import Self

from drivers.interfaces import AngleReading, ForceReading, ImuSample, MotorDriveState
from drivers.params.shank_imu import ShankImuParams
from drivers.sim.wearer import SimulatedWearer

_TWO_PI = 2.0 * math.pi


def _quantise(value: float, step: float) -> float:
    return math.floor(value / step + 0.5) * step


class SimulatedMotorDrive:
    """A current-mode drive: saturates commands at its limit, reports encoder state."""

    __slots__ = (
        "_alpha",
        "_counts_step_rad",
        "_current_noise_A",
        "_last_position_rad",
        "_rng",
        "_state",
        "_velocity_rad_s",
        "commanded_current_A",
        "current_limit_A",
        "offset_rad",
    )

    def __init__(
        self,
        current_limit_A: float,
        counts_per_rev: int,
        velocity_filter_cutoff_Hz: float,
        current_noise_A: float,
        period_s: float,
        rng: random.Random,
    ) -> None:
        self.current_limit_A = current_limit_A
        self._counts_step_rad = _TWO_PI / counts_per_rev
        self._current_noise_A = current_noise_A
        self._alpha = 1.0 - math.exp(-_TWO_PI * velocity_filter_cutoff_Hz * period_s)
        self._rng = rng
        self.commanded_current_A = 0.0
        self._last_position_rad = 0.0
        self._velocity_rad_s = 0.0
        self.offset_rad = 0.0
        self._state = MotorDriveState(0.0, 0.0, 0.0)

    def read(self) -> MotorDriveState:
        return self._state

    def command_current(self, current_A: float) -> None:
        if not math.isfinite(current_A):
            current_A = 0.0  # a drive never passes a non-finite set point on
        limit = self.current_limit_A
        self.commanded_current_A = max(-limit, min(limit, current_A))

    def sample(self, shaft_angle_rad: float, period_s: float, time_ns: int) -> None:
        """The drive's own sampling of its encoder and current sensor."""
        position = _quantise(shaft_angle_rad, self._counts_step_rad)
        raw_velocity = (position - self._last_position_rad) / period_s
        self._last_position_rad = position
        self._velocity_rad_s += self._alpha * (raw_velocity - self._velocity_rad_s)
        current = self.commanded_current_A + self._rng.gauss(0.0, self._current_noise_A)
        self._state = MotorDriveState(
            position - self.offset_rad, self._velocity_rad_s, current, time_ns
        )

    def reset_encoder(self, shaft_angle_rad: float) -> None:
        self._last_position_rad = _quantise(shaft_angle_rad, self._counts_step_rad)
        self._velocity_rad_s = 0.0
        self._state = MotorDriveState(self._last_position_rad - self.offset_rad, 0.0, 0.0)

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.command_current(0.0)


class SimulatedAngleEncoder:
    """An absolute joint encoder of `counts_per_rev` counts."""

    __slots__ = ("_reading", "_step_rad", "offset_rad")

    def __init__(self, counts_per_rev: int) -> None:
        self._step_rad = _TWO_PI / counts_per_rev
        self.offset_rad = 0.0
        self._reading = AngleReading(0.0)

    def read(self) -> AngleReading:
        return self._reading

    def sample(self, angle_rad: float, time_ns: int) -> None:
        angle = _quantise(angle_rad, self._step_rad) - self.offset_rad
        self._reading = AngleReading(angle, time_ns)


class SimulatedForceSensor:
    """The load cell at the heel end of the cable: the cable force plus white noise."""

    __slots__ = ("_noise_N", "_reading", "_rng", "tare_N")

    def __init__(self, noise_N: float, rng: random.Random) -> None:
        self._noise_N = noise_N
        self._rng = rng
        self.tare_N = 0.0
        self._reading = ForceReading(0.0)

    def read(self) -> ForceReading:
        return self._reading

    def sample(self, force_N: float, time_ns: int) -> None:
        noisy = force_N + self._rng.gauss(0.0, self._noise_N)
        self._reading = ForceReading(noisy - self.tare_N, time_ns)


class SimulatedShankImu:
    """Gyroscope and accelerometer on the shank, from the wearer's segment kinematics."""

    __slots__ = ("_bias_rad_s", "_params", "_rng", "_sample", "bias_offset_rad_s")

    def __init__(self, params: ShankImuParams, rng: random.Random) -> None:
        self._params = params
        self._rng = rng
        self._bias_rad_s = rng.uniform(-params.gyro_bias_max_rad_s, params.gyro_bias_max_rad_s)
        self.bias_offset_rad_s = 0.0
        self._sample = ImuSample(0.0, 0.0, 9.81)

    @property
    def bias_rad_s(self) -> float:
        """The gyroscope's true bias, for test harnesses: what a calibration should find."""
        return self._bias_rad_s

    def read(self) -> ImuSample:
        return self._sample

    def sample(self, wearer: SimulatedWearer, time_ns: int) -> None:
        p = self._params
        gauss = self._rng.gauss
        # Gyro sign: positive when the distal end moves backward (docs/conventions.md).
        omega = -wearer.shank_velocity_rad_s + self._bias_rad_s + gauss(0.0, p.gyro_noise_rad_s)
        omega -= self.bias_offset_rad_s
        # Hip fixed in the treadmill frame; knee on the thigh; IMU on the shank.
        lt = wearer.params.thigh_length_m
        d = p.distance_below_knee_m
        th, thd, thdd = (
            wearer.thigh_angle_rad,
            wearer.thigh_velocity_rad_s,
            wearer.thigh_acceleration_rad_s2,
        )
        sh, shd, shdd = (
            wearer.shank_angle_rad,
            wearer.shank_velocity_rad_s,
            wearer.shank_acceleration_rad_s2,
        )
        ax = lt * (thdd * math.cos(th) - thd * thd * math.sin(th))
        ax += d * (shdd * math.cos(sh) - shd * shd * math.sin(sh))
        az = lt * (thdd * math.sin(th) + thd * thd * math.cos(th))
        az += d * (shdd * math.sin(sh) + shd * shd * math.cos(sh))
        fz = az + wearer.params.gravity_m_s2  # specific force = acceleration - gravity
        forward = ax * math.cos(sh) + fz * math.sin(sh)
        along = -ax * math.sin(sh) + fz * math.cos(sh)
        self._sample = ImuSample(
            omega,
            forward + gauss(0.0, p.accel_noise_m_s2),
            along + gauss(0.0, p.accel_noise_m_s2),
            time_ns,
        )
