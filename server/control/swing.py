"""Swing guide for the prosthesis: the ankle follows the normative angle with a slack cable.

An extension of the paper (docs/control.md). In swing the foot is a light load
(about 0.01 kg m^2) on the series spring: eq. (24)'s spring k_A (alpha - alpha_H) on it
is a 30 Hz oscillator, which an 8 Hz torque loop cannot render, so the torque loop and
the reference feed each other an oscillation of +/- 15-25 Nm. What eq. (24) asks for in
swing is the normative angle at about zero torque (the paper's Fig. 8). The guide gets it
directly: it places the motor where the unloaded spring puts the foot at alpha_H,
phi_m = -alpha_H in the ankle's output coordinates (plantarflexion positive), with a
critically damped position loop on the reflected motor inertia.

The motor angle is not read from the motor encoder's absolute count but from the ankle
encoder and the spring, phi_m = phi_L + M_P / k_P, the same two sensors the torque loop
uses, so the guide needs no homing. Entry is bumpless: the position error present at
entry decays with `entry_time_constant_s`. Allocation-light: plain floats.
Dataflow position: `step controllers`, in place of the prosthesis torque controller.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from server.control.sea_controller import saturate_current
from server.control.sea_model import SeaModel


@dataclass(frozen=True, slots=True)
class SwingGuideGains:
    """PD on the motor position (output coordinates), from pole placement."""

    position_A_per_rad: float
    velocity_A_s_per_rad: float
    inertia_A_s2_per_rad: float
    """J / c: the current that accelerates the rotor along the target's acceleration."""
    damping_A_s_per_rad: float
    current_limit_A: float

    @classmethod
    def for_model(
        cls, model: SeaModel, bandwidth_Hz: float = 10.0, damping_ratio: float = 1.0
    ) -> SwingGuideGains:
        """Poles of J s^2 + (d + c K_d) s + c K_p at the natural frequency bandwidth_Hz."""
        if not (math.isfinite(bandwidth_Hz) and bandwidth_Hz > 0.0):
            raise ValueError(f"bandwidth_Hz={bandwidth_Hz!r} must be positive")
        omega = 2.0 * math.pi * bandwidth_Hz
        c = model.current_gain
        return cls(
            position_A_per_rad=model.inertia * omega * omega / c,
            velocity_A_s_per_rad=max(
                2.0 * damping_ratio * omega * model.inertia - model.damping, 0.0
            )
            / c,
            inertia_A_s2_per_rad=model.inertia / c,
            damping_A_s_per_rad=model.damping / c,
            current_limit_A=model.current_limit_A,
        )


class SwingGuide:
    """Motor position control that keeps the series spring unloaded at alpha_H."""

    __slots__ = (
        "_decay",
        "_gains",
        "_inverse_stiffness",
        "_period_s",
        "_previous_target_rad",
        "_previous_target_velocity_rad_s",
        "active",
        "current_A",
        "entry_offset_rad",
    )

    def __init__(
        self,
        model: SeaModel,
        gains: SwingGuideGains,
        period_s: float,
        entry_time_constant_s: float = 0.03,
    ) -> None:
        self._gains = gains
        self._inverse_stiffness = 1.0 / model.stiffness
        self._period_s = period_s
        self._decay = math.exp(-period_s / entry_time_constant_s)
        self._previous_target_rad = 0.0
        self._previous_target_velocity_rad_s = 0.0
        self.entry_offset_rad = 0.0
        self.active = False
        self.current_A = 0.0

    def enter(self, normative_angle_rad: float, ankle_angle_rad: float, torque_Nm: float) -> None:
        """Start guiding from the present state; the present position error fades out."""
        target = -normative_angle_rad
        self.entry_offset_rad = target - self._motor_position_rad(ankle_angle_rad, torque_Nm)
        self._previous_target_rad = target
        self._previous_target_velocity_rad_s = 0.0
        self.active = True

    def leave(self) -> None:
        self.active = False
        self.current_A = 0.0

    def step(
        self,
        normative_angle_rad: float,
        ankle_angle_rad: float,
        torque_Nm: float,
        motor_velocity_rad_s: float,
    ) -> float:
        """One tick: the saturated motor current in A that moves the rotor to -alpha_H."""
        g = self._gains
        target = -normative_angle_rad
        target_velocity = (target - self._previous_target_rad) / self._period_s
        target_acceleration = (
            target_velocity - self._previous_target_velocity_rad_s
        ) / self._period_s
        self._previous_target_rad = target
        self._previous_target_velocity_rad_s = target_velocity
        self.entry_offset_rad *= self._decay
        error = (
            target - self.entry_offset_rad - self._motor_position_rad(ankle_angle_rad, torque_Nm)
        )
        current = (
            g.position_A_per_rad * error
            + g.velocity_A_s_per_rad * (target_velocity - motor_velocity_rad_s)
            + g.damping_A_s_per_rad * target_velocity
            + g.inertia_A_s2_per_rad * target_acceleration
        )
        self.current_A = saturate_current(current, g.current_limit_A)
        return self.current_A

    def _motor_position_rad(self, ankle_angle_rad: float, torque_Nm: float) -> float:
        """phi_m = phi_L + M_P / k_P, with phi_L = -alpha."""
        return -ankle_angle_rad + torque_Nm * self._inverse_stiffness
