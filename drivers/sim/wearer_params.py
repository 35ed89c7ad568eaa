"""Parameters of the simulated wearer: a person in the orthotic bypass on a treadmill."""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class WearerParams:
    """The person, the foot and the ground, as the simulator models them (docs/simulation.md)."""

    user_mass_kg: float = 85.0
    """The subject of the paper's walking experiment (1.90 m, 85 kg)."""
    gait_speed_m_s: float = 1.0
    """Treadmill belt speed; the paper's experiment walked at 1.0 m/s."""
    loading_factor: float = 0.9
    """Fraction of the normative ankle moment the wearer puts through the prosthesis.
    Below 1 the stance ankle angle stays below normative (Fig. 8 of the paper)."""
    stride_time_cv: float = 0.02
    """Stride-to-stride coefficient of variation of the stride time (healthy adults 1-3 %)."""
    foot_inertia_kg_m2: float = 0.010
    """Carbon foot, cosmetic and shoe about the ankle axis."""
    foot_mass_kg: float = 0.9
    foot_com_forward_m: float = 0.05
    """Foot centre of mass ahead of the ankle axis (gravity plantarflexes the swing foot)."""
    ankle_damping_Nm_s_per_rad: float = 1.0
    """Joint bearing, cosmetic and shoe."""
    ground_stiffness_Nm_per_rad: float = 1000.0
    """Rotational foot/ground compliance in stance: carbon foot roll-over and sole."""
    ground_damping_Nm_s_per_rad: float = 20.0
    thigh_length_m: float = 0.45
    shank_length_m: float = 0.45
    gravity_m_s2: float = 9.81

    def __post_init__(self) -> None:
        checks = {
            "user_mass_kg": 30.0 <= self.user_mass_kg <= 200.0,
            "gait_speed_m_s": 0.0 <= self.gait_speed_m_s <= 2.5,
            "loading_factor": 0.0 <= self.loading_factor <= 1.5,
            "stride_time_cv": 0.0 <= self.stride_time_cv <= 0.2,
        }
        for name, ok in checks.items():
            value = getattr(self, name)
            if not (math.isfinite(value) and ok):
                raise ValueError(f"wearer parameter {name}={value!r} is out of range")
