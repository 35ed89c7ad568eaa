"""Baseline PID torque controller, for comparison with the paper's feedforward + PI-SF.

i = M_des / c + K_P e + K_I int(e) + K_D de/dt (filtered), saturated at the current limit
with a conditional-integration anti-windup. The static feedforward M_des / c is the DC
inverse of the actuator (the K_p of eq. (20)); the PID gains scale with it so one rule
serves both actuators. Same `step` signature as `SeaTorqueController`.
Dataflow position: `step controllers`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from server.control.sea_controller import saturate_current
from server.control.sea_model import SeaModel


@dataclass(frozen=True, slots=True)
class PidGains:
    proportional_A_per_unit: float
    integral_A_per_unit_s: float
    derivative_A_s_per_unit: float
    derivative_filter_Hz: float
    feedforward_A_per_unit: float
    current_limit_A: float
    period_s: float

    @classmethod
    def for_model(cls, model: SeaModel, period_s: float) -> PidGains:
        """Loop gain 3 at DC, integral corner 2 Hz, a little derivative for damping."""
        static = 1.0 / model.current_gain
        kp = 3.0 * static
        return cls(
            proportional_A_per_unit=kp,
            integral_A_per_unit_s=kp * 2.0 * math.pi * 2.0,
            derivative_A_s_per_unit=kp * 0.004,
            derivative_filter_Hz=40.0,
            feedforward_A_per_unit=static,
            current_limit_A=model.current_limit_A,
            period_s=period_s,
        )


class PidTorqueController:
    """PID on the torque (or force) error with static feedforward."""

    __slots__ = ("_alpha", "_last_error", "current_A", "derivative", "gains", "integrator")

    def __init__(self, gains: PidGains) -> None:
        self.gains = gains
        self._alpha = 1.0 - math.exp(-2.0 * math.pi * gains.derivative_filter_Hz * gains.period_s)
        self.integrator = 0.0
        self.derivative = 0.0
        self._last_error = 0.0
        self.current_A = 0.0

    def reset(self, measured_output: float, measured_velocity: float, load_position: float) -> None:
        self.integrator = 0.0
        self.derivative = 0.0
        self._last_error = 0.0
        self.current_A = 0.0

    def step(
        self,
        desired_output: float,
        measured_output: float,
        measured_velocity: float,
        load_position: float,
        load_velocity: float,
        load_acceleration: float,
        bias_current_A: float = 0.0,
    ) -> float:
        g = self.gains
        error = desired_output - measured_output
        raw_derivative = (error - self._last_error) / g.period_s
        self._last_error = error
        self.derivative += self._alpha * (raw_derivative - self.derivative)
        i_c = (
            g.feedforward_A_per_unit * desired_output
            + g.proportional_A_per_unit * error
            + g.integral_A_per_unit_s * self.integrator
            + g.derivative_A_s_per_unit * self.derivative
            + bias_current_A
        )
        limit = g.current_limit_A
        i = saturate_current(i_c, limit)
        if i == i_c or (error > 0.0) != (i_c > 0.0):
            self.integrator += error * g.period_s
        if not -1e12 < self.integrator < 1e12 or math.isnan(self.derivative):
            self.integrator = self.derivative = self._last_error = 0.0
        self.current_A = i
        return i
