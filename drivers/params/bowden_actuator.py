"""Nominal parameters of the off-board Bowden cable actuator (the artificial gastrocnemius).

Eq. (5)-(7) of Zeiss et al. 2020: J_B phi_B'' = c_B i_B - d_B phi_B' - M_C,B - q_B F_B with
F_B = a dx^2 + b dx for dx = q_B phi_B - x_L > 0, and F_B = 0 when the cable is slack.
"""

from __future__ import annotations

from dataclasses import dataclass

_GEAR_RATIO = 19.0
"""Planetary gear (sec. 2.2)."""
_DISC_RADIUS_m = 0.035
"""Disc coiling the 1.5 mm steel cable (sec. 2.2)."""


@dataclass(frozen=True, slots=True)
class BowdenActuatorParams:
    """One typed parameter set per device; each value says where it comes from."""

    motor_inertia_kg_m2: float = 1.8e-5
    """Rotor of the maxon EC-i 52 (180 W), about 1.7e-5 kg m^2, plus gear input stage.
    Reflected to the cable: about 5.3 kg."""
    motor_viscous_Nm_s_per_rad: float = 5.0e-5
    """Viscous losses of motor and planetary gear at the motor shaft (15 N s/m at the cable)."""
    motor_coulomb_Nm: float = 0.02
    """Gear friction at the motor shaft (about 11 N at the cable)."""
    torque_constant_Nm_per_A: float = 0.0885
    """EC-i 52 (180 W), from the data sheet class."""
    current_limit_A: float = 40.0
    """Peak current of the drive: 3.5 Nm at the motor, about 1900 N in the cable, so the
    cable alone (kappa = 1) can carry the ankle torque of a 120 kg user at 1.6 m/s."""
    gear_ratio_m_per_rad: float = _DISC_RADIUS_m / _GEAR_RATIO
    """q_B: cable travel per motor angle."""
    stiffness_quadratic_N_per_m2: float = 124_000.0
    """a of eq. (7), identified in sec. 3.2."""
    stiffness_linear_N_per_m: float = 5_400.0
    """b of eq. (7), identified in sec. 3.2."""
    ankle_lever_arm_m: float = 0.15
    """r_ankle, sec. 2.3."""
    knee_lever_arm_m: float = 0.06
    """r_knee, sec. 2.3."""
    motor_encoder_counts_per_rev: int = 4096
    velocity_filter_cutoff_Hz: float = 300.0
    force_noise_N: float = 1.5
    """Load cell noise at the heel end of the cable."""
    current_noise_A: float = 0.03
    linearisation_force_N: float = 100.0
    """F_0 of eq. (10): the working point of the linearised stiffness the controller uses."""

    def cable_force_N(self, deflection_m: float) -> float:
        """Eq. (7), zero when slack: a cable cannot push."""
        if deflection_m <= 0.0:
            return 0.0
        return (
            self.stiffness_quadratic_N_per_m2 * deflection_m + self.stiffness_linear_N_per_m
        ) * deflection_m

    def linearised_stiffness_N_per_m(self, force_N: float) -> float:
        """k_B(F_0) of eq. (10)."""
        b = self.stiffness_linear_N_per_m
        return float((b * b + 4.0 * self.stiffness_quadratic_N_per_m2 * max(force_N, 0.0)) ** 0.5)
