"""The robot's references for a leg that ends in a foot: the hip rides over heel and toe.

server/testrobot/trajectory.py puts the hip over a point foot l_3 below the knee. With
an ankle and a foot the leg is longer at both ends of stance: the heel reaches below
that point at heel strike (the foot dorsiflexed against the forward shank), the toe at
push-off (the foot plantarflexed behind the backward shank). The hip over its stance
foot is then

    h(phase) = l_2 cos(theta_t) + l_a cos(theta_s) + max(z_heel, z_toe),
    theta_s = theta_t - theta_k,  psi = -(theta_s + alpha_H)

with the normative thigh, knee and ankle angles, l_a knee to ankle, and z_heel, z_toe how
far below the ankle the heel and toe points are with the foot at psi from the belt
(toe down positive). The hip rides on this leg from `LEADING_LEG_FROM_PHASE` (where the
passive knee's swing has ended on its stop) to the normative toe-off and on the other leg,
half a stride later, in between; refitted with `HIP_HARMONICS`. The thigh's reference is
trajectory.py's, unchanged.
Dataflow position: gait speed and foot geometry in -> `FootedTrajectory.arrays(time_s)`
-> the references of server.testrobot.sliding_mode.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from server.normative import normative_curves
from server.normative.fourier import FourierSeries
from server.testrobot.trajectory import (
    HIP_HARMONICS,
    PHASE_SAMPLES,
    TestRobotTrajectory,
    TrajectoryArrays,
)

LEADING_LEG_FROM_PHASE = 0.93
"""Where the hip starts to ride on the leading leg: the robot's passive knee reaches its
extension stop at 0.93 of the stride (measured, 85 ms before the profile's heel strike;
a person's knee at 0.97), and from there the straight leg is as long as it gets, so the
hip planting it brings the heel down as the swing ends. Riding on the other leg until
the profile's heel strike (phase 0) left the straight leg hanging for 85 ms while the
gyroscope's touchdown had fired (65 ms before the heel touched, against 32 ms on the
bypass rig), and eq. (24)'s loading-response reference then plantarflexed the free foot
(docs/testrobot.md, "The biarticular prosthesis on the robot")."""


@dataclass(frozen=True, slots=True)
class FootGeometry:
    """The leg below the knee, in the foot's frame (drivers/sim/testrobot/prosthesis.py)."""

    ankle_from_knee_m: float
    ankle_height_m: float
    heel_back_m: float
    toe_forward_m: float


class FootedTrajectory:
    """TestRobotTrajectory's thigh, and the hip's height over a foot of `foot`."""

    def __init__(
        self,
        speed_m_s: float,
        thigh_length_m: float,
        foot: FootGeometry,
        standoff_m: float,
        clearance_m: float,
        leading_leg_from_phase: float = LEADING_LEG_FROM_PHASE,
    ) -> None:
        sole_m = foot.ankle_from_knee_m + foot.ankle_height_m
        self._thigh = TestRobotTrajectory(
            speed_m_s, thigh_length_m, sole_m, standoff_m, clearance_m
        )
        self.stride_time_s = self._thigh.stride_time_s
        self.toe_off_phase = self._thigh.toe_off_phase
        curves = normative_curves(speed_m_s, PHASE_SAMPLES)
        if not curves.toe_off_phase < leading_leg_from_phase <= 1.0:
            raise ValueError(
                f"leading_leg_from_phase={leading_leg_from_phase!r} must be in swing, "
                f"within ({curves.toe_off_phase:.3f}, 1]"
            )
        phase = np.arange(PHASE_SAMPLES) / PHASE_SAMPLES
        shank = curves.thigh_angle_rad  # the knee straight in stance, on its stop
        psi = -(shank + curves.ankle_angle_rad)
        heel = -np.sin(psi) * foot.heel_back_m + np.cos(psi) * foot.ankle_height_m
        toe = np.sin(psi) * foot.toe_forward_m + np.cos(psi) * foot.ankle_height_m
        hip_over_foot_m = (
            thigh_length_m * np.cos(curves.thigh_angle_rad)
            + foot.ankle_from_knee_m * np.cos(shank)
            + np.maximum(heel, toe)
        )
        other_leg_m = np.roll(hip_over_foot_m, -(PHASE_SAMPLES // 2))
        on_this_leg = (phase < curves.toe_off_phase) | (phase >= leading_leg_from_phase)
        hip_height_m = np.where(on_this_leg, hip_over_foot_m, other_leg_m)
        self._hip = FourierSeries.fit(phase, hip_height_m, HIP_HARMONICS)
        self.standoff_m = standoff_m
        self.clearance_m = clearance_m

    def arrays(self, time_s: NDArray[np.float64]) -> TrajectoryArrays:
        """The references at each time (s since a heel strike of the profile)."""
        thigh = self._thigh.arrays(time_s)
        rate = 1.0 / self.stride_time_s
        hip = [self._hip.evaluate(thigh.phase, d) for d in (0, 1, 2)]
        return dataclasses.replace(
            thigh,
            q1_m=self.standoff_m - self.clearance_m - hip[0],
            q1_rate_m_per_s=-hip[1] * rate,
            q1_acceleration_m_per_s2=-hip[2] * rate**2,
        )
