"""The linear SEA model of sec. 4 of Zeiss et al. 2020, reflected to the actuator output.

Eq. (11)-(13): states x = [M, phi'] (output torque or force, output-side motor velocity),
input i (motor current), disturbance phi_L' (load velocity). Gear ratios are folded in,
as the paper does "for better reading": for the ankle the output is torque in Nm and
positions are ankle radians; for the Bowden actuator the output is cable force in N and
positions are cable metres. Dataflow position: the controllers' design model.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from drivers.interfaces import AnkleProsthesisParams, BowdenActuatorParams


@dataclass(frozen=True, slots=True)
class SeaModel:
    """J phi'' = c i - d phi' - M, M' = k (phi' - phi_L'), in output coordinates."""

    name: str
    inertia: float
    """J / q^2: kg m^2 (ankle) or kg (cable)."""
    damping: float
    """d / q^2: Nm s/rad or N s/m."""
    current_gain: float
    """c / q: Nm/A or N/A."""
    stiffness: float
    """k: Nm/rad or N/m (for the cable: linearised at F_0, eq. (10))."""
    gear_ratio: float
    """q: output position per motor radian, to convert motor readings."""
    current_limit_A: float
    output_unit: str
    """"Nm" or "N", for reports."""

    @classmethod
    def reflected(
        cls,
        name: str,
        p: AnkleProsthesisParams | BowdenActuatorParams,
        gear_ratio: float,
        stiffness: float,
        output_unit: str,
    ) -> SeaModel:
        """The motor's parameters seen through the gear ratio q (J/q^2, d/q^2, c/q)."""
        return cls(
            name=name,
            inertia=p.motor_inertia_kg_m2 / gear_ratio**2,
            damping=p.motor_viscous_Nm_s_per_rad / gear_ratio**2,
            current_gain=p.torque_constant_Nm_per_A / gear_ratio,
            stiffness=stiffness,
            gear_ratio=gear_ratio,
            current_limit_A=p.current_limit_A,
            output_unit=output_unit,
        )

    @classmethod
    def ankle(cls, p: AnkleProsthesisParams) -> SeaModel:
        return cls.reflected(
            "ankle", p, p.gear_ratio_rad_per_rad, p.spring_stiffness_Nm_per_rad, "Nm"
        )

    @classmethod
    def bowden(cls, p: BowdenActuatorParams) -> SeaModel:
        """With the cable stiffness linearised at F_0, eq. (10)."""
        stiffness = p.linearised_stiffness_N_per_m(p.linearisation_force_N)
        return cls.reflected("bowden", p, p.gear_ratio_m_per_rad, stiffness, "N")

    def state_space(self) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """(A, b, c^T) of eq. (13), x = [M, phi']."""
        J, d, k, c = self.inertia, self.damping, self.stiffness, self.current_gain
        A = np.array([[0.0, k], [-1.0 / J, -d / J]])
        b = np.array([[0.0], [c / J]])
        cT = np.array([[1.0, 0.0]])
        return A, b, cT

    def position_state_space(
        self,
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """(A, b_i, b_L) of eq. (16), x = [phi, phi'], inputs i and phi_L."""
        J, d, k, c = self.inertia, self.damping, self.stiffness, self.current_gain
        A = np.array([[0.0, 1.0], [-k / J, -d / J]])
        b_i = np.array([[0.0], [c / J]])
        b_L = np.array([[0.0], [k / J]])
        return A, b_i, b_L
