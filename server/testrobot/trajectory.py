"""The hip test robot's references at one gait speed: thigh angle and hip height over time.

The motion profiles that sec. 5-6 of Richter et al. 2014 track, with the first and second
derivatives whose sum enters eq. (23) as the feedforward theta_d'' + lambda theta_d'.
Both come from the shipped normative kinematics (`normative_curves(speed)`):

- thigh: q2_d = pi/2 - theta_thigh(phase), the paper's q2 (pi/2 hangs straight, the foot
  forward as q2 decreases) from the normative thigh angle (distal end anterior positive);
- hip height: the stance leg's hip above its foot, h(phase) = l_2 cos(theta_thigh) +
  l_3 cos(theta_thigh - theta_knee) with the robot's link lengths; the contralateral leg
  is the same leg half a stride later, and the hip rides on the longer of the two,
  H(phase) = max(h(phase), h(phase + 1/2)). H has kinks where support changes legs, so it
  is refitted with a few harmonics (`HIP_HARMONICS`): smooth and periodic, with analytic
  derivatives. The carriage follows q1_d = s_z - H - clearance + bias (z0 points down).

Dataflow position: gait speed in -> `TestRobotTrajectory.at(time_s)` -> the references of
`server.testrobot.sliding_mode`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from server.normative import normative_curves
from server.normative.fourier import FourierSeries

HIP_HARMONICS = 6
"""Harmonics of the smoothed hip height: six round its kinks at the change of support
leg off by at most 3 mm (of its 49 mm excursion at 1 m/s), with accelerations of 7 m/s^2."""
PHASE_SAMPLES = 1000


@dataclass(frozen=True, slots=True)
class TrajectorySample:
    """The references at one instant: phase, carriage q1 (m, down) and thigh q2 (rad)."""

    phase: float
    q1_m: float
    q1_rate_m_per_s: float
    q1_acceleration_m_per_s2: float
    q2_rad: float
    q2_rate_rad_per_s: float
    q2_acceleration_rad_per_s2: float


@dataclass(frozen=True, slots=True)
class TrajectoryArrays:
    """The same references on an array of instants (offline runs precompute them)."""

    phase: NDArray[np.float64]
    q1_m: NDArray[np.float64]
    q1_rate_m_per_s: NDArray[np.float64]
    q1_acceleration_m_per_s2: NDArray[np.float64]
    q2_rad: NDArray[np.float64]
    q2_rate_rad_per_s: NDArray[np.float64]
    q2_acceleration_rad_per_s2: NDArray[np.float64]


class TestRobotTrajectory:
    """Thigh angle and carriage position references at a gait speed, periodic in the stride.

    `standoff_m` is s_z (world origin to belt), `clearance_m` how far above the belt the
    stance foot stays (0 touches it); the operator's bias, added to q1_d, is the
    simulation's business, not the trajectory's.
    """

    __test__ = False  # not a pytest class, despite its name

    def __init__(
        self,
        speed_m_s: float,
        thigh_length_m: float,
        shank_length_m: float,
        standoff_m: float,
        clearance_m: float,
    ) -> None:
        curves = normative_curves(speed_m_s, PHASE_SAMPLES)
        self.speed_m_s = curves.speed_m_s
        self.stride_time_s = curves.stride_time_s
        self.toe_off_phase = curves.toe_off_phase
        phase = np.arange(PHASE_SAMPLES) / PHASE_SAMPLES
        # the normative curves are Fourier series of few harmonics: refitting with as many
        # as the grid allows reproduces them exactly and gives their time derivatives
        self._thigh = FourierSeries.fit(phase, curves.thigh_angle_rad, 12)
        thigh, knee = curves.thigh_angle_rad, curves.knee_angle_rad
        hip_over_foot_m = thigh_length_m * np.cos(thigh) + shank_length_m * np.cos(thigh - knee)
        half = PHASE_SAMPLES // 2
        hip_height_m = np.maximum(hip_over_foot_m, np.roll(hip_over_foot_m, -half))
        self._hip = FourierSeries.fit(phase, hip_height_m, HIP_HARMONICS)
        self.hip_height_max_m = float(self._hip.evaluate(phase).max())
        self.standoff_m = standoff_m
        self.clearance_m = clearance_m

    def arrays(self, time_s: NDArray[np.float64]) -> TrajectoryArrays:
        """The references at each time (s since a heel strike of the profile)."""
        rate = 1.0 / self.stride_time_s
        phase = np.mod(np.asarray(time_s, dtype=np.float64) * rate, 1.0)
        thigh = [self._thigh.evaluate(phase, d) for d in (0, 1, 2)]
        hip = [self._hip.evaluate(phase, d) for d in (0, 1, 2)]
        return TrajectoryArrays(
            phase=phase,
            q1_m=self.standoff_m - self.clearance_m - hip[0],
            q1_rate_m_per_s=-hip[1] * rate,
            q1_acceleration_m_per_s2=-hip[2] * rate**2,
            q2_rad=math.pi / 2.0 - thigh[0],
            q2_rate_rad_per_s=-thigh[1] * rate,
            q2_acceleration_rad_per_s2=-thigh[2] * rate**2,
        )

    def at(self, time_s: float) -> TrajectorySample:
        a = self.arrays(np.array([time_s]))
        return TrajectorySample(
            phase=float(a.phase[0]),
            q1_m=float(a.q1_m[0]),
            q1_rate_m_per_s=float(a.q1_rate_m_per_s[0]),
            q1_acceleration_m_per_s2=float(a.q1_acceleration_m_per_s2[0]),
            q2_rad=float(a.q2_rad[0]),
            q2_rate_rad_per_s=float(a.q2_rate_rad_per_s[0]),
            q2_acceleration_rad_per_s2=float(a.q2_acceleration_rad_per_s2[0]),
        )
