"""The hip test robot's walking references: lead-in, gait, landing and stop, per tick.

A block with one input (the tick's tared ground force, the operator's bias as applied)
and one output (q1_d, q2_d and their rates and accelerations, for eq. 23):

- start: a rest-to-rest move (moves.py) from where the robot stands to the start pose,
  the references at phase 0; then the gait, its cadence ramping up from standstill over
  `CADENCE_RAMP_s` (a time warp of the references: q_d' = q' c, q_d'' = q'' c^2 + q' c'),
  so the references leave the start pose at rest;
- the gait: RobotReferences (references.py) at the phase, plus the operator's bias and
  the landing's (server/testrobot/simulate.py's `LandingOperator`, adjusted once a
  stride from the load cell's peak), which lowers the carriage until the peak reaches
  `force_peak_N`;
- stop: the cadence ramps down to standstill within the gait (no overshoot past the
  gait's own poses) while the landing's bias is withdrawn at its rate, so the foot lifts
  off; then a move to the rest pose, the leg hanging with its foot `REST_CLEARANCE_m`
  above the belt, held for `SETTLE_AFTER_STOP_s`.
Dataflow position: inside `RobotLoop.tick`, between the checks and eq. (23).
"""

from __future__ import annotations

import math

from drivers.backends import TestRobotParams
from server.testrobot.moves import Quintic, move_duration_s
from server.testrobot.references import RobotReferences
from server.testrobot.simulate import LandingOperator

CADENCE_RAMP_s = 1.0
"""The gait's cadence ramps between standstill and the full stride rate in this time."""
REST_CLEARANCE_m = 0.05
"""The rest pose of stopping: the leg hanging straight, its foot this far above the belt."""
SETTLE_AFTER_STOP_s = 0.3
"""Stopping holds the rest pose this long before the servo goes off."""
MOVE_PEAK_m_per_s = 0.1
MOVE_PEAK_rad_per_s = 0.6

References = tuple[float, float, float, float, float, float]
"""(q1_d, q1_d', q1_d'', q2_d, q2_d', q2_d'')."""


def _smoothstep(x: float) -> tuple[float, float]:
    """x^2 (3 - 2x) and its derivative, x in [0, 1]."""
    return x * x * (3.0 - 2.0 * x), 6.0 * x * (1.0 - x)


class Walk:
    """The references of one run, from `start` to the rest pose after `stop`."""

    def __init__(
        self,
        robot: TestRobotParams,
        references: RobotReferences,
        start_q1_m: float,
        start_q2_rad: float,
        bias_m: float,
        force_peak_N: float,
        stop_move_s: float,
    ) -> None:
        """Leaves (start_q1_m, start_q2_rad), where the robot stands, for the start pose."""
        self.robot = robot
        self.references = references
        self.stop_move_s = stop_move_s
        q = references.at(0.0)
        start1, start2 = q[0] + bias_m, q[3]
        duration = max(
            move_duration_s(start1 - start_q1_m, MOVE_PEAK_m_per_s, 1.0),
            move_duration_s(start2 - start_q2_rad, MOVE_PEAK_rad_per_s, 1.0),
        )
        self._lead_in: tuple[Quintic, Quintic] | None = (
            Quintic(start_q1_m, 0.0, 0.0, start1, duration),
            Quintic(start_q2_rad, 0.0, 0.0, start2, duration),
        )
        self._rest: tuple[Quintic, Quintic] | None = None
        self.stopping = False
        self.at_rest = False
        """The stop has reached the rest pose and held it: the run is over."""
        self.phase = 0.0
        self.bias_m = bias_m
        """The operator's bias plus the landing's, as applied this tick."""
        self.landing: LandingOperator | None = None
        self.set_force_peak(force_peak_N)
        self.last: References = (start_q1_m, 0.0, 0.0, start_q2_rad, 0.0, 0.0)
        """This tick's references."""
        self._time_s = 0.0
        """Since the lead-in, the gait or the stop's current part began."""
        self._cadence = 0.0
        self._stop_cadence = 0.0
        self._operator_bias_m = bias_m
        self._stride_peak_N = 0.0

    def set_force_peak(self, force_peak_N: float) -> None:
        """The landing's target: above 0 it lands (or re-targets), 0 lifts back to the air."""
        landing = self.landing
        if landing is None:
            if force_peak_N > 0.0 and not self.stopping:
                self.landing = LandingOperator(force_peak_N, self.robot.belt_stiffness_N_per_m)
            return
        landing.target_N = force_peak_N
        if force_peak_N == 0.0:  # the landing's bias returns to zero at its rate
            landing.target_bias_m = 0.0

    def stop(self) -> None:
        """From here the cadence ramps down; the foot lifts; then the rest pose."""
        if self.stopping:
            return
        self.stopping = True
        self.set_force_peak(0.0)
        self._stop_cadence = self._cadence
        self._time_s = 0.0
        if self._lead_in is not None:  # not walking yet: straight to the rest pose
            self._lead_in = None
            self._rest_move()

    def step(self, dt_s: float, operator_bias_m: float, force_N: float) -> References:
        """This tick's references."""
        self._time_s += dt_s
        if self._rest is not None:
            out = self._rest_step()
        elif self._lead_in is not None:
            out = self._lead_in_step()
        elif self.stopping:
            x = min(self._time_s / CADENCE_RAMP_s, 1.0)
            s, ds = _smoothstep(x)
            c0 = self._stop_cadence
            out = self._gait(dt_s, c0 * (1.0 - s), -c0 * ds / CADENCE_RAMP_s, operator_bias_m,
                             force_N)  # fmt: skip
            landing = self.landing
            if x >= 1.0 and (landing is None or landing.bias_m == 0.0):
                self.last = out
                self._rest_move()
        else:
            x = min(self._time_s / CADENCE_RAMP_s, 1.0)
            s, ds = _smoothstep(x)
            self._cadence = s
            out = self._gait(dt_s, s, ds / CADENCE_RAMP_s, operator_bias_m, force_N)
        self.last = out
        return out

    def _lead_in_step(self) -> References:
        lead_in = self._lead_in
        assert lead_in is not None
        a, b = lead_in[0].at(self._time_s), lead_in[1].at(self._time_s)
        if self._time_s >= lead_in[0].duration_s:
            self._lead_in = None
            self._time_s = 0.0
        return a[0], a[1], a[2], b[0], b[1], b[2]

    def _gait(
        self, dt_s: float, cadence: float, cadence_rate: float, operator_bias_m: float,
        force_N: float,
    ) -> References:  # fmt: skip
        refs = self.references
        self.phase += cadence * dt_s / refs.stride_time_s
        landing = self.landing
        if self.phase >= 1.0:
            self.phase -= 1.0
            if landing is not None and landing.target_N > 0.0:
                landing.end_stride(self._stride_peak_N)
            self._stride_peak_N = 0.0
        self._stride_peak_N = max(self._stride_peak_N, force_N)
        bias_rate = (operator_bias_m - self._operator_bias_m) / dt_s
        self._operator_bias_m = bias_m = operator_bias_m
        if landing is not None:
            landing_m, landing_rate = landing.step(dt_s)
            bias_m += landing_m
            bias_rate += landing_rate
        self.bias_m = bias_m
        q = refs.at(self.phase)
        c2 = cadence * cadence
        return (
            q[0] + bias_m,
            q[1] * cadence + bias_rate,
            q[2] * c2 + q[1] * cadence_rate,
            q[3],
            q[4] * cadence,
            q[5] * c2 + q[4] * cadence_rate,
        )

    def _rest_move(self) -> None:
        """From the references as they are now to the rest pose: hanging, foot lifted."""
        p = self.robot
        rest1 = p.standoff_m - p.thigh_length_m - p.shank_com_m - p.load_cell_x_m - REST_CLEARANCE_m
        rest2 = math.pi / 2.0
        now = self.last
        duration = max(
            self.stop_move_s,
            move_duration_s(rest1 - now[0], MOVE_PEAK_m_per_s, 0.5),
            move_duration_s(rest2 - now[3], MOVE_PEAK_rad_per_s, 0.5),
        )
        self._rest = (Quintic(now[0], now[1], now[2], rest1, duration),
                      Quintic(now[3], now[4], now[5], rest2, duration))  # fmt: skip
        self._time_s = 0.0

    def _rest_step(self) -> References:
        rest = self._rest
        assert rest is not None
        a, b = rest[0].at(self._time_s), rest[1].at(self._time_s)
        if self._time_s >= rest[0].duration_s + SETTLE_AFTER_STOP_s:
            self.at_rest = True
        return a[0], a[1], a[2], b[0], b[1], b[2]
