"""The hip test robot's simulated sensors and backend (drivers/sim/testrobot/).

Encoders quantise to whole counts from where they were powered up, the switches close
at their positions, the load cell reads force plus offset plus seeded noise, the rates
are count differences over the tick, and the backend holds the robot with its servo off.
"""

from __future__ import annotations

import itertools
import math
import statistics

import pytest

from contract import testrobot as contract
from drivers.backends import RobotSimSettings, open_robot_backend
from drivers.interfaces import LOWER_SWITCH_BIT, ROTARY_HOME_SWITCH_BIT, UPPER_SWITCH_BIT
from drivers.sim.testrobot import params as robot_params
from drivers.sim.testrobot.backend import START_STATE, SimulatedTestRobot
from drivers.sim.testrobot.model import RobotState
from drivers.sim.testrobot.sensors import RobotSensors, SensorParams

PARAMS = robot_params.TestRobotParams()


def sensors(seed: int = 1, power_up: RobotState = START_STATE) -> RobotSensors:
    return RobotSensors(PARAMS, SensorParams(), power_up, seed)


def test_the_switch_bits_are_the_contracts() -> None:
    assert UPPER_SWITCH_BIT == contract.UPPER_LIMIT_SWITCH
    assert LOWER_SWITCH_BIT == contract.LOWER_LIMIT_SWITCH
    assert ROTARY_HOME_SWITCH_BIT == contract.ROTARY_LIMIT_SWITCH


def test_each_encoder_has_the_resolution_of_sec_2_2() -> None:
    layout = sensors().layout
    assert layout.vertical_m_per_count == pytest.approx(0.0254 * 0.5 / 4000)
    assert layout.rotary_rad_per_count == pytest.approx(2 * math.pi / (4000 * 80))
    assert layout.knee_rad_per_count == pytest.approx(2 * math.pi / 4000)
    assert layout.lower_switch_m - layout.upper_switch_m == pytest.approx(12 * 0.0254)


@pytest.mark.parametrize("joint", ["vertical", "rotary", "knee"])
def test_a_reading_is_a_whole_number_of_counts_that_steps_once_per_count(joint: str) -> None:
    s = sensors(seed=7)
    encoder = getattr(s, joint)
    start = {"vertical": START_STATE.q1_m, "rotary": START_STATE.q2_rad, "knee": 0.0}[joint]
    steps = []
    for i in range(400):
        position = start + i * encoder.step / 10.0  # ten positions a count
        count = encoder.counts(position)
        assert isinstance(count, int)
        assert count == math.floor(encoder.true_counts(position))
        steps.append(count)
    assert steps[-1] - steps[0] in (39, 40)  # 40 counts' worth of travel
    assert all(b - a in (0, 1) for a, b in itertools.pairwise(steps))


def test_the_counts_start_from_wherever_the_robot_was_powered_up() -> None:
    high = RobotState(q1_m=-0.05, q2_rad=1.2, q3_rad=0.3)
    low = RobotState(q1_m=0.1, q2_rad=1.8, q3_rad=0.0)
    for power_up in (high, low):
        reading = sensors(power_up=power_up).read(power_up, 0.0, 0)
        # the same reading in two places: the offset is unknown until homing
        assert (reading.vertical_counts, reading.rotary_counts, reading.knee_counts) == (0, 0, 0)


def test_the_switches_close_at_their_positions() -> None:
    s = sensors()
    layout = s.layout
    eps = 1e-6

    def bits(q1: float, q2: float) -> int:
        return s.switches(RobotState(q1, q2, 0.0))

    assert bits(layout.upper_switch_m + eps, math.pi / 2) == 0
    assert bits(layout.upper_switch_m - eps, math.pi / 2) == UPPER_SWITCH_BIT
    assert bits(layout.lower_switch_m - eps, math.pi / 2) == 0
    assert bits(layout.lower_switch_m + eps, math.pi / 2) == LOWER_SWITCH_BIT
    home = layout.rotary_home_switch_rad
    assert bits(0.0, home - eps) == 0
    assert bits(0.0, home + eps) == ROTARY_HOME_SWITCH_BIT
    # beyond the normative gait's thigh extension of 24 deg at 2 m/s
    assert home - math.pi / 2 > math.radians(30.0)


def test_the_load_cell_reads_force_plus_offset_plus_seeded_noise() -> None:
    a, b, c = sensors(seed=3), sensors(seed=3), sensors(seed=4)
    reads_a = [a.load_cell_N(200.0) for _ in range(2000)]
    assert reads_a == [b.load_cell_N(200.0) for _ in range(2000)]
    assert reads_a != [c.load_cell_N(200.0) for _ in range(2000)]
    p = SensorParams()
    assert statistics.fmean(reads_a) == pytest.approx(200.0 + p.load_cell_offset_N, abs=0.2)
    assert statistics.stdev(reads_a) == pytest.approx(p.load_cell_noise_N, rel=0.1)


def test_rates_are_count_differences_over_the_interval() -> None:
    s = sensors()
    first = s.read(START_STATE, 0.0, 0)
    moved = RobotState(START_STATE.q1_m + 0.001, START_STATE.q2_rad - 0.01, 0.02)
    second = s.read(moved, 0.0, 2_000_000)  # 2 ms later
    for counts, rate in (
        (second.vertical_counts - first.vertical_counts, second.vertical_counts_per_s),
        (second.rotary_counts - first.rotary_counts, second.rotary_counts_per_s),
        (second.knee_counts - first.knee_counts, second.knee_counts_per_s),
    ):
        assert rate == pytest.approx(counts / 0.002)
    assert second.vertical_counts_per_s > 0 > second.rotary_counts_per_s


def robot() -> SimulatedTestRobot:
    backend = open_robot_backend("sim", RobotSimSettings(seed=1))
    assert isinstance(backend, SimulatedTestRobot)
    backend.open()
    return backend


def test_servo_off_the_brake_and_the_worm_hold_the_robot_and_servo_on_it_falls() -> None:
    held = robot()
    for _ in range(2000):
        held.advance(0.001)
    assert held.state.q1_m == pytest.approx(START_STATE.q1_m, abs=1e-6)
    assert held.state.q2_rad == pytest.approx(START_STATE.q2_rad, abs=1e-4)
    free = robot()
    free.set_amplifiers_enabled(True)
    free.command_voltages(0.0, 0.0)
    for _ in range(100):
        free.advance(0.001)
    assert free.state.q1_m > START_STATE.q1_m + 0.005  # down, under gravity


def test_the_amplifiers_saturate_and_close_commands_zero() -> None:
    backend = robot()
    backend.command_voltages(20.0, -30.0)
    assert backend.commanded_V == (8.0, -10.0)
    backend.set_amplifiers_enabled(True)
    backend.close()
    assert backend.commanded_V == (0.0, 0.0)
    assert not backend.amplifiers_enabled
    with pytest.raises(RuntimeError, match="not open"):
        backend.read()


def test_the_drills_misbehave_as_hardware_does() -> None:
    backend = robot()
    with pytest.raises(ValueError, match="stuck_vertical_encoder"):
        backend.inject("gremlins")
    backend.inject("nan_load_cell")
    assert math.isnan(backend.read().load_cell_N)
    backend.inject("stuck_upper_switch")
    assert backend.read().limit_switches == UPPER_SWITCH_BIT
    assert math.isfinite(backend.read().load_cell_N)  # one drill at a time
    backend.inject("vertical_encoder_slip")
    assert backend.read().vertical_counts == -10_000
    backend.inject("stale_readings")
    stale = backend.read()
    backend.advance(0.01)
    assert backend.read() is stale
    assert backend.now_ns() - stale.time_ns == 10_000_000
    backend.inject("none")
    assert backend.read().time_ns == backend.now_ns()


def test_only_the_simulated_robot_exists() -> None:
    with pytest.raises(ValueError, match="has only 'sim'"):
        open_robot_backend("can", RobotSimSettings())
