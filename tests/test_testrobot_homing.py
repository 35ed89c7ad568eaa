"""Homing the hip test robot (server/testrobot/homing.py) on its simulated backend.

The block alone, driven reading by reading: it finds each stage's zero on its switch
within one count, the knee's zero and the load cell's tare with the leg hanging, ends at
the start pose, and fails naming the switch when one is missing or stuck.
"""

from __future__ import annotations

import pytest

from drivers.backends import RobotSimSettings
from drivers.sim.testrobot.backend import START_STATE, SimulatedTestRobot
from drivers.sim.testrobot.sensors import SensorParams
from server.testrobot.homing import Homing, HomingStatus, HomingStep
from server.testrobot.sliding_mode import SlidingModeController, SlidingModeGains

START_POSE = (-0.0014, 1.19)
PERIOD_S = 0.001


def home(seed: int, drill: str = "none") -> tuple[SimulatedTestRobot, Homing, HomingStatus]:
    robot = SimulatedTestRobot(RobotSimSettings(seed=seed))
    robot.open()
    robot.inject(drill)
    homing = Homing(robot.layout, SlidingModeController(SlidingModeGains()), START_POSE)
    robot.set_amplifiers_enabled(True)
    status = HomingStatus.RUNNING
    for _ in range(120_000):
        u1_V, u2_V, status = homing.step(robot.read(), PERIOD_S)
        if status is not HomingStatus.RUNNING:
            break
        robot.command_voltages(u1_V, u2_V)
        robot.advance(PERIOD_S)
    robot.command_voltages(0.0, 0.0)
    robot.set_amplifiers_enabled(False)
    return robot, homing, status


@pytest.mark.parametrize("seed", [1, 5, 11])
def test_homing_finds_each_stage_zero_within_one_count(seed: int) -> None:
    robot, homing, status = home(seed)
    assert status is HomingStatus.DONE, homing.failure
    zero = homing.result
    assert zero is not None
    layout, sensors, state = robot.layout, robot.sensors, robot.state
    reading = robot.read()
    # the zero's own error: the estimate minus the truth, less the reading's quantisation
    for counts, offset, encoder, true in (
        (reading.vertical_counts, zero.vertical_offset_m, sensors.vertical, state.q1_m),
        (reading.rotary_counts, zero.rotary_offset_rad, sensors.rotary, state.q2_rad),
    ):
        estimate = counts * encoder.step + offset
        quantisation = (counts - encoder.true_counts(true)) * encoder.step
        assert abs(estimate - true - quantisation) <= encoder.step
    knee = reading.knee_counts * layout.knee_rad_per_count + zero.knee_offset_rad
    assert knee == pytest.approx(state.q3_rad, abs=layout.knee_rad_per_count)
    # the load cell's tare is its offset, the foot in the air
    assert zero.load_cell_tare_N == pytest.approx(SensorParams().load_cell_offset_N, abs=0.5)


def test_homing_ends_at_the_start_pose_with_the_foot_in_the_air() -> None:
    robot, homing, status = home(2)
    assert status is HomingStatus.DONE
    assert homing.step_name is HomingStep.DONE
    assert robot.state.q1_m == pytest.approx(START_POSE[0], abs=5e-4)
    assert robot.state.q2_rad == pytest.approx(START_POSE[1], abs=2e-3)
    assert robot.contact_force_N() == 0.0
    assert robot.read().limit_switches == 0


@pytest.mark.parametrize(
    ("drill", "step", "why"),
    [
        ("dead_upper_switch", "vertical seek", "the upper switch did not close within"),
        ("dead_rotary_switch", "rotary seek", "the rotary home switch did not close within"),
        ("stuck_upper_switch", "vertical back-off", "the upper switch stays closed"),
    ],
)
def test_homing_fails_when_a_switch_is_missing_or_stuck(drill: str, step: str, why: str) -> None:
    robot, homing, status = home(1, drill)
    assert status is HomingStatus.FAILED
    assert homing.failure.startswith(f"{step}: {why}")
    assert homing.result is None
    # it gave up within the stage's travel (search range) of where it started (an
    # incremental encoder cannot know where the end is), not somewhere beyond
    layout = robot.layout
    travel = layout.lower_switch_m - layout.upper_switch_m
    assert START_STATE.q1_m - robot.state.q1_m < 1.15 * travel
    assert robot.state.q2_rad - START_STATE.q2_rad < 1.25


def test_a_homing_that_outlasts_its_time_fails() -> None:
    robot = SimulatedTestRobot(RobotSimSettings())
    robot.open()
    homing = Homing(
        robot.layout, SlidingModeController(SlidingModeGains()), START_POSE, time_limit_s=1.0
    )
    status = HomingStatus.RUNNING
    ticks = 0
    while status is HomingStatus.RUNNING:
        u1_V, u2_V, status = homing.step(robot.read(), PERIOD_S)
        robot.command_voltages(u1_V, u2_V)
        robot.advance(PERIOD_S)
        ticks += 1
    assert status is HomingStatus.FAILED
    assert "homing took longer than 1 s" in homing.failure
    assert ticks == 1000  # the tick whose time passes 1 s
