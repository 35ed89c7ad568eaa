"""SEA torque (or force) controller of sec. 4 of Zeiss et al. 2020, for both actuators.

Per tick, in output coordinates (Nm and ankle radians, or N and cable metres):
1. model-based feedforward, eq. (14)-(16): a discrete model of the actuator under the
   LQR state feedback k_FF with prefilter f; its input current is saturated at
   i_FF,sat (eq. 15) and it outputs M_FF, x_FF = [M_FF, phi'_FF] and i_FF. The measured
   load angle phi_L is fed to the model when `uses_load_angle` (the ankle: phi_L is the
   ankle's plantarflexion angle; the Bowden cable's load position is not measured);
2. PI control with state feedback, eq. (17)-(21), on the error between the plant and
   the feedforward model's states: i_R = k_e^T [M - M_FF, phi' - phi'_FF, x_I];
3. total current i_c = i_FF + i_R saturated at the current limit; the anti-windup of
   eq. (22) feeds (i - i_c) / (T_aw K_i) into the integrator.

Load-motion compensation (`compensates_load_motion`, an extension of the paper, see
docs/control.md): when the load moves fast (push-off, a swinging knee pulling the
cable), the velocity feedback of eq. (14) and (19) on the absolute motor velocity brakes
the motor that has to follow the load, and the torque collapses. With the load's measured
velocity v_L and acceleration a_L, the velocity terms act on the spring's deflection
rate (phi' - v_L) and the feedforward adds the current (d v_L + J a_L) / c that moves
the rotor along with the load. With the load at rest it is exactly the paper's law.
Allocation-light: plain floats, no objects made per tick. Dataflow position: `step
controllers`.
"""

from __future__ import annotations

import math

from server.control.design import SeaDesign

_STATE_BOUND = 1e12
"""No physical integrator or model state comes near this; past it the input was garbage."""


def saturate_current(current_A: float, limit_A: float) -> float:
    """Clamp to +/- limit; NaN becomes 0 A (a comparison with NaN is always False)."""
    if current_A > limit_A:
        return limit_A
    if current_A < -limit_A:
        return -limit_A
    if math.isnan(current_A):
        return 0.0
    return current_A


class SeaTorqueController:
    """Feedforward plus PI state feedback for one series-elastic actuator."""

    __slots__ = (
        "_aw",
        "_c",
        "_compensation",
        "_k",
        "_load_gain",
        "current_A",
        "current_command_A",
        "current_feedback_A",
        "current_feedforward_A",
        "design",
        "feedforward_velocity",
        "integrator",
        "model_output",
        "model_position",
        "uses_load_angle",
    )

    def __init__(
        self, design: SeaDesign, uses_load_angle: bool, compensates_load_motion: bool
    ) -> None:
        if compensates_load_motion and not uses_load_angle:
            raise ValueError("load-motion compensation needs the measured load position")
        self.design = design
        self.uses_load_angle = uses_load_angle
        (p00, p01), (p10, p11) = design.feedforward_transition
        gi0, gi1 = design.feedforward_input_current
        gl0, gl1 = design.feedforward_input_load
        kf0, kf1 = design.feedforward_gain
        ke0, ke1, ke2 = design.feedback_gain
        self._c = (
            p00, p01, p10, p11, gi0, gi1, gl0, gl1, kf0, kf1,
            design.prefilter, design.feedforward_current_limit_A,
            ke0, ke1, ke2, design.current_limit_A, design.period_s,
        )  # fmt: skip
        self._k = design.model.stiffness
        self._aw = 1.0 / (design.antiwindup_time_constant_s * ke2)
        self._load_gain = 1.0 if uses_load_angle else 0.0
        m = design.model
        self._compensation = (
            (1.0, m.damping / m.current_gain, m.inertia / m.current_gain)
            if compensates_load_motion
            else (0.0, 0.0, 0.0)
        )
        self.model_position = 0.0
        self.feedforward_velocity = 0.0
        self.model_output = 0.0
        self.integrator = 0.0
        self.current_feedforward_A = 0.0
        self.current_feedback_A = 0.0
        self.current_command_A = 0.0
        self.current_A = 0.0

    def reset(self, measured_output: float, measured_velocity: float, load_position: float) -> None:
        """Start bumplessly from the plant's present state with an empty integrator."""
        load = self._load_gain * load_position
        self.model_position = load + measured_output / self._k
        self.feedforward_velocity = measured_velocity
        self.model_output = measured_output
        self.integrator = 0.0
        self.current_feedforward_A = 0.0
        self.current_feedback_A = 0.0
        self.current_command_A = 0.0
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
        """One tick: returns the saturated motor current in A.

        Outputs, velocities and loads in output coordinates (see the module docstring);
        the load's velocity and acceleration matter only with load-motion compensation.
        """
        (
            p00, p01, p10, p11, gi0, gi1, gl0, gl1, kf0, kf1,
            f, i_ff_sat, ke0, ke1, ke2, i_max, T,
        ) = self._c  # fmt: skip
        load = self._load_gain * load_position
        phi = self.model_position
        w = self.feedforward_velocity
        m_ff = self._k * (phi - load)
        on, d_per_c, j_per_c = self._compensation
        v_load = on * load_velocity
        # eq. (14)-(15): feedforward current, saturated at i_FF,sat
        i_ff = f * desired_output + kf0 * m_ff + kf1 * (w - v_load)
        i_ff += d_per_c * v_load + j_per_c * load_acceleration
        if i_ff > i_ff_sat:
            i_ff = i_ff_sat
        elif i_ff < -i_ff_sat:
            i_ff = -i_ff_sat
        # eq. (19) on the error to the feedforward model's states
        error = m_ff - measured_output
        i_r = -ke0 * error + ke1 * (measured_velocity - w) + ke2 * self.integrator
        i_c = i_ff + i_r + bias_current_A
        i = saturate_current(i_c, i_max)
        # eq. (17) with the anti-windup of eq. (22)
        self.integrator += T * (error + (i - i_c) * self._aw)
        if not -_STATE_BOUND < self.integrator < _STATE_BOUND:
            self.integrator = 0.0  # non-finite input: restart the integrator, never hold NaN
        # eq. (16): advance the feedforward model with the current it commanded
        phi_next = p00 * phi + p01 * w + gi0 * i_ff + gl0 * load
        w_next = p10 * phi + p11 * w + gi1 * i_ff + gl1 * load
        if not (-_STATE_BOUND < phi_next < _STATE_BOUND and -_STATE_BOUND < w_next < _STATE_BOUND):
            phi_next, w_next = load, 0.0  # restart the model at rest on the load
        self.model_position = phi_next
        self.feedforward_velocity = w_next
        self.model_output = m_ff
        self.current_feedforward_A = i_ff
        self.current_feedback_A = i_r
        self.current_command_A = i_c
        self.current_A = i
        return i
