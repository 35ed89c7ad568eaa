"""The hip test robot's model (drivers/sim/testrobot) against hand-computed cases.

Equations of Richter et al. 2014 (sec. 3, appendix A); docs/testrobot.md. The modules are
imported whole, so that pytest does not take TestRobotParams for a test class.
"""

from __future__ import annotations

import dataclasses
import itertools
import math

import numpy as np
import pytest

from drivers.sim.testrobot import model, params

P = params.TestRobotParams()
G = 9.81
M_MOVING_kg = 21.29 + 8.57 + 2.33
"""m_1 + m_2 + m_3 of Table 1: the mass gravity pulls on."""
U_HOLD_V = -G * M_MOVING_kg / 482.0
"""Eq. (11) at rest: k_1 u_1 + g_1(q) = 0 with g_1 = -g (m_1 + m_2 + m_3), so -0.655 V
(negative: z0 points down, the stage must pull up)."""
M11_kg = M_MOVING_kg + 53.49
"""M(1,1) = m_1 + m_2 + m_3 + m_0, eq. (14)."""
HANGING = model.RobotState(q1_m=0.02, q2_rad=math.pi / 2, q3_rad=0.0)
"""The leg straight down, the foot 2.8 cm above the belt (s_z = 1 m, l_2 + l_3 = 0.952 m)."""
CONSERVATIVE = dataclasses.replace(
    P,
    guide_friction_N=0.0,
    rotary_viscous_Nm_s_per_rad=0.0,
    damper_flexion_N_s_per_m=0.0,
    damper_extension_N_s_per_m=0.0,
    standoff_m=100.0,
)
"""No damping, no friction, no belt in reach: only gravity does work."""


def run(
    p: params.TestRobotParams,
    state: model.RobotState,
    voltages_V: tuple[float, float],
    duration_s: float,
) -> list[model.RobotState]:
    sim = model.TestRobotModel(p)
    states = [state]
    for _ in range(round(duration_s / 1e-3)):
        states.append(sim.step(states[-1], voltages_V, 1e-3))
    return states


def test_the_voltage_of_eq_11_holds_the_stage_and_the_leg_hangs_at_rest() -> None:
    assert round(U_HOLD_V, 5) == -0.65515
    for p in (P, CONSERVATIVE):
        assert model.joint_accelerations(p, HANGING, (U_HOLD_V, 0.0)) == pytest.approx(
            [0.0, 0.0, 0.0], abs=1e-12
        )
        end = run(p, HANGING, (U_HOLD_V, 0.0), 1.0)[-1]
        assert end.q() == pytest.approx(HANGING.q(), abs=1e-12)
        assert end.q_rate() == pytest.approx([0.0, 0.0, 0.0], abs=1e-12)
        assert end.gait_phase_index == model.SWING


def test_guide_friction_holds_up_to_f_and_then_the_carriage_slides() -> None:
    f_per_k1_V = 83.33 / 482.0
    held = run(P, HANGING, (U_HOLD_V + 0.9 * f_per_k1_V, 0.0), 0.5)
    assert all(s.q1_m == HANGING.q1_m and s.q1_rate_m_per_s == 0.0 for s in held)
    # 10 % of f unbalanced on M(1,1); the hanging leg does not couple (M(1,2) = 0 there).
    sliding = run(P, HANGING, (U_HOLD_V + 1.1 * f_per_k1_V, 0.0), 0.2)[-1]
    acceleration_m_per_s2 = 0.1 * 83.33 / M11_kg
    assert sliding.q1_m - HANGING.q1_m == pytest.approx(
        0.5 * acceleration_m_per_s2 * 0.2**2, rel=1e-6
    )
    assert sliding.q1_rate_m_per_s == pytest.approx(acceleration_m_per_s2 * 0.2, rel=1e-6)


def test_energy_is_conserved_in_free_motion_without_damping_or_friction() -> None:
    start = model.RobotState(0.0, 1.0, 0.6, 0.2, 1.5, -2.0)
    states = run(CONSERVATIVE, start, (0.0, 0.0), 3.0)
    energies_J = [model.total_energy_J(CONSERVATIVE, s) for s in states]
    # The carriage falls some metres (m_0 is inertia only) while the leg swings and the
    # knee folds through full turns; the total stays put.
    assert states[-1].q1_m > 5.0
    assert max(abs(e - energies_J[0]) for e in energies_J) < 1e-6


def test_knee_damper_and_gear_viscosity_only_dissipate() -> None:
    dissipative = dataclasses.replace(CONSERVATIVE, rotary_viscous_Nm_s_per_rad=9.75)
    dissipative = dataclasses.replace(
        dissipative, damper_flexion_N_s_per_m=2776.6, damper_extension_N_s_per_m=427.7
    )
    states = run(dissipative, model.RobotState(0.0, 1.0, 0.6, 0.0, 1.5, -2.0), (0.0, 0.0), 2.0)
    energies_J = [model.total_energy_J(dissipative, s) for s in states]
    assert all(b <= a + 1e-9 for a, b in itertools.pairwise(energies_J))
    assert energies_J[-1] < energies_J[0] - 1.0


def test_damper_torque_of_eq_10_by_hand() -> None:
    # Straight knee: cos(q3) = 1, l_d^2 = o_d^2 + r_d^2.
    lever_sq_m2 = (0.029 * 0.190) ** 2 / (0.029**2 + 0.190**2)
    assert model.damper_torque_Nm(P, 0.0, 1.0) == pytest.approx(2776.6 * lever_sq_m2)
    assert model.damper_torque_Nm(P, 0.0, -1.0) == pytest.approx(-427.7 * lever_sq_m2)
    assert model.damper_length_m(P, 0.0) == pytest.approx(math.hypot(0.029, 0.190))


def test_mass_matrix_by_hand_and_symmetric_positive_definite_across_the_workspace() -> None:
    straight = model.mass_matrix(P, np.array([0.0, math.pi / 2, 0.0]))
    m3_c3_sq = 0.062 + 2.33 * 0.320**2
    thigh = 0.435 + 8.57 * (0.425 - 0.339) ** 2 + 2.33 * 0.425**2
    assert straight[0, 0] == pytest.approx(M11_kg)
    assert straight[2, 2] == pytest.approx(m3_c3_sq)
    assert straight[1, 2] == pytest.approx(m3_c3_sq + 2.33 * 0.425 * 0.320)
    assert straight[1, 1] == pytest.approx(
        thigh + m3_c3_sq + 2 * 2.33 * 0.425 * 0.320 + 80**2 * 1.82e-4
    )
    assert straight[0, 1] == pytest.approx(0.0, abs=1e-12)  # cos(pi/2)
    d = model.link_inertia_matrix(P, np.array([0.0, math.pi / 2, 0.0]))
    assert d[0, 0] == pytest.approx(M_MOVING_kg)
    for q2 in np.linspace(-math.pi, math.pi, 25):
        for q3 in np.linspace(-math.pi, math.pi, 25):
            m = model.mass_matrix(P, np.array([0.3, q2, q3]))
            assert np.array_equal(m, m.T)
            assert np.linalg.eigvalsh(m).min() > 0.05


def test_coriolis_matrix_makes_m_dot_minus_2c_skew_symmetric() -> None:
    rng = np.random.default_rng(7)
    eps = 1e-6
    for _ in range(200):
        q = rng.uniform(-math.pi, math.pi, 3)
        q_rate = rng.uniform(-5.0, 5.0, 3)
        m_dot = (
            model.mass_matrix(P, q + eps * q_rate) - model.mass_matrix(P, q - eps * q_rate)
        ) / (2 * eps)
        n = m_dot - 2 * model.coriolis_matrix(P, q, q_rate)
        assert np.abs(n + n.T).max() < 1e-7


def test_gravity_vector_is_the_gradient_of_the_potential() -> None:
    rng = np.random.default_rng(3)
    for _ in range(50):
        q = rng.uniform(-math.pi, math.pi, 3) * [0.0, 1.0, 1.0]
        numeric = [
            (
                model.potential_energy_J(CONSERVATIVE, q + 1e-6 * e)
                - model.potential_energy_J(CONSERVATIVE, q - 1e-6 * e)
            )
            / 2e-6
            for e in np.eye(3)
        ]
        assert model.gravity_vector(P, q) == pytest.approx(numeric, abs=1e-6)
    assert model.gravity_vector(P, np.zeros(3))[0] == pytest.approx(-G * M_MOVING_kg)


def test_eq_5_and_appendix_jacobian_follow_the_dh_chain() -> None:
    p = dataclasses.replace(P, load_cell_y_m=0.03)  # exercise the l_cy terms too
    rng = np.random.default_rng(5)
    for _ in range(50):
        q = rng.uniform([0.0, -math.pi, -math.pi], [0.3, math.pi, math.pi])
        a10, a21, a32 = model.dh_transforms(p, q)
        world = a10 @ a21 @ a32 @ np.array([p.load_cell_x_m, -p.load_cell_y_m, 0.0, 1.0])
        x, z = model.load_cell_position_m(p, q)
        assert (world[0], world[1], world[2]) == pytest.approx((x, -p.link2_offset_m, z))
        jacobian = model.load_cell_jacobian(p, q)
        for j in range(3):
            e = np.eye(3)[j] * 1e-6
            xp, zp = model.load_cell_position_m(p, q + e)
            xm, zm = model.load_cell_position_m(p, q - e)
            assert jacobian[0, j] == pytest.approx((xp - xm) / 2e-6, abs=1e-6)
            assert jacobian[2, j] == pytest.approx((zp - zm) / 2e-6, abs=1e-6)


def test_belt_force_and_gait_phase_index() -> None:
    pressed = np.array([0.048 + 0.01, math.pi / 2, 0.0])  # 1 cm into the belt
    assert model.contact_force_N(P, pressed) == pytest.approx(50_000.0 * 0.01)
    assert model.contact_force_N(P, HANGING.q()) == 0.0
    assert model.gait_phase_index(500.0) == model.STANCE == 0
    assert model.gait_phase_index(0.0) == model.SWING == 1


def test_in_stance_the_foot_moves_with_the_belt_eq_18() -> None:
    # Thigh forward, knee a little flexed, the foot 5 mm into the belt; the carriage's own
    # weight keeps it pressed while the rotary stage pulls the thigh back.
    q1_m = 1.0 + 0.005 - 0.425 * math.sin(1.3) - 0.527 * math.sin(1.5)
    start = model.RobotState(q1_m, 1.3, 0.2, gait_phase_index=model.STANCE)
    states = run(P, start, (0.0, 2.0), 0.3)
    x0_m, _ = model.load_cell_position_m(P, start.q())
    for i, s in enumerate(states[1:], start=1):
        assert s.gait_phase_index == model.STANCE
        assert model.load_cell_horizontal_velocity_m_per_s(P, s.q(), s.q_rate()) == pytest.approx(
            -1.0, abs=1e-9
        )
        x_m, _ = model.load_cell_position_m(P, s.q())
        assert x_m - x0_m == pytest.approx(-1.0 * i * 1e-3, abs=1e-7)
    assert states[-1].q2_rad > start.q2_rad + 0.1  # the thigh swung back over the foot


def test_touchdown_switches_to_stance_with_the_constrained_knee_rate() -> None:
    states = run(P, dataclasses.replace(HANGING, q2_rad=1.45), (0.0, 0.0), 0.5)
    first = next(s for s in states if s.gait_phase_index == model.STANCE)
    assert first.q3_rate_rad_per_s == pytest.approx(
        model.knee_rate_in_stance_rad_per_s(P, first.q2_rad, first.q3_rad, first.q2_rate_rad_per_s)
    )
    assert model.contact_force_N(P, first.q()) > 0.0


def test_voltages_saturate_at_the_amplifier_limits() -> None:
    assert model.saturate_voltages(P, 100.0, -100.0) == (8.0, -10.0)
    assert model.saturate_voltages(P, -3.0, 4.0) == (-3.0, 4.0)
    assert model.actuator_inputs(P, 100.0, -100.0) == pytest.approx((482.0 * 8.0, -150.0))
    sim = model.TestRobotModel(P)
    start = dataclasses.replace(HANGING, q2_rate_rad_per_s=0.3)
    assert sim.step(start, (100.0, -100.0), 1e-3) == sim.step(start, (8.0, -10.0), 1e-3)
    assert sim.step(start, (100.0, -100.0), 1e-3) != sim.step(start, (7.9, -9.9), 1e-3)


def test_the_belt_pushes_the_foot_up_and_the_gear_viscosity_brakes_the_thigh() -> None:
    # Hanging pose: M(1,2) = M(1,3) = 0, so q1 and the leg decouple and each is by hand.
    pressed = dataclasses.replace(HANGING, q1_m=0.048 + 0.01)
    belt = dataclasses.replace(CONSERVATIVE, standoff_m=1.0)
    accelerations = model.joint_accelerations(belt, pressed, (U_HOLD_V, 0.0))
    assert accelerations == pytest.approx([-500.0 / M11_kg, 0.0, 0.0], abs=1e-9)
    # A swinging thigh, q2' = 1 rad/s: b_r q2' of eq. (8) brakes it; the centripetal
    # force (m_2 (l_2 + c_2) + m_3 (l_2 + c_3)) q2'^2 pulls the carriage down.
    swinging = dataclasses.replace(HANGING, q2_rate_rad_per_s=1.0)
    accelerations = model.joint_accelerations(P, swinging, (U_HOLD_V, 0.0))
    leg = model.mass_matrix(P, swinging.q())[1:, 1:]
    assert accelerations[1:] == pytest.approx(np.linalg.solve(leg, [-9.75, 0.0]))
    first_moment_kg_m = 8.57 * (0.425 - 0.339) + 2.33 * (0.425 + 0.320)
    assert accelerations[0] == pytest.approx(first_moment_kg_m / M11_kg)
