"""The bus contract: one declaration per message.

Each struct here is the payload of one message kind; the same declaration gives the JSON
on the bus, the JSON schema in recordings and the console's decoder. Every field carries
its SI unit in its name. Conventions (docs/conventions.md): ankle dorsiflexion positive,
plantarflexion torque positive, knee flexion positive, gait phase 0 at touchdown.
"""

from __future__ import annotations

import msgspec


class TelemetrySample(msgspec.Struct, frozen=True, kw_only=True):
    """One control tick: what the controllers saw, wanted and commanded."""

    seq: int
    """Consecutive tick number."""
    t_s: float
    """Tick time since the loop started."""
    gait_phase: float
    """t_g of eq. (23), 0 at the detected touchdown, held at 1."""
    touchdown: bool
    """A touchdown was detected at this tick."""
    stride_time_s: float
    """T_prev of eq. (23)."""
    ankle_angle_rad: float
    """alpha, measured."""
    ankle_angle_ref_rad: float
    """alpha_H(t_g), the normative angle."""
    normative_torque_Nm: float
    """M_H(t_g) for this user's mass."""
    ankle_torque_ref_Nm: float
    """M_ref of eq. (24)."""
    ankle_torque_Nm: float
    """M_ankle of eq. (27), from the measured M_P and F_B."""
    prosthesis_torque_des_Nm: float
    """M_P,des of eq. (25)."""
    prosthesis_torque_Nm: float
    """M_P estimated from the series spring's deflection."""
    bowden_force_des_N: float
    """F_B,des of eq. (26)."""
    bowden_force_N: float
    """F_B from the load cell."""
    knee_torque_Nm: float
    """M_knee of eq. (28), knee flexion."""
    knee_angle_rad: float
    shank_angular_velocity_rad_s: float
    prosthesis_current_A: float
    bowden_current_A: float
    kappa: float
