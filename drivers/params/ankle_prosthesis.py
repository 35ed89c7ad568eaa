"""Nominal parameters of the powered ankle prosthesis (series-elastic actuator).

Eq. (1)-(2) of Zeiss et al. 2020: J_P phi_P'' = c_P i_P - d_P phi_P' - M_C,P - q_P M_P with
M_P = k_P (q_P phi_P - phi_L), where phi_L is the ankle's plantarflexion angle (minus our
dorsiflexion-positive alpha). These are the values a lab would get from CAD data, data
sheets and the step-response identification of sec. 3.1; the simulator perturbs them
(`--mismatch`) and the controller designs against them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

_PULLEY_RATIO = 2.44
"""Belt pulley between motor and ball screw (sec. 2.1)."""
_BALL_SCREW_LEAD_m = 1.0e-3
"""Ball-screw lead per revolution (sec. 2.1)."""
_LEVER_ARM_m = 0.020
"""Lever from the ball-screw nut to the ankle axis. Chosen so that the 200 W motor, at
its peak current, gives about 300 Nm at the ankle while the motor stays below ~18 000 rpm
at the 6 rad/s ankle velocity of fast walking."""


@dataclass(frozen=True, slots=True)
class AnkleProsthesisParams:
    """One typed parameter set per device; each value says where it comes from."""

    motor_inertia_kg_m2: float = 4.0e-6
    """Rotor of the maxon EC-4pole 30 (200 W), about 3.3e-6 kg m^2, plus pulleys and screw."""
    motor_viscous_Nm_s_per_rad: float = 1.0e-5
    """Viscous friction at the motor shaft, order of the bearings' and screw's losses."""
    motor_coulomb_Nm: float = 3.0e-3
    """Coulomb friction at the motor shaft (about 1 Nm at the ankle)."""
    torque_constant_Nm_per_A: float = 0.0335
    """EC-4pole 30 (200 W), high-voltage winding, from the data sheet class."""
    current_limit_A: float = 30.0
    """Peak current of the motor drive: 1.0 Nm at the motor, about 300 Nm at the ankle,
    enough for a 120 kg user at 1.6 m/s (peak about 200 Nm) with a margin for dynamics."""
    gear_ratio_rad_per_rad: float = _BALL_SCREW_LEAD_m / (
        2.0 * math.pi * _PULLEY_RATIO * _LEVER_ARM_m
    )
    """q_P: ankle angle per motor angle of the linearised lever kinematics (1/306.6)."""
    spring_stiffness_Nm_per_rad: float = 800.0
    """k_P: serial steel spring, reflected to the ankle; torque is estimated from its
    deflection, so it is taken from CAD data as in sec. 3.1."""
    ankle_min_rad: float = math.radians(-30.0)
    """Plantarflexion end stop (normative walking reaches -22 deg at 1.6 m/s)."""
    ankle_max_rad: float = math.radians(22.0)
    """Dorsiflexion end stop (normative walking reaches +15 deg)."""
    end_stop_stiffness_Nm_per_rad: float = 3000.0
    """Rubber bumpers at the end stops."""
    end_stop_damping_Nm_s_per_rad: float = 10.0
    motor_encoder_counts_per_rev: int = 4096
    """Quadrature encoder on the motor, 1024 lines."""
    ankle_encoder_counts_per_rev: int = 16384
    """14-bit absolute encoder on the ankle joint."""
    velocity_filter_cutoff_Hz: float = 300.0
    """The drive differentiates its encoder and low-passes the result."""
    current_noise_A: float = 0.02
    """Noise of the drive's current measurement."""
