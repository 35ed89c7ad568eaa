"""The biarticular prosthesis on the hip test robot: the coupled plant, the run, the CLI.

The plant by itself (its robot part against model.py's equations, the cable's knee
torque, the shank IMU's sign), then closed-loop runs of both control systems against
the bypass rig at the same speed, kappa and user mass, and `biartic simulate --rig-type
testrobot --prosthesis biarticular`.
"""

from __future__ import annotations

import json
import math
import random

import pytest

from biartic.cli import main
from drivers.params.shank_imu import ShankImuParams
from drivers.sim.testrobot import params as robot_params
from drivers.sim.testrobot.coupled import RobotWithProsthesis
from drivers.sim.testrobot.model import RobotState, joint_accelerations
from drivers.sim.testrobot.prosthesis import ProsthesisOnRobotParams, robot_with_prosthesis
from drivers.sim.testrobot.prosthesis_rig import RobotShankImu
from server.simulate import SimulationConfig, run_simulation
from server.testrobot.prosthesis_metrics import knee_summary
from server.testrobot.prosthesis_run import (
    ProsthesisRunConfig,
    ProsthesisRunResult,
    run_prosthesis_on_robot,
)

DURATION_S = 12.0
IN_THE_AIR = robot_params.TestRobotParams(standoff_m=5.0)
"""A belt far below the foot: the leg swings free."""
ANKLE_TRACKING_FACTOR = 1.5
"""How much worse than the bypass rig's the ankle torque tracks on the robot, at most: the
requirement. Measured 1.48 here (1.64 against 1.11 Nm); the straight stance knee still
slaps the foot at heel strike (docs/testrobot.md, "The biarticular prosthesis on the
robot")."""


def swinging(q2_rate_rad_per_s: float = -0.5, q3_rate_rad_per_s: float = 0.8) -> RobotState:
    return RobotState(0.02, 1.9, 0.3, 0.1, q2_rate_rad_per_s, q3_rate_rad_per_s)


# --- the coupled plant --------------------------------------------------------------------


def test_in_the_air_the_robot_part_is_eq_13_with_the_prosthesis_as_link_3() -> None:
    prosthesis = ProsthesisOnRobotParams()
    plant = RobotWithProsthesis(IN_THE_AIR, prosthesis)
    state = swinging()
    plant.place(state, 0.0)  # spring unloaded, cable slack: no torque at the ankle
    plant.step((0.3, 2.0), 0.0, 0.0, plant.max_substep_s)
    expected = joint_accelerations(robot_with_prosthesis(IN_THE_AIR, prosthesis), state, (0.3, 2.0))
    assert plant.q_acceleration == pytest.approx(tuple(expected), rel=1e-9)


def test_the_prosthesis_replaces_link_3_with_its_shank_and_foot() -> None:
    p = ProsthesisOnRobotParams()
    robot = robot_with_prosthesis(robot_params.TestRobotParams(), p)
    assert robot.shank_mass_kg == pytest.approx(p.shank_mass_kg + p.foot_mass_kg)
    assert p.shank_com_m < robot.shank_com_m < p.ankle_from_knee_m  # the foot pulls it down
    assert robot.shank_com_m + robot.load_cell_x_m == pytest.approx(p.ankle_from_knee_m)
    assert p.sole_from_knee_m == pytest.approx(robot_params.TestRobotParams().shank_length_m)


def knee_after(cable_slack_m: float) -> float:
    """q3 after 50 ms of a hanging leg held still, with the cable this slack (negative:
    stretched, so it pulls)."""
    plant = RobotWithProsthesis(IN_THE_AIR, ProsthesisOnRobotParams())
    plant.place(RobotState(0.02, math.pi / 2.0, 0.05), 0.0, cable_slack_m)
    for _ in range(50):
        plant.step((-0.655, 0.0), 0.0, 0.0, 0.001)
    return plant.q3_rad


def test_the_cable_flexes_the_knee_and_a_slack_cable_does_nothing() -> None:
    slack, taut = knee_after(0.005), knee_after(-0.02)
    assert taut > slack + math.radians(0.5)  # r_knee F_B flexes q3
    plant = RobotWithProsthesis(IN_THE_AIR, ProsthesisOnRobotParams())
    plant.place(RobotState(0.02, math.pi / 2.0, 0.05), 0.0, -0.02)
    assert plant.cable_knee_torque_Nm == 0.0  # before the first step nothing is computed
    plant.step((-0.655, 0.0), 0.0, 0.0, 0.001)
    assert plant.cable_knee_torque_Nm > 5.0


def test_the_belt_carries_a_foot_pressed_into_it() -> None:
    robot = robot_params.TestRobotParams()
    plant = RobotWithProsthesis(robot, ProsthesisOnRobotParams())
    # the straight leg hanging, the flat sole 5 mm into the belt
    sole_m = ProsthesisOnRobotParams().sole_from_knee_m
    q1 = robot.standoff_m - robot.thigh_length_m - sole_m + 0.005
    plant.place(RobotState(q1, math.pi / 2.0, 0.0), 0.0)
    (heel_x, heel_z), (toe_x, toe_z) = plant.foot_points_m()
    assert heel_z == pytest.approx(toe_z) == pytest.approx(robot.standoff_m + 0.005)
    assert toe_x - heel_x == pytest.approx(0.21)
    plant.step((0.0, 0.0), 0.0, 0.0, 0.001)
    assert plant.heel_force_N > 0.0
    assert plant.toe_force_N > 0.0
    assert plant.robot_state.gait_phase_index == 0  # STANCE


def test_the_shank_gyro_reads_q2_rate_plus_q3_rate_negative_as_the_foot_swings_forward() -> None:
    quiet = ShankImuParams(gyro_noise_rad_s=0.0, gyro_bias_max_rad_s=0.0, accel_noise_m_s2=0.0)
    imu = RobotShankImu(quiet, random.Random(1))
    plant = RobotWithProsthesis(IN_THE_AIR, ProsthesisOnRobotParams())
    plant.place(swinging(q2_rate_rad_per_s=-2.0, q3_rate_rad_per_s=-1.5), 0.0)
    imu.sample(plant, 0)
    assert imu.read().angular_velocity_rad_s == pytest.approx(-3.5)  # the swing lobe's sign
    plant.place(RobotState(0.02, math.pi / 2.0, 0.0), 0.0)  # hanging still
    imu.sample(plant, 0)
    assert imu.read().accel_along_shank_m_s2 == pytest.approx(9.81)
    assert imu.read().accel_forward_m_s2 == pytest.approx(0.0, abs=1e-12)


# --- closed loop ------------------------------------------------------------------------


@pytest.fixture(scope="module")
def walks() -> dict[float, ProsthesisRunResult]:
    return {
        kappa: run_prosthesis_on_robot(ProsthesisRunConfig(kappa=kappa, duration_s=DURATION_S))
        for kappa in (0.0, 0.3, 1.0)
    }


def knee(result: ProsthesisRunResult, name: str) -> float:
    value = knee_summary(result.knee)[name]
    assert value is not None
    return value


def test_every_stride_on_the_robot_is_detected(walks: dict[float, ProsthesisRunResult]) -> None:
    metrics = walks[0.3].prosthesis
    assert metrics.truth is not None
    s, touchdowns = metrics.summary, metrics.truth.touchdowns
    assert s.strides >= 4
    assert s.detected_touchdowns == touchdowns.true_strides == s.strides + 1
    assert touchdowns.missed_touchdowns_vs_true == touchdowns.extra_touchdowns_vs_true == 0
    offset = touchdowns.touchdown_offset_vs_true_ms_mean
    assert offset is not None
    assert abs(offset) < 100.0


def test_the_ankle_tracks_on_the_robot_within_a_factor_of_the_bypass_rig(
    walks: dict[float, ProsthesisRunResult],
) -> None:
    robot = walks[0.3]
    c = robot.config
    bypass = run_simulation(
        SimulationConfig(
            speed_m_s=c.speed_m_s, kappa=c.kappa, mass_kg=c.user_mass_kg, duration_s=DURATION_S
        )
    ).metrics.summary
    robot_rmse = robot.prosthesis.summary.ankle_torque_rmse_Nm
    assert bypass.ankle_torque_rmse_Nm is not None
    assert robot_rmse is not None
    assert robot_rmse < ANKLE_TRACKING_FACTOR * bypass.ankle_torque_rmse_Nm
    # and the reference is the one of the same user: peaks within a tenth
    assert robot.prosthesis.summary.ankle_torque_peak_Nm == pytest.approx(
        bypass.ankle_torque_peak_Nm, rel=0.1
    )


def test_the_cable_flexes_the_knee_more_as_kappa_grows(
    walks: dict[float, ProsthesisRunResult],
) -> None:
    none, full = walks[0.0], walks[1.0]
    cable_none, cable_full = none.prosthesis.summary, full.prosthesis.summary
    assert cable_none.bowden_force_peak_N == 0.0
    assert cable_full.bowden_force_peak_N is not None
    assert cable_full.bowden_force_peak_N > 100.0
    # r_knee F_B flexes the knee at push-off, so it leaves the belt and swings more flexed
    assert knee(full, "knee_stance_max_deg") > knee(none, "knee_stance_max_deg") + 0.5
    assert knee(full, "knee_swing_max_deg") > knee(none, "knee_swing_max_deg") + 1.0
    # the slack cable of swing leaves the knee's swing torque small either way
    assert cable_full.swing_knee_torque_max_Nm is not None
    assert cable_full.swing_knee_torque_max_Nm < 4.0  # the paper's bypass rig: under 4 Nm


def test_the_robot_tracks_its_references_with_the_prosthesis(
    walks: dict[float, ProsthesisRunResult],
) -> None:
    m = walks[0.3].robot
    assert m.hip_vertical_rmse_mm < 1.0
    assert m.thigh_angle_rmse_deg < 0.5
    assert m.ground_force_peak_N == pytest.approx(450.0, rel=0.15)
    assert m.vertical_voltage_max_V < 8.0
    assert m.rotary_voltage_max_V < 10.0


# --- the command line ---------------------------------------------------------------------

ROBOT_KEYS = {
    "hip_vertical_rmse_mm", "hip_vertical_rmse_mm_stance", "thigh_angle_rmse_deg",
    "thigh_angle_rmse_deg_stance", "knee_angle_min_deg", "knee_angle_max_deg",
    "ground_force_peak_N", "vertical_voltage_max_V", "rotary_voltage_max_V", "realtime_factor",
}  # fmt: skip
STRIDE_KEYS = {
    "strides", "stride_time_s", "ankle_torque_peak_Nm", "ankle_torque_rmse_Nm",
    "prosthesis_torque_rmse_Nm", "bowden_force_peak_N", "bowden_force_rmse_N",
    "swing_knee_torque_max_Nm", "swing_knee_torque_rms_Nm", "detected_touchdowns",
    "true_strides", "per_stride", "phase_bins",
}  # fmt: skip
KNEE_KEYS = {
    "knee_stance_min_deg", "knee_stance_max_deg", "knee_stance_flexion_peak_deg",
    "knee_swing_min_deg", "knee_swing_max_deg", "knee_per_stride",
}  # fmt: skip


def test_cli_json_has_both_systems_metrics_and_the_knee(
    capsys: pytest.CaptureFixture[str],
) -> None:
    argv = ["simulate", "--rig-type", "testrobot", "--prosthesis", "biarticular"]
    assert main([*argv, "--kappa", "0.6", "--duration", "8", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out) >= ROBOT_KEYS | STRIDE_KEYS | KNEE_KEYS | {"config"}
    assert out["config"]["prosthesis"] == "biarticular"
    assert out["config"]["kappa"] == 0.6
    assert out["config"]["user_mass_kg"] == pytest.approx(450.0 / 9.81)
    assert out["strides"] > 0
    assert len(out["knee_per_stride"]) > 0


@pytest.mark.parametrize(
    ("argv", "named"),
    [
        (["--rig-type", "testrobot", "--kappa", "0.5"], "--kappa: not with --rig-type testrobot"),
        (["--prosthesis", "biarticular"], "--prosthesis: only with --rig-type testrobot"),
        (["--rig-type", "testrobot", "--prosthesis", "ankle"], "--prosthesis: invalid choice"),
        (
            ["--rig-type", "testrobot", "--prosthesis", "biarticular", "--kappa", "1.5"],
            "--kappa: 1.5 is not within [0, 1]",
        ),
        (
            ["--rig-type", "testrobot", "--prosthesis", "biarticular", "--force-peak", "0"],
            "--force-peak: 0 is not within [300, 1500] (the prosthesis walks on the belt)",
        ),
        (
            ["--rig-type", "testrobot", "--prosthesis", "biarticular", "--mass", "70"],
            "--mass: not with --rig-type testrobot; the reference's user mass",
        ),
        (
            ["--rig-type", "testrobot", "--prosthesis", "biarticular", "--mismatch", "0.1"],
            "--mismatch: not with --rig-type testrobot",
        ),
    ],
)
def test_cli_refuses_bad_prosthesis_options_naming_them(
    argv: list[str], named: str, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["simulate", *argv]) == 2
    assert named in capsys.readouterr().err
