"""The hip test robot's dynamics, term by term, from sec. 3 and appendix A of Richter et al.

The PRR robot: q1 the carriage of the ballscrew stage (m, along z0, which points down),
q2 the thigh angle of the rotary stage, q3 the passive knee (rad, flexion positive).
Eq. (13) with the actuators of eq. (7), (8), (11), (12) folded in:

    M(q) q'' + C(q, q') q' + B(q, q') + b_r q2' + F_f(q') + J_e^T F_e + g(q) = K u,
    M(q) = D(q) + diag(m_0, i^2 J_m, 0)                                  (eq. 14)

integrated as the hybrid swing/stance system of sec. 3.5: in stance (gait phase index
i_g = 0, the belt force F_GV > 0) the knee rate is the algebraic h_VH of eq. (18), which
keeps the foot on the belt, and q1, q2 follow p1, p2 of eq. (19).

Where this code departs from the printed paper, on purpose (docs/testrobot.md):
- D(1,2) carries the factor m_3 on c_3 cos(q2 + q3) + l_2 cos(q2), which appendix A drops;
  only then is M' - 2C skew-symmetric with the printed C.
- The damper torque of eq. (10) is dissipative, +b_k (...) q3' on the left of eq. (13);
  the printed minus sign would feed energy in.
- The belt pushes the foot up (towards -z0): the generalized force is -F_GV J_z^T.
- b_r q2' of eq. (8) is kept; eq. (12)-(13) leave it out while Table 1 lists it.
- Coulomb friction sticks when it can hold the carriage (|force needed| <= f) instead of
  the ideal f sign(q1') of eq. (11), which chatters about q1' = 0.
Dataflow position: voltages u1, u2 in -> `TestRobotModel.step` -> joint state out.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from drivers.sim.testrobot.params import TestRobotParams

FloatArray = npt.NDArray[np.float64]

STANCE = 0
"""Gait phase index i_g in stance: the belt's vertical force is positive (sec. 3.5)."""
SWING = 1
"""Gait phase index i_g in swing: no belt force."""

_MIN_CONSTRAINT_LEVER_m = 1e-3
"""Guard of eq. (18): its denominator vanishes only with the shank horizontal."""


@dataclass(frozen=True, slots=True)
class RobotState:
    """The hybrid state of sec. 3.5: six joint states and the gait phase index i_g."""

    q1_m: float
    q2_rad: float
    q3_rad: float
    q1_rate_m_per_s: float = 0.0
    q2_rate_rad_per_s: float = 0.0
    q3_rate_rad_per_s: float = 0.0
    gait_phase_index: int = SWING

    def q(self) -> FloatArray:
        return np.array([self.q1_m, self.q2_rad, self.q3_rad])

    def q_rate(self) -> FloatArray:
        return np.array([self.q1_rate_m_per_s, self.q2_rate_rad_per_s, self.q3_rate_rad_per_s])


class _Lumped:
    """Products of Table 1's values that the equations use, computed once."""

    __slots__ = (
        "a", "b", "b_ext", "b_flex", "br", "f", "g", "h", "k1", "k2", "kb", "knee_stop", "l2",
        "lcy", "lf", "m11", "m22_0", "m22_c", "m23_0", "m33", "m_gravity", "od_rd", "od_rd_sq",
        "rd_od_sq_sum", "sz", "u1_max", "u2_max", "vh",
    )  # fmt: skip

    def __init__(self, p: TestRobotParams) -> None:
        m1, m2, m3 = p.vertical_mass_kg, p.thigh_mass_kg, p.shank_mass_kg
        l2, c2, c3 = p.thigh_length_m, p.thigh_com_offset_m, p.shank_com_m
        self.m_gravity = m1 + m2 + m3
        self.m11 = self.m_gravity + p.ballscrew_reflected_mass_kg
        self.a = m2 * (c2 + l2) + m3 * l2  # links 2 and 3 about the hip, knee straight
        self.b = m3 * c3
        self.h = m3 * l2 * c3
        self.m22_0 = (
            p.thigh_inertia_kg_m2
            + p.shank_inertia_kg_m2
            + m2 * (c2 + l2) ** 2
            + m3 * (l2**2 + c3**2)
            + p.rotary_reflected_inertia_kg_m2
        )
        self.m22_c = 2.0 * self.h
        self.m23_0 = p.shank_inertia_kg_m2 + m3 * c3**2
        self.m33 = self.m23_0
        self.g = p.gravity_m_per_s2
        self.k1, self.k2 = p.vertical_gain_N_per_V, p.rotary_gain_Nm_per_V
        self.u1_max, self.u2_max = p.vertical_voltage_limit_V, p.rotary_voltage_limit_V
        self.f = p.guide_friction_N
        self.br = p.rotary_viscous_Nm_s_per_rad
        self.od_rd = p.damper_offset_m * p.damper_swing_radius_m
        self.od_rd_sq = self.od_rd**2
        self.rd_od_sq_sum = p.damper_offset_m**2 + p.damper_swing_radius_m**2
        self.b_flex, self.b_ext = p.damper_flexion_N_s_per_m, p.damper_extension_N_s_per_m
        self.l2 = l2
        self.lf = c3 + p.load_cell_x_m
        self.lcy = p.load_cell_y_m
        self.kb, self.sz = p.belt_stiffness_N_per_m, p.standoff_m
        self.vh = p.treadmill_speed_m_per_s
        self.knee_stop = p.knee_extension_stop


# --- kinematics: eq. (2)-(5), (17)-(18), appendix A ---------------------------------


def _trans(x: float, z: float) -> FloatArray:
    out = np.eye(4)
    out[0, 3], out[2, 3] = x, z
    return out


def _rot_z(angle_rad: float) -> FloatArray:
    out = np.eye(4)
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    out[:2, :2] = [[c, -s], [s, c]]
    return out


_ROT_X_90 = np.array([[1.0, 0, 0, 0], [0, 0, -1, 0], [0, 1, 0, 0], [0, 0, 0, 1]])


def dh_transforms(p: TestRobotParams, q: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """A_1^0, A_2^1, A_3^2 of eq. (2)-(4): frame 3 sits at the centre of mass of link 3."""
    a10 = _trans(0.0, float(q[0])) @ _ROT_X_90
    a21 = _rot_z(float(q[1])) @ _trans(0.0, p.link2_offset_m) @ _trans(p.thigh_length_m, 0.0)
    a32 = _rot_z(float(q[2])) @ _trans(p.shank_com_m, 0.0)
    return a10, a21, a32


def load_cell_position_m(p: TestRobotParams, q: FloatArray) -> tuple[float, float]:
    """World x0 and z0 (down) of the load cell, [l_cx, -l_cy, 0] in frame 3; z0 is eq. (5)."""
    q1, q2, q23 = float(q[0]), float(q[1]), float(q[1] + q[2])
    lf, lcy, l2 = p.shank_com_m + p.load_cell_x_m, p.load_cell_y_m, p.thigh_length_m
    x = l2 * math.cos(q2) + lf * math.cos(q23) + lcy * math.sin(q23)
    z = q1 - lcy * math.cos(q23) + lf * math.sin(q23) + l2 * math.sin(q2)
    return x, z


def load_cell_jacobian(p: TestRobotParams, q: FloatArray) -> FloatArray:
    """J_e of appendix A: rows x0, y0, z0 of the load cell's velocity per joint rate."""
    q2, q23 = float(q[1]), float(q[1] + q[2])
    lf, lcy, l2 = p.shank_com_m + p.load_cell_x_m, p.load_cell_y_m, p.thigh_length_m
    jx3 = -lf * math.sin(q23) + lcy * math.cos(q23)
    jz3 = lf * math.cos(q23) + lcy * math.sin(q23)
    return np.array(
        [
            [0.0, jx3 - l2 * math.sin(q2), jx3],
            [0.0, 0.0, 0.0],
            [1.0, jz3 + l2 * math.cos(q2), jz3],
        ]
    )


def load_cell_horizontal_velocity_m_per_s(
    p: TestRobotParams, q: FloatArray, q_rate: FloatArray
) -> float:
    """x_lc' of eq. (17)."""
    return float(load_cell_jacobian(p, q)[0] @ q_rate)


def _knee_rate_in_stance(k: _Lumped, q2: float, q3: float, w2: float) -> float:
    q23 = q2 + q3
    lever = k.lf * math.sin(q23) - k.lcy * math.cos(q23)
    if abs(lever) < _MIN_CONSTRAINT_LEVER_m:
        lever = math.copysign(_MIN_CONSTRAINT_LEVER_m, lever)
    return (k.vh - k.l2 * w2 * math.sin(q2)) / lever - w2


def knee_rate_in_stance_rad_per_s(
    p: TestRobotParams, q2_rad: float, q3_rad: float, q2_rate_rad_per_s: float
) -> float:
    """h_VH of eq. (18): the knee rate that makes eq. (17) equal -V_H, the belt's speed."""
    return _knee_rate_in_stance(_Lumped(p), q2_rad, q3_rad, q2_rate_rad_per_s)


# --- dynamics: appendix A, eq. (9)-(14) ---------------------------------------------


def _mass_entries(k: _Lumped, q2: float, q3: float) -> tuple[float, ...]:
    c2, c3, c23 = math.cos(q2), math.cos(q3), math.cos(q2 + q3)
    return (
        k.m11,
        k.a * c2 + k.b * c23,
        k.b * c23,
        k.m22_0 + k.m22_c * c3,
        k.m23_0 + k.h * c3,
        k.m33,
    )


def _symmetric(e: tuple[float, ...]) -> FloatArray:
    m11, m12, m13, m22, m23, m33 = e
    return np.array([[m11, m12, m13], [m12, m22, m23], [m13, m23, m33]])


def link_inertia_matrix(p: TestRobotParams, q: FloatArray) -> FloatArray:
    """D(q) of appendix A, the three links alone (D(1,2) with its factor m_3)."""
    drive = np.diag([p.ballscrew_reflected_mass_kg, p.rotary_reflected_inertia_kg_m2, 0.0])
    return mass_matrix(p, q) - drive


def mass_matrix(p: TestRobotParams, q: FloatArray) -> FloatArray:
    """M(q) = D(q) + diag(m_0, i^2 J_m, 0), eq. (14)."""
    return _symmetric(_mass_entries(_Lumped(p), float(q[1]), float(q[2])))


def coriolis_matrix(p: TestRobotParams, q: FloatArray, q_rate: FloatArray) -> FloatArray:
    """C(q, q') of appendix A (Christoffel symbols of M)."""
    k = _Lumped(p)
    q2, q3 = float(q[1]), float(q[2])
    w2, w3 = float(q_rate[1]), float(q_rate[2])
    s2, s3, s23 = math.sin(q2), math.sin(q3), math.sin(q2 + q3)
    hs3 = k.h * s3
    return np.array(
        [
            [0.0, -k.a * s2 * w2 - k.b * s23 * (w2 + w3), -k.b * s23 * (w2 + w3)],
            [0.0, -hs3 * w3, -hs3 * (w2 + w3)],
            [0.0, hs3 * w2, 0.0],
        ]
    )


def gravity_vector(p: TestRobotParams, q: FloatArray) -> FloatArray:
    """g(q) of eq. (A.1); negative, since gravity points along +z0."""
    k = _Lumped(p)
    g3 = -k.g * k.b * math.cos(q[1] + q[2])
    return np.array([-k.g * k.m_gravity, -k.g * k.a * math.cos(q[1]) + g3, g3])


def potential_energy_J(p: TestRobotParams, q: FloatArray) -> float:
    """Gravity's potential, whose gradient is g(q), plus the belt's elastic energy."""
    k = _Lumped(p)
    _, z = load_cell_position_m(p, q)
    deflection_m = max(z - k.sz, 0.0)
    gravity_J = -k.g * (k.m_gravity * q[0] + k.a * math.sin(q[1]) + k.b * math.sin(q[1] + q[2]))
    return float(gravity_J) + 0.5 * k.kb * deflection_m**2


def total_energy_J(p: TestRobotParams, state: RobotState) -> float:
    """Kinetic energy 1/2 q'^T M q' (m_0 and i^2 J_m included) plus potential energy."""
    q, w = state.q(), state.q_rate()
    return 0.5 * float(w @ mass_matrix(p, q) @ w) + potential_energy_J(p, q)


def damper_length_m(p: TestRobotParams, q3_rad: float) -> float:
    """l_d of Fig. 4 by the cosine law, l_d^2 = o_d^2 + r_d^2 - 2 o_d r_d sin(q3).

    The arm angle pi/2 - q3 is our reading of Fig. 4: it gives the cos^2(q3) of eq. (10),
    and the damper shortens as the knee flexes.
    """
    k = _Lumped(p)
    return math.sqrt(k.rd_od_sq_sum - 2.0 * k.od_rd * math.sin(q3_rad))


def _damper_torque(k: _Lumped, q3: float, w3: float) -> float:
    b_k = k.b_flex if w3 > 0.0 else k.b_ext
    c3 = math.cos(q3)
    return b_k * k.od_rd_sq * c3 * c3 * w3 / (k.rd_od_sq_sum - 2.0 * k.od_rd * math.sin(q3))


def damper_torque_Nm(p: TestRobotParams, q3_rad: float, q3_rate_rad_per_s: float) -> float:
    """B(3) of eq. (10), dR/dq3' of the Rayleigh function eq. (9): b_k o_d^2 r_d^2
    cos^2(q3) q3' / l_d^2, with b_k for flexion (q3' > 0) or extension. It resists q3'."""
    return _damper_torque(_Lumped(p), q3_rad, q3_rate_rad_per_s)


def guide_friction_N(p: TestRobotParams, q1_rate_m_per_s: float) -> float:
    """f_f = f sign(q1') of eq. (11) while sliding (the integrator also lets it stick)."""
    if q1_rate_m_per_s == 0.0:
        return 0.0
    return math.copysign(p.guide_friction_N, q1_rate_m_per_s)


def saturate_voltages(p: TestRobotParams, u1_V: float, u2_V: float) -> tuple[float, float]:
    """The amplifiers' input ranges, +-8 V vertical and +-10 V rotary (sec. 6)."""
    lim1, lim2 = p.vertical_voltage_limit_V, p.rotary_voltage_limit_V
    return min(max(u1_V, -lim1), lim1), min(max(u2_V, -lim2), lim2)


def actuator_inputs(p: TestRobotParams, u1_V: float, u2_V: float) -> tuple[float, float]:
    """K u of eq. (13): k_1 u_1 (N, eq. 7 and 11) and k_2 u_2 (Nm, eq. 12), saturated.

    The inertial parts of eq. (11)-(12), -m_0 q1'' and -i^2 J_m q2'', are in M (eq. 14).
    """
    u1, u2 = saturate_voltages(p, u1_V, u2_V)
    return p.vertical_gain_N_per_V * u1, p.rotary_gain_Nm_per_V * u2


def _contact_force(k: _Lumped, q1: float, q2: float, q3: float) -> float:
    q23 = q2 + q3
    z = q1 - k.lcy * math.cos(q23) + k.lf * math.sin(q23) + k.l2 * math.sin(q2)
    return k.kb * (z - k.sz) if z > k.sz else 0.0


def contact_force_N(p: TestRobotParams, q: FloatArray) -> float:
    """F_GV = k_b |s_z - Z_LC| when Z_LC > s_z, else 0 (sec. 3.4): the belt as a spring."""
    return _contact_force(_Lumped(p), float(q[0]), float(q[1]), float(q[2]))


def gait_phase_index(contact_force: float) -> int:
    """i_g of sec. 3.5: 0 (stance) when the vertical reaction force is positive, else 1."""
    return STANCE if contact_force > 0.0 else SWING


def _accelerations(
    k: _Lumped,
    q1: float,
    q2: float,
    q3: float,
    w1: float,
    w2: float,
    w3: float,
    force_N: float,
    torque_Nm: float,
) -> tuple[float, float, float, float, float, float]:
    """p(z, w) of eq. (16)/(19) without guide friction, and M^-1 e_1 to add it with."""
    s2, c2 = math.sin(q2), math.cos(q2)
    s3, c3 = math.sin(q3), math.cos(q3)
    s23, c23 = math.sin(q2 + q3), math.cos(q2 + q3)
    m11 = k.m11
    m12 = k.a * c2 + k.b * c23
    m13 = k.b * c23
    m22 = k.m22_0 + k.m22_c * c3
    m23 = k.m23_0 + k.h * c3
    m33 = k.m33
    w23 = w2 + w3
    # C(q, q') q', appendix A
    cw1 = -k.a * s2 * w2 * w2 - k.b * s23 * w23 * w23
    cw2 = -k.h * s3 * w3 * (w2 + w23)
    cw3 = k.h * s3 * w2 * w2
    # g(q), eq. (A.1)
    g3 = -k.g * k.b * c23
    g2 = -k.g * k.a * c2 + g3
    g1 = -k.g * k.m_gravity
    # F_GV and J_z^T (sec. 3.4, appendix A): the belt pushes towards -z0
    z_lc = q1 - k.lcy * c23 + k.lf * s23 + k.l2 * s2
    f_gv = k.kb * (z_lc - k.sz) if z_lc > k.sz else 0.0
    jz3 = k.lf * c23 + k.lcy * s23
    jz2 = jz3 + k.l2 * c2
    # B of eq. (10), direction-dependent b_k
    b_k = k.b_flex if w3 > 0.0 else k.b_ext
    damper = b_k * k.od_rd_sq * c3 * c3 * w3 / (k.rd_od_sq_sum - 2.0 * k.od_rd * s3)
    r1 = force_N - cw1 - g1 - f_gv
    r2 = torque_Nm - cw2 - g2 - k.br * w2 - f_gv * jz2
    r3 = -cw3 - g3 - damper - f_gv * jz3
    # M^-1 by its adjugate (M is symmetric)
    i11 = m22 * m33 - m23 * m23
    i12 = m13 * m23 - m12 * m33
    i13 = m12 * m23 - m13 * m22
    inv_det = 1.0 / (m11 * i11 + m12 * i12 + m13 * i13)
    i11 *= inv_det
    i12 *= inv_det
    i13 *= inv_det
    i22 = (m11 * m33 - m13 * m13) * inv_det
    i23 = (m12 * m13 - m11 * m23) * inv_det
    i33 = (m11 * m22 - m12 * m12) * inv_det
    return (
        i11 * r1 + i12 * r2 + i13 * r3,
        i12 * r1 + i22 * r2 + i23 * r3,
        i13 * r1 + i23 * r2 + i33 * r3,
        i11,
        i12,
        i13,
    )


def joint_accelerations(
    p: TestRobotParams, state: RobotState, voltages_V: tuple[float, float]
) -> FloatArray:
    """q'' = M^-1 (K u - B - C q' - b_r q2' - J_e^T F_e - g), eq. (16), with f sign(q1')."""
    k = _Lumped(p)
    force_N, torque_Nm = actuator_inputs(p, *voltages_V)
    a1, a2, a3, n1, n2, n3 = _accelerations(
        k,
        state.q1_m,
        state.q2_rad,
        state.q3_rad,
        state.q1_rate_m_per_s,
        state.q2_rate_rad_per_s,
        state.q3_rate_rad_per_s,
        force_N,
        torque_Nm,
    )
    friction_N = -guide_friction_N(p, state.q1_rate_m_per_s)
    return np.array([a1 + n1 * friction_N, a2 + n2 * friction_N, a3 + n3 * friction_N])


# --- the hybrid integrator, sec. 3.5 -------------------------------------------------


def _knee_stop_impact(k: _Lumped, x: list[float]) -> None:
    """The knee at its extension stop: q3 = 0 and, if it was still extending, a plastic
    impulse at the knee that stops q3' and moves q1', q2' by M^-1 e_3 times it."""
    x[2] = 0.0
    if x[5] >= 0.0:
        return
    m11, m12, m13, m22, m23, _ = _mass_entries(k, x[1], 0.0)
    i13, i23, i33 = m12 * m23 - m13 * m22, m12 * m13 - m11 * m23, m11 * m22 - m12 * m12
    impulse = -x[5] / i33  # in units of det M, which cancels
    x[3] += i13 * impulse
    x[4] += i23 * impulse
    x[5] = 0.0


_SLIDE, _STICK = 0, 1


class TestRobotModel:
    """The hybrid swing/stance model of sec. 3.5, stepped with RK4 in fixed substeps.

    The gait phase and the carriage's stick/slide state are decided at the start of each
    substep and held through its four stages. Voltages are held over the step (zero-order
    hold, as the amplifiers see a D/A converter).
    """

    def __init__(self, params: TestRobotParams, max_substep_s: float = 5e-4) -> None:
        self.params = params
        self.max_substep_s = max_substep_s
        self._k = _Lumped(params)

    def step(self, state: RobotState, voltages_V: tuple[float, float], dt_s: float) -> RobotState:
        """Advance dt_s under the voltages u1, u2 (saturated at the amplifiers' limits)."""
        k = self._k
        u1, u2 = voltages_V
        force_N = k.k1 * min(max(u1, -k.u1_max), k.u1_max)
        torque_Nm = k.k2 * min(max(u2, -k.u2_max), k.u2_max)
        n = max(1, math.ceil(dt_s / self.max_substep_s - 1e-9))
        h = dt_s / n
        x: tuple[float, ...] = (
            state.q1_m,
            state.q2_rad,
            state.q3_rad,
            state.q1_rate_m_per_s,
            state.q2_rate_rad_per_s,
            state.q3_rate_rad_per_s,
        )
        for _ in range(n):
            x = self._substep(x, force_N, torque_Nm, h)
        phase = gait_phase_index(_contact_force(k, x[0], x[1], x[2]))
        w3 = x[5]
        if phase == STANCE:
            w3 = _knee_rate_in_stance(k, x[1], x[2], x[4])
        return RobotState(x[0], x[1], x[2], x[3], x[4], w3, phase)

    def contact_force_N(self, state: RobotState) -> float:
        """F_GV of sec. 3.4 in a state, what the load cell reads (`contact_force_N`)."""
        return _contact_force(self._k, state.q1_m, state.q2_rad, state.q3_rad)

    def _substep(
        self, x: tuple[float, ...], force_N: float, torque_Nm: float, h: float
    ) -> tuple[float, ...]:
        k = self._k
        q1, q2, q3, w1, w2, w3 = x
        stance = _contact_force(k, q1, q2, q3) > 0.0
        if stance:
            w3 = _knee_rate_in_stance(k, q2, q3, w2)
        # Friction: stick if the carriage rests and f can hold it, else slide against q1'.
        a1, a2, a3, n1, n2, n3 = _accelerations(k, q1, q2, q3, w1, w2, w3, force_N, torque_Nm)
        mode, friction_N = _SLIDE, 0.0
        if k.f > 0.0:
            hold_N = -a1 / n1
            if w1 == 0.0 and abs(hold_N) <= k.f:
                mode, friction_N = _STICK, hold_N
            else:
                friction_N = -math.copysign(k.f, w1 if w1 != 0.0 else a1)
        d1 = self._derivative(
            q1, q2, q3, w1, w2, w3, (a1, a2, a3, n1, n2, n3), stance, mode, friction_N
        )
        s = h / 2.0
        d2 = self._stage(x, d1, s, stance, mode, friction_N, force_N, torque_Nm)
        d3 = self._stage(x, d2, s, stance, mode, friction_N, force_N, torque_Nm)
        d4 = self._stage(x, d3, h, stance, mode, friction_N, force_N, torque_Nm)
        sixth = h / 6.0
        out = [x[i] + sixth * (d1[i] + 2.0 * (d2[i] + d3[i]) + d4[i]) for i in range(6)]
        if stance:
            out[5] = _knee_rate_in_stance(k, out[1], out[2], out[4])
        elif k.knee_stop and out[2] < 0.0:
            _knee_stop_impact(k, out)
        # after the knee's impulse, which moves q1' too: a carriage held by its guides, or
        # one whose q1' reached zero against friction, rests with q1' exactly zero, so that
        # the next substep's stick test (hold force against f) decides whether it breaks loose
        if mode == _STICK or (friction_N != 0.0 and out[3] * friction_N >= 0.0):
            out[3] = 0.0
        return tuple(out)

    def _stage(
        self,
        x: tuple[float, ...],
        d: tuple[float, ...],
        s: float,
        stance: bool,
        mode: int,
        friction_N: float,
        force_N: float,
        torque_Nm: float,
    ) -> tuple[float, ...]:
        q1, q2, q3 = x[0] + s * d[0], x[1] + s * d[1], x[2] + s * d[2]
        w1, w2, w3 = x[3] + s * d[3], x[4] + s * d[4], x[5] + s * d[5]
        if stance:
            w3 = _knee_rate_in_stance(self._k, q2, q3, w2)
        acc = _accelerations(self._k, q1, q2, q3, w1, w2, w3, force_N, torque_Nm)
        return self._derivative(q1, q2, q3, w1, w2, w3, acc, stance, mode, friction_N)

    @staticmethod
    def _derivative(
        q1: float,
        q2: float,
        q3: float,
        w1: float,
        w2: float,
        w3: float,
        acc: tuple[float, float, float, float, float, float],
        stance: bool,
        mode: int,
        friction_N: float,
    ) -> tuple[float, ...]:
        a1, a2, a3, n1, n2, n3 = acc
        if mode == _STICK:
            friction_N = -a1 / n1  # whatever holds q1'' = 0, within f at the substep's start
        a1 += n1 * friction_N
        a2 += n2 * friction_N
        a3 = 0.0 if stance else a3 + n3 * friction_N  # in stance q3' is algebraic, eq. (18)
        if mode == _STICK:
            a1, w1 = 0.0, 0.0
        return (w1, w2, w3, a1, a2, a3)
