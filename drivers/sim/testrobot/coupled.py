"""The hip test robot walking the biarticular prosthesis: one coupled plant.

Joints: the robot's q1 (carriage), q2 (thigh), q3 (passive knee) of Richter et al. 2014
(drivers/sim/testrobot/model.py, whose frames and terms this follows: z0 down, D(1,2)
with m_3, the dissipative damper of eq. 10, b_r), and the prosthesis's ankle alpha
(dorsiflexion positive) with its two motors (drivers/sim/plant.py, Zeiss et al. 2020).

- The foot's mass is lumped at the ankle into link 3, so the foot's kinetic energy is
  1/2 J_f psi'^2 of its absolute angle psi = q2 + q3 - pi/2 - alpha alone. Lagrange's
  equations then split exactly: the foot, J_f psi'' = T - Q_alpha, with T the belt's and
  gravity's moment on the foot about the ankle and Q_alpha the joint's torques on alpha
  (-M_P of eq. 2, -r_ankle F_B of eq. 6, bearing damping, end stops); and the robot,
  M(q) q'' + C q' + B + b_r q2' + F_f + g = K u + J_A^T F + e_3 (r_knee F_B + M_stop)
  + (e_2 + e_3) Q_alpha, eq. (13) with the belt's force F at the ankle (J_A the ankle's
  Jacobian), the cable's knee torque, the knee's stop, and the ankle torques' reaction on
  the shank, whose angle is q2 + q3. The cable runs from the thigh: its force is internal
  to the leg and acts through the path x_L = r_knee q3 - r_ankle alpha alone.
- The belt (sec. 3.4, and sec. 3.6's call for a foot) touches the foot at a heel and a toe
  point: k_b and a damping vertically at each, and horizontally a tie to the belt (the
  sole's shear) that slips beyond mu times the normal force. This replaces the stance
  constraint of eq. (17)-(18): the knee is a dynamic joint in stance too, so the cable's
  knee torque moves it. The knee's extension stop is a stiff one-sided spring.
- The motors, the SEA spring, the cable's stiffness (eq. 1-7) and the ankle's integration
  are drivers/sim/plant.py's `BiarticularPlant`, stepped once per substep with the belt's
  moment on the foot as its load moment (its own ground model switched off).

Semi-implicit Euler in fixed substeps (four per 1 ms, as the bypass rig's plant); the
voltages and currents are held over the step. Plain floats throughout.
Dataflow position: voltages u1, u2 and motor currents in -> `RobotWithProsthesis.step` ->
joint, motor and contact state out (read by drivers/sim/testrobot/prosthesis_rig.py).
"""

from __future__ import annotations

import math

from drivers.sim.plant import BiarticularPlant, PlantParams
from drivers.sim.testrobot.model import STANCE, SWING, RobotState
from drivers.sim.testrobot.params import TestRobotParams
from drivers.sim.testrobot.prosthesis import (
    ProsthesisOnRobotParams,
    foot_plant_wearer,
    robot_with_prosthesis,
)

_HALF_PI = 0.5 * math.pi


class RobotWithProsthesis:
    """The coupled robot, prosthesis and belt; state in SI floats, read by attribute."""

    __slots__ = (
        "_c",
        "actuators",
        "heel_anchor_m",
        "heel_contact",
        "heel_force_N",
        "horizontal_force_N",
        "max_substep_s",
        "prosthesis",
        "q1_m",
        "q1_rate_m_per_s",
        "q2_rad",
        "q2_rate_rad_per_s",
        "q3_rad",
        "q3_rate_rad_per_s",
        "q_acceleration",
        "robot",
        "toe_anchor_m",
        "toe_contact",
        "toe_force_N",
    )

    def __init__(
        self,
        robot: TestRobotParams,
        prosthesis: ProsthesisOnRobotParams,
        max_substep_s: float = 2.5e-4,
    ) -> None:
        self.robot = robot_with_prosthesis(robot, prosthesis)
        self.prosthesis = prosthesis
        self.max_substep_s = max_substep_s
        p, r = prosthesis, self.robot
        self.actuators = BiarticularPlant(
            PlantParams(p.ankle, p.bowden, foot_plant_wearer(p)), substeps=1
        )
        m1, m2, m3 = r.vertical_mass_kg, r.thigh_mass_kg, r.shank_mass_kg
        l2, c2, c3 = r.thigh_length_m, r.thigh_com_offset_m, r.shank_com_m
        h = m3 * l2 * c3
        a, b = p.ankle, p.bowden
        self._c = (
            m1 + m2 + m3 + r.ballscrew_reflected_mass_kg,  # M(1,1)
            m2 * (c2 + l2) + m3 * l2,  # a: links 2 and 3 about the hip
            m3 * c3,  # b
            h,
            r.thigh_inertia_kg_m2
            + r.shank_inertia_kg_m2
            + m2 * (c2 + l2) ** 2
            + m3 * (l2**2 + c3**2)
            + r.rotary_reflected_inertia_kg_m2,  # M(2,2) at q3 = 0 less 2h
            r.shank_inertia_kg_m2 + m3 * c3**2,  # M(2,3) less h cos q3, and M(3,3)
            r.gravity_m_per_s2,
            m1 + m2 + m3,  # the weight's mass
            r.vertical_gain_N_per_V,
            r.vertical_voltage_limit_V,
            r.rotary_gain_Nm_per_V,
            r.rotary_voltage_limit_V,
            r.guide_friction_N,
            r.rotary_viscous_Nm_s_per_rad,
            r.damper_offset_m * r.damper_swing_radius_m,
            r.damper_offset_m**2 + r.damper_swing_radius_m**2,
            r.damper_flexion_N_s_per_m,
            r.damper_extension_N_s_per_m,
            l2,
            p.ankle_from_knee_m,
            1.0 / (1.0 / r.belt_stiffness_N_per_m + 1.0 / p.heel_stiffness_N_per_m),
            r.standoff_m,
            r.treadmill_speed_m_per_s,
            p.heel_damping_N_s_per_m,
            r.belt_stiffness_N_per_m,
            p.belt_damping_N_s_per_m,
            p.tangential_stiffness_N_per_m,
            p.tangential_damping_N_s_per_m,
            p.friction_coefficient,
            p.heel_back_m,
            p.toe_forward_m,
            p.ankle_height_m,
            p.foot_inertia_kg_m2,
            p.foot_mass_kg * r.gravity_m_per_s2 * p.foot_com_forward_m,
            p.ankle_damping_Nm_s_per_rad,
            b.ankle_lever_arm_m,
            b.knee_lever_arm_m,
            a.ankle_min_rad,
            a.ankle_max_rad,
            a.end_stop_stiffness_Nm_per_rad,
            a.end_stop_damping_Nm_s_per_rad,
            p.knee_stop_stiffness_Nm_per_rad,
            p.knee_stop_damping_Nm_s_per_rad,
        )
        self.q1_m = self.q2_rad = self.q3_rad = 0.0
        self.q1_rate_m_per_s = self.q2_rate_rad_per_s = self.q3_rate_rad_per_s = 0.0
        self.q_acceleration = (0.0, 0.0, 0.0)
        """q1'', q2'', q3'' of the last substep (for the shank IMU's accelerometer)."""
        self.heel_contact = self.toe_contact = False
        self.heel_anchor_m = self.toe_anchor_m = 0.0
        """Where on the belt (x0, moving with it) each sticking point is tied."""
        self.heel_force_N = self.toe_force_N = 0.0
        """The belt's normal force at each point (up)."""
        self.horizontal_force_N = 0.0
        """The belt's horizontal force on the foot along x0, both points."""

    def place(
        self,
        state: RobotState,
        alpha_rad: float,
        cable_slack_m: float | None = None,
    ) -> None:
        """Put the robot in a state and the prosthesis at rest at alpha, the spring
        unloaded and the cable slack (drivers/sim/plant.py, `settle`)."""
        self.q1_m, self.q2_rad, self.q3_rad = state.q1_m, state.q2_rad, state.q3_rad
        self.q1_rate_m_per_s = state.q1_rate_m_per_s
        self.q2_rate_rad_per_s = state.q2_rate_rad_per_s
        self.q3_rate_rad_per_s = state.q3_rate_rad_per_s
        slack = self.prosthesis.initial_cable_slack_m if cable_slack_m is None else cable_slack_m
        self.actuators.settle(alpha_rad, state.q3_rad, slack)
        self.heel_contact = self.toe_contact = False
        self.heel_force_N = self.toe_force_N = self.horizontal_force_N = 0.0

    @property
    def ground_force_N(self) -> float:
        """The belt's vertical force on the foot, heel and toe: the robot's load cell."""
        return self.heel_force_N + self.toe_force_N

    @property
    def robot_state(self) -> RobotState:
        """The robot's joints, with i_g = STANCE while the belt carries the foot."""
        phase = STANCE if self.ground_force_N > 0.0 else SWING
        return RobotState(
            self.q1_m,
            self.q2_rad,
            self.q3_rad,
            self.q1_rate_m_per_s,
            self.q2_rate_rad_per_s,
            self.q3_rate_rad_per_s,
            phase,
        )

    @property
    def alpha_rad(self) -> float:
        return self.actuators.alpha_rad

    @property
    def cable_knee_torque_Nm(self) -> float:
        """r_knee F_B, the cable's flexing torque on the knee (eq. 28)."""
        return self.prosthesis.bowden.knee_lever_arm_m * self.actuators.bowden_force_N

    def foot_points_m(self) -> tuple[tuple[float, float], tuple[float, float]]:
        """(x0, z0) of the heel and the toe point."""
        c = self._c
        l2, la, heel, toe, ha = c[18], c[19], c[29], c[30], c[31]
        q2, q23 = self.q2_rad, self.q2_rad + self.q3_rad
        ax = l2 * math.cos(q2) + la * math.cos(q23)
        az = self.q1_m + l2 * math.sin(q2) + la * math.sin(q23)
        psi = q23 - _HALF_PI - self.actuators.alpha_rad
        cp, sp = math.cos(psi), math.sin(psi)
        return (
            (ax - cp * heel - sp * ha, az - sp * heel + cp * ha),
            (ax + cp * toe - sp * ha, az + sp * toe + cp * ha),
        )

    def step(  # noqa: PLR0915 (one substep's physics inline: plain floats, for speed)
        self,
        voltages_V: tuple[float, float],
        ankle_current_A: float,
        bowden_current_A: float,
        dt_s: float,
    ) -> None:
        """Advance dt_s with the amplifiers' voltages (saturated at their limits) and the
        drives' currents (already limited by the drives) held."""
        (
            m11, ka, kb_, kh, m22_0, m23_0, g, m_weight, k1, u1_max, k2, u2_max, f, br,
            od_rd, rd_od_sq, b_flex, b_ext, l2, la, kb_heel, sz, vh, cb_heel, kb, cb, kt, ct, mu,
            heel, toe, ha, jf, foot_gravity, cj, r_ankle, r_knee, amin, amax, kstop_a,
            cstop_a, kstop_k, cstop_k,
        ) = self._c  # fmt: skip
        u1, u2 = voltages_V
        force_N = k1 * min(max(u1, -u1_max), u1_max)
        torque_Nm = k2 * min(max(u2, -u2_max), u2_max)
        n = max(1, math.ceil(dt_s / self.max_substep_s - 1e-9))
        h = dt_s / n
        plant = self.actuators
        plant_step = plant.step
        sin, cos = math.sin, math.cos
        q1, q2, q3 = self.q1_m, self.q2_rad, self.q3_rad
        w1, w2, w3 = self.q1_rate_m_per_s, self.q2_rate_rad_per_s, self.q3_rate_rad_per_s
        heel_on, toe_on = self.heel_contact, self.toe_contact
        heel_a, toe_a = self.heel_anchor_m, self.toe_anchor_m
        od_rd_sq = od_rd * od_rd
        n_heel = n_toe = fx_sum = 0.0
        a1 = a2 = a3 = 0.0
        for _ in range(n):
            s2, c2, s3, c3 = sin(q2), cos(q2), sin(q3), cos(q3)
            q23 = q2 + q3
            s23, c23 = sin(q23), cos(q23)
            w23 = w2 + w3
            al, wa = plant.alpha_rad, plant.alpha_velocity_rad_s
            # the ankle, its Jacobian J_A and the foot's absolute angle psi
            jx3, jz3 = -la * s23, la * c23
            jx2, jz2 = jx3 - l2 * s2, jz3 + l2 * c2
            ax = l2 * c2 + la * c23
            az = q1 + l2 * s2 + la * s23
            vx = jx2 * w2 + jx3 * w3
            vz = w1 + jz2 * w2 + jz3 * w3
            psi = q23 - _HALF_PI - al
            wpsi = w23 - wa
            cp, sp = cos(psi), sin(psi)
            # the belt at the heel and the toe: normal spring-damper, tangential tie
            dx, dz = -cp * heel - sp * ha, -sp * heel + cp * ha
            n_heel, fx_heel, heel_a, heel_on = _belt_point(
                kb_heel, cb_heel, kt, ct, mu, vh, az + dz - sz, ax + dx, vx - wpsi * dz,
                vz + wpsi * dx, heel_a, heel_on,
            )  # fmt: skip
            moment = foot_gravity * cp - dx * n_heel - dz * fx_heel
            dx, dz = cp * toe - sp * ha, sp * toe + cp * ha
            n_toe, fx_toe, toe_a, toe_on = _belt_point(
                kb, cb, kt, ct, mu, vh, az + dz - sz, ax + dx, vx - wpsi * dz,
                vz + wpsi * dx, toe_a, toe_on,
            )  # fmt: skip
            moment += -dx * n_toe - dz * fx_toe
            fx_sum, fz_sum = fx_heel + fx_toe, -(n_heel + n_toe)
            heel_a -= vh * h  # the ties move with the belt
            toe_a -= vh * h
            # the joint's torques on alpha (eq. 2, eq. 6, bearing, end stops)
            bowden_N = plant.bowden_force_N
            q_alpha = -plant.prosthesis_torque_Nm - r_ankle * bowden_N - cj * wa
            if al > amax:
                q_alpha -= kstop_a * (al - amax) + cstop_a * wa
            elif al < amin:
                q_alpha -= kstop_a * (al - amin) + cstop_a * wa
            # the knee: damper of eq. (10), extension stop, the cable's torque (eq. 28)
            b_k = b_flex if w3 > 0.0 else b_ext
            knee_Nm = r_knee * bowden_N - b_k * od_rd_sq * c3 * c3 * w3 / (
                rd_od_sq - 2.0 * od_rd * s3
            )
            if q3 < 0.0:
                knee_Nm += max(0.0, -kstop_k * q3 - cstop_k * w3)
            # eq. (13): M q'' = K u - C q' - b_r q2' - g + J_A^T F + knee + reaction
            m12 = ka * c2 + kb_ * c23
            m13 = kb_ * c23
            m22 = m22_0 + 2.0 * kh * c3
            m23 = m23_0 + kh * c3
            m33 = m23_0
            g3 = -g * kb_ * c23
            r1 = force_N + ka * s2 * w2 * w2 + kb_ * s23 * w23 * w23 + g * m_weight + fz_sum
            r2 = (
                torque_Nm + kh * s3 * w3 * (w2 + w23) + g * ka * c2 - g3 - br * w2
                + jx2 * fx_sum + jz2 * fz_sum + q_alpha
            )  # fmt: skip
            r3 = -kh * s3 * w2 * w2 - g3 + jx3 * fx_sum + jz3 * fz_sum + knee_Nm + q_alpha
            i11 = m22 * m33 - m23 * m23
            i12 = m13 * m23 - m12 * m33
            i13 = m12 * m23 - m13 * m22
            inv_det = 1.0 / (m11 * i11 + m12 * i12 + m13 * i13)
            i22 = m11 * m33 - m13 * m13
            i23 = m12 * m13 - m11 * m23
            i33 = m11 * m22 - m12 * m12
            a1 = (i11 * r1 + i12 * r2 + i13 * r3) * inv_det
            a2 = (i12 * r1 + i22 * r2 + i23 * r3) * inv_det
            a3 = (i13 * r1 + i23 * r2 + i33 * r3) * inv_det
            # the guides' Coulomb friction, eq. (11): stick while f can hold the carriage
            w1, a1, a2, a3 = _guide_friction(
                f, h, w1, a1, a2, a3, i11 * inv_det, i12 * inv_det, i13 * inv_det
            )
            w2 += h * a2
            w3 += h * a3
            q1 += h * w1
            q2 += h * w2
            q3 += h * w3
            # the foot and both actuators: J_f alpha'' = J_f (q2'' + q3'') - T + Q_alpha
            plant_step(
                h, ankle_current_A, bowden_current_A, True,
                q3 - h * w3, w3, 0.0, 0.0, al, 0.0, jf * (a2 + a3) - moment,
            )  # fmt: skip
        self.q1_m, self.q2_rad, self.q3_rad = q1, q2, q3
        self.q1_rate_m_per_s, self.q2_rate_rad_per_s, self.q3_rate_rad_per_s = w1, w2, w3
        self.q_acceleration = (a1, a2, a3)
        self.heel_contact, self.toe_contact = heel_on, toe_on
        self.heel_anchor_m, self.toe_anchor_m = heel_a, toe_a
        self.heel_force_N, self.toe_force_N = n_heel, n_toe
        self.horizontal_force_N = fx_sum


def _belt_point(
    k_N_per_m: float,
    c_N_s_per_m: float,
    kt: float,
    ct: float,
    mu: float,
    vh: float,
    depth_m: float,
    x_m: float,
    vx: float,
    vz: float,
    anchor_m: float,
    touching: bool,
) -> tuple[float, float, float, bool]:
    """One foot point on the belt: (normal force up, horizontal force along x0, the
    tie's anchor, touching). A point that touches down is tied where it touched; a tie
    that would need more than mu times the normal force slips, its anchor following."""
    if depth_m <= 0.0:
        return 0.0, 0.0, anchor_m, False
    if not touching:
        anchor_m = x_m
    normal = k_N_per_m * depth_m + c_N_s_per_m * vz
    normal = max(normal, 0.0)
    fx = -kt * (x_m - anchor_m) - ct * (vx + vh)
    limit = mu * normal
    if fx > limit or fx < -limit:
        fx = math.copysign(limit, fx)
        anchor_m = x_m + fx / kt
    return normal, fx, anchor_m, True


def _guide_friction(
    f: float,
    h: float,
    w1: float,
    a1: float,
    a2: float,
    a3: float,
    n1: float,
    n2: float,
    n3: float,
) -> tuple[float, float, float, float]:
    """q1' after the substep and q'' with the guides' friction f of eq. (11), n = M^-1 e_1:
    the carriage sticks while f can hold it, as in model.py, else friction opposes q1'
    (or the pull that breaks it loose) and a q1' that reaches zero stops there."""
    if f <= 0.0:
        return w1 + h * a1, a1, a2, a3
    hold_N = -a1 / n1
    if w1 == 0.0 and -f <= hold_N <= f:
        return 0.0, 0.0, a2 + n2 * hold_N, a3 + n3 * hold_N
    friction_N = -math.copysign(f, w1 if w1 != 0.0 else a1)
    a1 += n1 * friction_N
    w1_next = w1 + h * a1
    if w1_next * friction_N > 0.0:
        w1_next = 0.0
    return w1_next, a1, a2 + n2 * friction_N, a3 + n3 * friction_N
