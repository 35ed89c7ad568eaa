"""The hip test robot's references for the live loop: the trajectory sampled once per speed.

`server.testrobot.trajectory` evaluates Fourier series on numpy arrays, which is right for
an offline run that precomputes every tick, but a live tick should not allocate arrays.
`RobotReferences` samples the trajectory (q1_d, q2_d and their first and second time
derivatives) once on a fine phase grid, off the loop, and the tick interpolates linearly
in plain floats: on 2048 samples a stride, within 1 um and 2 urad of the series.
Dataflow position: gait speed in (off the loop) -> `RobotReferences.at(phase)` -> the
references of the sliding-mode block, eq. (23).
"""

from __future__ import annotations

import numpy as np

from drivers.backends import TestRobotParams
from server.testrobot.simulate import AIR_CLEARANCE_m
from server.testrobot.trajectory import TestRobotTrajectory

SAMPLES = 2048
"""Phase samples a stride."""


class RobotReferences:
    """q1_d, q2_d (and rates and accelerations) at one gait speed, by phase; picklable.

    The clearance is the air's: with no bias the normative stance foot stays
    `AIR_CLEARANCE_m` above the belt, and landing is the bias's business.
    """

    __slots__ = ("_columns", "speed_m_s", "stride_time_s")

    def __init__(self, speed_m_s: float, params: TestRobotParams) -> None:
        trajectory = TestRobotTrajectory(
            speed_m_s,
            params.thigh_length_m,
            params.load_cell_x_m + params.shank_com_m,
            params.standoff_m,
            AIR_CLEARANCE_m,
        )
        self.speed_m_s = trajectory.speed_m_s
        self.stride_time_s = trajectory.stride_time_s
        time_s = np.arange(SAMPLES + 1, dtype=np.float64) / SAMPLES * self.stride_time_s
        a = trajectory.arrays(time_s)
        columns = (
            a.q1_m, a.q1_rate_m_per_s, a.q1_acceleration_m_per_s2,
            a.q2_rad, a.q2_rate_rad_per_s, a.q2_acceleration_rad_per_s2,
        )  # fmt: skip
        # the last sample is phase 1, the first again: interpolation never wraps
        self._columns = tuple([float(v) for v in column[:SAMPLES]] + [float(column[0])]
                              for column in columns)  # fmt: skip

    def at(self, phase: float) -> tuple[float, float, float, float, float, float]:
        """(q1_d, q1_d', q1_d'', q2_d, q2_d', q2_d'') at a phase in [0, 1)."""
        x = phase * SAMPLES
        i = int(x)
        if i >= SAMPLES:  # phase rounded up to 1.0
            i, x = SAMPLES - 1, float(SAMPLES)
        f = x - i
        c1, r1, a1, c2, r2, a2 = self._columns
        return (
            c1[i] + f * (c1[i + 1] - c1[i]),
            r1[i] + f * (r1[i + 1] - r1[i]),
            a1[i] + f * (a1[i + 1] - a1[i]),
            c2[i] + f * (c2[i + 1] - c2[i]),
            r2[i] + f * (r2[i + 1] - r2[i]),
            a2[i] + f * (a2[i + 1] - a2[i]),
        )
