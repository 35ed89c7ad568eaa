"""The hip test robot's loop body (server/testrobot/robot_loop.py), tick by tick.

Driven directly with SimulatedClock ticks on the simulated backend, no processes: start
refused until homed, E-STOP from every state writes zero on the next tick, each check
latches a fault whose tick writes zero, a walk in the air tracks the hip and thigh, and
a landing reaches its force peak. Also its settings, parameters and what it reports.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator

import numpy as np
import pytest

from contract.messages import Event
from contract.states import TESTROBOT_FAULT_CODES, EventKind, FaultCode, RigState
from contract.testrobot import RobotGeometry, RobotSample
from drivers.sim.testrobot.backend import SimulatedTestRobot
from server.clock import SimulatedClock, Tick
from server.rig_spec import RigSpec
from server.testrobot.robot_loop import NOT_HOMED, RobotLoop
from server.testrobot.robot_params import RobotParams, prepare_robot_change
from server.testrobot.settings import TestRobotSettings, TestRobotSettingsError


class Rig:
    """A loop body, its events and a clock that never runs out."""

    def __init__(self, params: RobotParams | None = None) -> None:
        self.events: list[Event] = []
        spec = RigSpec(rig_type="testrobot", params=params or RobotParams())
        self.loop = RobotLoop(spec, self.events.append)
        backend = self.loop.backend
        assert isinstance(backend, SimulatedTestRobot)
        self.robot = backend
        self._clock: Iterator[Tick] = iter(SimulatedClock(spec.period_s, 10_000.0))

    def state(self) -> RigState:
        """The loop's state now (a call, so that a type checker does not narrow it)."""
        return self.loop.state

    def homed(self) -> bool:
        return self.loop.homed

    def tick(self) -> RobotSample:
        return self.loop.tick(next(self._clock), 0.0)

    def run(self, seconds: float) -> list[RobotSample]:
        return [self.tick() for _ in range(round(seconds * 1000))]

    def until(self, done: Callable[[], bool], limit_s: float) -> list[RobotSample]:
        samples = []
        for _ in range(round(limit_s * 1000)):
            samples.append(self.tick())
            if done():
                return samples
        raise AssertionError(f"not within {limit_s} s: {self.events[-1].detail}")

    def command(self, name: str) -> None:
        result = self.loop.command(name, "test")
        assert result.ok, result.error

    def home(self) -> None:
        self.command("home")
        self.until(lambda: self.loop.state is not RigState.HOMING, 60.0)
        assert self.loop.state is RigState.IDLE, self.events[-1].detail
        assert self.loop.homed

    def wrote_zero(self, sample: RobotSample) -> bool:
        return (
            sample.vertical_voltage_V == sample.rotary_voltage_V == 0.0
            and self.robot.commanded_V == (0.0, 0.0)
            and not self.robot.amplifiers_enabled
        )


@pytest.fixture(scope="module")
def homed() -> Rig:
    """One homed robot that tests take turns with; each leaves it idle and homed."""
    rig = Rig()
    rig.home()
    return rig


def test_start_is_refused_until_the_robot_is_homed() -> None:
    rig = Rig()
    rig.run(0.01)
    result = rig.loop.command("start", "test")
    assert not result.ok
    assert result.error == NOT_HOMED
    assert "not homed" in result.error
    assert "home" in result.error
    assert rig.state() is RigState.IDLE
    assert rig.loop.ready().drivers_status == {"homed": "no"}
    assert rig.loop.status_changed() is None
    rig.home()
    assert rig.loop.status_changed() == ("drivers", "homed", "yes")
    assert rig.loop.status_changed() is None
    assert [e.detail.split(":")[0] for e in rig.events if e.kind is EventKind.STATE] == [
        "idle -> homing",
        "homing -> idle",
    ]


def test_a_homing_that_fails_latches_homing_failed_and_writes_zero() -> None:
    rig = Rig()
    rig.loop.inject("dead_upper_switch", "test")
    rig.command("home")
    samples = rig.until(lambda: rig.state() is not RigState.HOMING, 30.0)
    assert rig.state() is RigState.FAULT
    assert rig.loop.faults[0].startswith(f"{FaultCode.HOMING_FAILED}: vertical seek")
    assert rig.wrote_zero(samples[-1])
    assert not rig.homed()
    assert not rig.loop.command("start", "test").ok


def estop_writes_zero(rig: Rig) -> None:
    rig.command("estop")
    assert rig.state() is RigState.ESTOP
    assert rig.wrote_zero(rig.tick())
    assert rig.state() is RigState.ESTOP  # latched
    rig.command("reset")
    assert rig.state() is RigState.IDLE


def test_estop_from_every_state_writes_zero_on_the_next_tick(homed: Rig) -> None:
    rig = homed
    estop_writes_zero(rig)  # idle
    rig.command("home")
    rig.run(0.5)
    assert rig.state() is RigState.HOMING
    assert rig.robot.amplifiers_enabled
    estop_writes_zero(rig)  # homing
    assert not rig.homed()
    rig.home()
    rig.command("start")
    samples = rig.run(2.0)
    assert rig.state() is RigState.RUNNING
    assert samples[-1].vertical_voltage_V != 0.0
    estop_writes_zero(rig)  # running
    assert rig.homed()  # reset keeps the homing
    rig.command("start")
    rig.run(2.0)
    rig.command("stop")
    rig.run(0.2)
    assert rig.state() is RigState.STOPPING
    estop_writes_zero(rig)  # stopping
    rig.loop.inject("nan_load_cell", "test")
    rig.tick()
    assert rig.state() is RigState.FAULT
    estop_writes_zero(rig)  # fault
    assert rig.state() is RigState.IDLE
    assert rig.homed()


CHECKS = [
    ("nan_load_cell", FaultCode.NON_FINITE_SENSOR),
    ("stale_readings", FaultCode.STALE_SENSOR),
    ("stuck_upper_switch", FaultCode.LIMIT_SWITCH),
    ("vertical_encoder_slip", FaultCode.TRACKING_ERROR),
    ("load_cell_overload", FaultCode.GROUND_FORCE_LIMIT),
]
"""A drill for each of the robot's checks while it walks (homing's own: above)."""


def test_every_fault_code_of_the_robot_has_a_way_to_be_caused() -> None:
    caused = {code for _, code in CHECKS} | {FaultCode.HOMING_FAILED}
    assert caused >= TESTROBOT_FAULT_CODES


@pytest.mark.parametrize(("drill", "code"), CHECKS)
def test_each_check_latches_its_fault_and_that_tick_writes_zero(
    homed: Rig, drill: str, code: FaultCode
) -> None:
    rig = homed
    rig.command("start")
    rig.run(1.5)
    assert rig.state() is RigState.RUNNING
    rig.loop.inject(drill, "test")
    # a stale reading needs the stale limit to pass; every other faults on the next tick
    limit_ticks = 10 if drill == "stale_readings" else 1
    for _ in range(limit_ticks):
        sample = rig.tick()
        if rig.state() is RigState.FAULT:
            break
    assert rig.state() is RigState.FAULT
    assert rig.loop.faults[0].startswith(f"{code}: ")
    assert rig.wrote_zero(sample)
    faults = [e for e in rig.events if e.kind is EventKind.FAULT]
    assert faults[-1].detail == rig.loop.faults[0]
    assert faults[-1].seq == sample.seq
    rig.robot.inject("none")  # the drill ends, the fault stays
    assert rig.wrote_zero(rig.tick())
    assert rig.state() is RigState.FAULT
    assert not rig.loop.command("start", "test").ok
    rig.command("reset")
    assert rig.state() is RigState.IDLE
    assert rig.homed()
    assert not rig.loop.faults


def rmse(values: list[float]) -> float:
    return float(np.sqrt(np.mean(np.square(values))))


def test_a_walk_in_the_air_tracks_the_hip_within_1_mm_and_the_thigh_within_half_a_degree(
    homed: Rig,
) -> None:
    rig = homed
    rig.command("start")
    hip_m, thigh_rad, true_hip_m, true_thigh_rad, knee_rad = [], [], [], [], []
    for _ in range(10_000):
        state = rig.robot.state  # the tick reads the robot as it is now
        s = rig.tick()
        hip_m.append(s.carriage_ref_m - s.carriage_m)
        thigh_rad.append(s.thigh_angle_ref_rad - s.thigh_angle_rad)
        true_hip_m.append(s.carriage_ref_m - state.q1_m)
        true_thigh_rad.append(s.thigh_angle_ref_rad - state.q2_rad)
        knee_rad.append(state.q3_rad)
        assert not s.stance
    assert rig.state() is RigState.RUNNING
    assert rmse(hip_m) < 1e-3
    assert rmse(true_hip_m) < 1e-3
    assert rmse(thigh_rad) < math.radians(0.5)
    assert rmse(true_thigh_rad) < math.radians(0.5)
    assert max(knee_rad) > math.radians(15.0)  # the passive knee swings
    assert rig.robot.contact_force_N() == 0.0
    rig.command("stop")
    rig.until(lambda: rig.state() is RigState.IDLE, 10.0)
    assert rig.robot.state.q2_rad == pytest.approx(math.pi / 2, abs=0.01)  # hanging


def test_a_landing_reaches_its_force_peak_within_10_percent(homed: Rig) -> None:
    rig = homed
    # the operator lowers the carriage by hand first, as in sec. 6; the landing does the rest
    new = RobotParams(vertical_bias_m=0.06, force_peak_N=450.0)
    rig.loop.change_params(prepare_robot_change(RobotParams(), new, "test"))
    rig.command("start")
    rig.run(35.0)
    assert rig.state() is RigState.RUNNING
    walk = rig.loop.walk
    assert walk is not None
    assert walk.landing is not None
    peaks = walk.landing.stride_peaks_N[-3:]
    assert all(abs(peak - 450.0) < 45.0 for peak in peaks), peaks
    true_peak_N = 0.0
    for _ in range(1300):  # one more stride, the belt's true force
        rig.tick()
        true_peak_N = max(true_peak_N, rig.robot.contact_force_N())
    assert abs(true_peak_N - 450.0) < 45.0
    rig.command("stop")
    rig.until(lambda: rig.state() is RigState.IDLE, 10.0)
    assert rig.robot.contact_force_N() == 0.0  # lifted off the belt
    rig.loop.change_params(prepare_robot_change(new, RobotParams(), "test"))
    rig.run(5.0)  # the bias slews back


def test_parameter_changes_are_events_and_the_bias_is_slewed() -> None:
    rig = Rig()
    old = RobotParams()
    new = RobotParams(vertical_bias_m=0.02, treadmill_speed_m_s=0.8, gait_speed_m_s=1.2)
    change = prepare_robot_change(old, new, "op")
    assert change.references is not None
    assert change.references.speed_m_s == 1.2
    assert prepare_robot_change(old, RobotParams(force_peak_N=100.0), "op").references is None
    rig.loop.change_params(change)
    event = rig.events[-1]
    assert event.kind is EventKind.PARAM
    assert event.who == "op"
    assert event.new == {"gait_speed_m_s": 1.2, "vertical_bias_m": 0.02, "treadmill_speed_m_s": 0.8}
    rig.run(0.5)
    assert rig.robot.treadmill_speed_m_s == 0.8  # written by a tick, not by the set
    assert rig.loop.applied["vertical_bias_m"] == pytest.approx(0.01)  # 20 mm/s
    rig.run(0.6)
    assert rig.loop.applied["vertical_bias_m"] == 0.02


def test_ready_describes_the_robot_and_refuses_what_it_has_not() -> None:
    rig = Rig()
    report = rig.loop.ready()
    assert report.drivers == "simulated"
    assert report.design is None
    assert report.faults is not None
    assert "stuck_upper_switch" in report.faults
    geometry = report.devices["geometry"]
    assert isinstance(geometry, RobotGeometry)
    assert geometry.carriage_travel_m == pytest.approx((-0.1, -0.1 + 12 * 0.0254))
    assert geometry.shank_length_m == pytest.approx(0.527)
    for name in ("calibrate", "confirm", "dance"):
        assert not rig.loop.command(name, "test").ok
    assert not rig.loop.experiment("ankle_steps", None, "test").ok
    with pytest.raises(ValueError, match="fault must be one of"):
        rig.loop.inject("gremlins")
    assert not rig.loop.command("stop", "test").ok
    rig.command("marker")
    assert rig.events[-1].kind is EventKind.MARKER
    rig.loop.close()
    assert rig.robot.commanded_V == (0.0, 0.0)


def test_settings_decode_from_toml_and_name_a_bad_field() -> None:
    assert TestRobotSettings.from_toml({}) == TestRobotSettings()
    settings = TestRobotSettings.from_toml({"seed": 3, "ground_force_limit_N": 800})
    assert settings.seed == 3
    assert settings.ground_force_limit_N == 800.0
    with pytest.raises(TestRobotSettingsError, match=r"\[testrobot\] sead: is not a setting"):
        TestRobotSettings.from_toml({"sead": 3})
    with pytest.raises(TestRobotSettingsError, match="tracking_error_limit_m: must be a number"):
        TestRobotSettings.from_toml({"tracking_error_limit_m": "big"})
    with pytest.raises(TestRobotSettingsError, match="stale_after_s: must be a positive"):
        TestRobotSettings.from_toml({"stale_after_s": -1.0})
    with pytest.raises(TestRobotSettingsError, match="seed: must be an integer"):
        TestRobotSettings.from_toml({"seed": 1.5})
    assert TestRobotSettings.from_toml({"prosthesis": "biarticular"}).prosthesis == "biarticular"
    with pytest.raises(TestRobotSettingsError, match="'peg' is not one of none, biarticular"):
        TestRobotSettings.from_toml({"prosthesis": "peg"})


def test_a_new_treadmill_speed_goes_out_with_the_next_ticks_write() -> None:
    """A parameter set between ticks writes nothing itself: the tick's one write does."""
    rig = Rig()
    rig.tick()
    before = rig.robot.treadmill_speed_m_s
    new = RobotParams(treadmill_speed_m_s=before + 0.2)
    rig.loop.change_params(prepare_robot_change(RobotParams(), new, "test"))
    assert rig.robot.treadmill_speed_m_s == before
    rig.tick()
    assert rig.robot.treadmill_speed_m_s == pytest.approx(before + 0.2)
