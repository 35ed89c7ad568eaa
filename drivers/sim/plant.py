"""Physics of the rig: both actuators, the prosthesis foot and the Bowden cable path.

States: ankle motor angle and velocity, Bowden motor angle and velocity, ankle angle and
velocity. Inputs: the two motor currents (after the drives' limits) and the wearer's
kinematics and load. Integrated with semi-implicit Euler in substeps of the 1 ms tick.

- Ankle SEA, eq. (1)-(2) of Zeiss et al. 2020: M_P = k_P (q_P phi_P + alpha); alpha is
  dorsiflexion positive, so the paper's plantarflexion load angle is phi_L = -alpha.
- Bowden actuator, eq. (5)-(7): cable deflection dx = q_B phi_B - x_L with the load
  position x_L = r_knee theta_knee - r_ankle alpha (dorsiflexion lengthens the cable path,
  knee flexion shortens it); F_B = a dx^2 + b dx, zero when slack.
- Foot: in swing it moves under the ankle torque, gravity and the shank's rotation; in
  stance a foot/ground compliance ties it to the wearer's kinematic ankle angle while the
  wearer's loading moment dorsiflexes it (docs/simulation.md).
Dataflow position: the world behind the simulated devices.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from drivers.params.ankle_prosthesis import AnkleProsthesisParams
from drivers.params.bowden_actuator import BowdenActuatorParams
from drivers.sim.wearer_params import WearerParams

_COULOMB_SMOOTHING_rad_s = 2.0
"""Velocity over which Coulomb friction changes sign (tanh), to keep the ODE smooth."""


@dataclass(frozen=True, slots=True)
class PlantParams:
    """The true physical parameters (the nominal ones, perturbed by any mismatch)."""

    ankle: AnkleProsthesisParams
    bowden: BowdenActuatorParams
    wearer: WearerParams


class BiarticularPlant:
    """The mechanical state of the rig and its integration."""

    __slots__ = (
        "_c",
        "alpha_rad",
        "alpha_velocity_rad_s",
        "ankle_motor_angle_rad",
        "ankle_motor_velocity_rad_s",
        "bowden_force_N",
        "bowden_motor_angle_rad",
        "bowden_motor_velocity_rad_s",
        "cable_attached",
        "params",
        "prosthesis_torque_Nm",
        "substeps",
    )

    def __init__(self, params: PlantParams, substeps: int = 4) -> None:
        if substeps < 1:
            raise ValueError(f"substeps={substeps} must be >= 1")
        self.params = params
        self.substeps = substeps
        a, b, w = params.ankle, params.bowden, params.wearer
        # Flat constants for the inner loop (attribute lookups dominate otherwise).
        self._c = (
            a.motor_inertia_kg_m2,
            a.motor_viscous_Nm_s_per_rad,
            a.motor_coulomb_Nm,
            a.torque_constant_Nm_per_A,
            a.gear_ratio_rad_per_rad,
            a.spring_stiffness_Nm_per_rad,
            b.motor_inertia_kg_m2,
            b.motor_viscous_Nm_s_per_rad,
            b.motor_coulomb_Nm,
            b.torque_constant_Nm_per_A,
            b.gear_ratio_m_per_rad,
            b.stiffness_quadratic_N_per_m2,
            b.stiffness_linear_N_per_m,
            b.ankle_lever_arm_m,
            b.knee_lever_arm_m,
            w.foot_inertia_kg_m2,
            w.ankle_damping_Nm_s_per_rad,
            w.ground_stiffness_Nm_per_rad,
            w.ground_damping_Nm_s_per_rad,
            w.foot_mass_kg * w.gravity_m_s2 * w.foot_com_forward_m,
            a.ankle_min_rad,
            a.ankle_max_rad,
            a.end_stop_stiffness_Nm_per_rad,
            a.end_stop_damping_Nm_s_per_rad,
        )
        self.ankle_motor_angle_rad = 0.0
        self.ankle_motor_velocity_rad_s = 0.0
        self.bowden_motor_angle_rad = 0.0
        self.bowden_motor_velocity_rad_s = 0.0
        self.alpha_rad = 0.0
        self.alpha_velocity_rad_s = 0.0
        self.prosthesis_torque_Nm = 0.0
        self.bowden_force_N = 0.0
        self.cable_attached = True
        """False: the cable is detached at the heel and carries no force (F_B = 0)."""

    def settle(self, alpha_rad: float, knee_angle_rad: float, cable_slack_m: float) -> None:
        """Place the rig at rest: zero spring torque, the cable `cable_slack_m` slack."""
        a, b = self.params.ankle, self.params.bowden
        self.alpha_rad = alpha_rad
        self.alpha_velocity_rad_s = 0.0
        self.ankle_motor_angle_rad = -alpha_rad / a.gear_ratio_rad_per_rad
        self.ankle_motor_velocity_rad_s = 0.0
        load_position_m = b.knee_lever_arm_m * knee_angle_rad - b.ankle_lever_arm_m * alpha_rad
        self.bowden_motor_angle_rad = (load_position_m - cable_slack_m) / b.gear_ratio_m_per_rad
        self.bowden_motor_velocity_rad_s = 0.0
        self.prosthesis_torque_Nm = 0.0
        self.bowden_force_N = 0.0

    def step(
        self,
        dt_s: float,
        ankle_current_A: float,
        bowden_current_A: float,
        stance: bool,
        knee_angle_rad: float,
        knee_velocity_rad_s: float,
        shank_angle_rad: float,
        shank_acceleration_rad_s2: float,
        ankle_angle_kin_rad: float,
        ankle_velocity_kin_rad_s: float,
        load_moment_Nm: float,
    ) -> None:
        """Advance dt_s with the currents held and the wearer's kinematics ramped linearly."""
        (
            JP, dP, McP, cP, qP, kP,
            JB, dB, McB, cB, qB, aB, bB, rA, rK,
            Jf, cj, kg, cg, Mg, amin, amax, kstop, cstop,
        ) = self._c  # fmt: skip
        n = self.substeps
        h = dt_s / n
        phiP = self.ankle_motor_angle_rad
        wP = self.ankle_motor_velocity_rad_s
        phiB = self.bowden_motor_angle_rad
        wB = self.bowden_motor_velocity_rad_s
        al = self.alpha_rad
        wa = self.alpha_velocity_rad_s
        drive_P = cP * ankle_current_A
        drive_B = cB * bowden_current_A
        tanh = math.tanh
        cos = math.cos
        eps = _COULOMB_SMOOTHING_rad_s
        attached = self.cable_attached
        for k in range(n):
            t = (k + 0.5) * h
            knee = knee_angle_rad + knee_velocity_rad_s * t
            M_P = kP * (qP * phiP + al)
            dx = qB * phiB - (rK * knee - rA * al)
            F = (aB * dx + bB) * dx if dx > 0.0 and attached else 0.0
            accP = (drive_P - dP * wP - McP * tanh(wP / eps) - qP * M_P) / JP
            accB = (drive_B - dB * wB - McB * tanh(wB / eps) - qB * F) / JB
            if stance:
                kin = ankle_angle_kin_rad + ankle_velocity_kin_rad_s * t
                M_ext = load_moment_Nm + kg * (kin - al) + cg * (ankle_velocity_kin_rad_s - wa)
            else:
                M_ext = -Jf * shank_acceleration_rad_s2 - Mg * cos(shank_angle_rad + al)
            if al > amax:
                M_ext -= kstop * (al - amax) + cstop * wa
            elif al < amin:
                M_ext -= kstop * (al - amin) + cstop * wa
            acc_a = (M_ext - M_P - rA * F - cj * wa) / Jf
            wP += accP * h
            phiP += wP * h
            wB += accB * h
            phiB += wB * h
            wa += acc_a * h
            al += wa * h
        self.ankle_motor_angle_rad = phiP
        self.ankle_motor_velocity_rad_s = wP
        self.bowden_motor_angle_rad = phiB
        self.bowden_motor_velocity_rad_s = wB
        self.alpha_rad = al
        self.alpha_velocity_rad_s = wa
        # Outputs at the end of the step, for sensors and for the harness's truth.
        knee_end = knee_angle_rad + knee_velocity_rad_s * dt_s
        self.prosthesis_torque_Nm = kP * (qP * phiP + al)
        dx = qB * phiB - (rK * knee_end - rA * al)
        self.bowden_force_N = (aB * dx + bB) * dx if dx > 0.0 and attached else 0.0
