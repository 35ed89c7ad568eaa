"""The test robot carrying the biarticular prosthesis, live: its loop body tick by tick.

`RobotLoop` with `[testrobot] prosthesis = "biarticular"` on the simulated robot with the
prosthesis, driven with SimulatedClock ticks, no processes: it homes, starts, lands and
walks; the prosthesis's phase estimator finds every stride, its ankle torque tracks the
reference as in the offline run at the same kappa, a kappa change is slewed and moves
the cable's share, E-STOP and a prosthesis fault zero both voltages and both currents.
Then a real server process on examples/testrobot-prosthesis.toml: kappa over the bus
is applied and range-checked, and the robot without the prosthesis refuses it.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Iterator
from pathlib import Path

import msgspec
import numpy as np
import pytest

from contract.messages import Event, Status
from contract.rig_types import decode_samples
from contract.states import FaultCode, RigState
from contract.testrobot import RobotSample
from drivers.sim.testrobot.prosthesis_backend import SimulatedRobotWithProsthesis
from server.clock import SimulatedClock, Tick
from server.rig_spec import RigSpec
from server.testrobot.prosthesis_run import ProsthesisRunConfig, run_prosthesis_on_robot
from server.testrobot.rig_type import TESTROBOT_RIG_TYPE
from server.testrobot.robot_loop import RobotLoop
from server.testrobot.robot_params import RobotParams, prepare_robot_change
from server.testrobot.settings import TestRobotSettings
from tests.bus_helpers import Collector, running_server

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "testrobot-prosthesis.toml"
WALK_S = 15.0
KAPPA = 0.3
FORCE_PEAK_N = 450.0
TRACKING_FACTOR = 2.0
"""The live ankle torque's RMSE may be at most this times the offline run's."""
COLD_DESIGN = pytest.mark.timeout(400)
"""For a test that designs the controllers on a cold cache (the first of a run, and the
offline run, which keeps no cache): over a minute on a loaded machine."""


class Rig:
    """A loop body with the prosthesis, its events and a clock that never runs out."""

    def __init__(self) -> None:
        self.events: list[Event] = []
        spec = RigSpec(
            rig_type="testrobot",
            params=RobotParams(force_peak_N=FORCE_PEAK_N, kappa=KAPPA),
            rig_settings=TestRobotSettings(prosthesis="biarticular"),
        )
        self.loop = RobotLoop(spec, self.events.append)
        backend = self.loop.backend
        assert isinstance(backend, SimulatedRobotWithProsthesis)
        self.robot = backend
        self._clock: Iterator[Tick] = iter(SimulatedClock(spec.period_s, 10_000.0))

    def state(self) -> RigState:
        return self.loop.state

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

    def home_and_start(self) -> list[RobotSample]:
        """Home, start; the samples from start until the prosthesis drives."""
        self.command("home")
        self.until(lambda: self.loop.state is not RigState.HOMING, 60.0)
        assert self.loop.state is RigState.IDLE, self.events[-1].detail
        self.command("start")
        pros = self.loop.prosthesis
        assert pros is not None
        return self.until(lambda: pros.driving, 20.0)

    def wrote_zero(self, sample: RobotSample) -> bool:
        return (
            sample.vertical_voltage_V == sample.rotary_voltage_V == 0.0
            and sample.prosthesis_current_A == sample.bowden_current_A == 0.0
            and self.robot.commanded_V == (0.0, 0.0)
            and self.robot.commanded_A == (0.0, 0.0)
            and not self.robot.amplifiers_enabled
        )


class Walked:
    """One rig walked: before the prosthesis drove, and `WALK_S` seconds after start."""

    def __init__(self) -> None:
        self.rig = Rig()
        self.landing = self.rig.home_and_start()
        self.samples = self.landing + self.rig.run(WALK_S - len(self.landing) / 1000.0)
        assert self.rig.state() is RigState.RUNNING, self.rig.events[-1].detail


@pytest.fixture(scope="module")
def walked() -> Walked:
    return Walked()


def stride_bounds(samples: list[RobotSample]) -> list[int]:
    """Indices of the detected touchdowns."""
    return [i for i, s in enumerate(samples) if s.touchdown]


def rms(values: list[float]) -> float:
    return math.sqrt(sum(v * v for v in values) / len(values))


@COLD_DESIGN
def test_the_prosthesis_waits_for_the_landing_then_finds_every_stride(walked: Walked) -> None:
    landing, samples = walked.landing, walked.samples
    # until a stride's peak reaches half the target, no current and no phase
    assert all(s.prosthesis_current_A == s.bowden_current_A == 0.0 for s in landing[:-1])
    assert not any(s.touchdown for s in landing[:-1])
    assert max(s.ground_force_N for s in landing) >= 0.5 * FORCE_PEAK_N
    # after: one touchdown a stride of the robot's references, each early in stance
    after = samples[len(landing) :]
    touchdowns = stride_bounds(after)
    stride_s = walked.rig.loop.references.stride_time_s
    walking_s = len(after) / 1000.0
    assert len(touchdowns) >= math.floor(walking_s / stride_s) - 1 >= 6
    gaps_s = np.diff(touchdowns) / 1000.0
    assert np.all(np.abs(gaps_s - stride_s) < 0.1 * stride_s)
    for i in touchdowns:  # the gyro finds it as the shank swings in, before heel strike
        assert any(s.stance for s in after[i : i + 150]) or i + 150 > len(after), i
        assert after[i].gait_phase > 0.9 or after[i].gait_phase < 0.15
    # both actuators drive, within the drives' limits, and the knee takes the cable's torque
    assert max(abs(s.prosthesis_current_A) for s in after) > 1.0
    assert max(s.bowden_current_A for s in after) > 0.5
    assert max(s.knee_torque_Nm for s in after) > 1.0
    assert all(s.kappa == pytest.approx(KAPPA) for s in after)


@COLD_DESIGN
def test_the_ankle_tracks_its_reference_as_in_the_offline_run(walked: Walked) -> None:
    after = walked.samples[len(walked.landing) :]
    touchdowns = stride_bounds(after)
    # the complete strides after the first, as the offline metrics evaluate theirs
    evaluated = after[touchdowns[1] : touchdowns[-1]]
    live_rmse = rms([s.ankle_torque_Nm - s.ankle_torque_ref_Nm for s in evaluated])
    offline = run_prosthesis_on_robot(
        ProsthesisRunConfig(duration_s=12.0, force_peak_N=FORCE_PEAK_N, kappa=KAPPA)
    ).prosthesis.summary
    assert offline.ankle_torque_rmse_Nm is not None
    assert live_rmse < TRACKING_FACTOR * offline.ankle_torque_rmse_Nm
    # the same user's reference: a stride's peak M_ref within a tenth of the offline one
    peak = max(s.ankle_torque_ref_Nm for s in evaluated)
    assert peak == pytest.approx(offline.ankle_torque_peak_Nm, rel=0.1)


def cable_share(samples: list[RobotSample], r_ankle_m: float) -> float:
    """r_ankle F_B over M_ankle, summed over the stance ticks."""
    stance = [s for s in samples if s.stance and s.ankle_torque_Nm > 5.0]
    return sum(r_ankle_m * s.bowden_force_N for s in stance) / sum(
        s.ankle_torque_Nm for s in stance
    )


def test_a_kappa_change_is_slewed_and_moves_the_cable_share(walked: Walked) -> None:
    rig = walked.rig
    r_ankle_m = rig.robot.bowden.ankle_lever_arm_m
    stride_ticks = round(rig.loop.references.stride_time_s * 1000)
    before = cable_share(walked.samples[-2 * stride_ticks :], r_ankle_m)
    current = RobotParams(force_peak_N=FORCE_PEAK_N, kappa=KAPPA)
    new = RobotParams(force_peak_N=FORCE_PEAK_N, kappa=0.8)
    rig.loop.change_params(prepare_robot_change(current, new, "test"))
    assert rig.loop.target["kappa"] == 0.8
    ramp = rig.run(1.2)
    kappas = [s.kappa for s in ramp]
    assert kappas[0] == pytest.approx(KAPPA + 0.5e-3)  # 0.5 per second, eq. (25)-(26)
    assert all(b >= a for a, b in itertools.pairwise(kappas))
    assert kappas[-1] == pytest.approx(0.8)
    after = cable_share(rig.run(2.0 * stride_ticks / 1000.0), r_ankle_m)
    assert after > before + 0.2
    assert rig.state() is RigState.RUNNING


def test_estop_writes_zero_volts_and_zero_current_on_the_next_tick() -> None:
    rig = Rig()
    rig.home_and_start()
    walking = rig.run(1.5)
    assert any(s.prosthesis_current_A != 0.0 for s in walking)
    rig.command("estop")
    assert rig.wrote_zero(rig.tick())
    assert all(rig.wrote_zero(s) for s in rig.run(0.1))
    assert rig.state() is RigState.ESTOP
    assert not rig.loop.command("start", "test").ok  # latched until reset


@pytest.mark.parametrize(
    ("drill", "code"),
    [
        ("bowden_drive_silent", FaultCode.DRIVER_NOT_ANSWERING),
        ("cable_overload", FaultCode.CABLE_FORCE_LIMIT),
    ],
)
def test_a_prosthesis_fault_latches_the_whole_rig(drill: str, code: FaultCode) -> None:
    rig = Rig()
    rig.home_and_start()
    rig.run(0.5)
    rig.loop.inject(drill, "test")
    sample = rig.tick()
    assert rig.state() is RigState.FAULT
    assert rig.loop.faults[0].startswith(f"{code}: ")
    assert rig.wrote_zero(sample)
    assert all(rig.wrote_zero(s) for s in rig.run(0.2))
    rig.command("reset")
    assert rig.state() is RigState.IDLE
    assert rig.loop.homed  # reset keeps the homing


def test_the_description_carries_the_prosthesis_geometry_and_plots() -> None:
    rig = Rig()
    spec = RigSpec(
        rig_type="testrobot",
        params=RobotParams(force_peak_N=FORCE_PEAK_N),
        rig_settings=TestRobotSettings(prosthesis="biarticular"),
    )
    description = TESTROBOT_RIG_TYPE.describe(spec, rig.loop.ready())
    assert description.robot is not None
    foot = rig.robot.foot
    assert description.robot.shank_length_m == pytest.approx(
        foot.ankle_from_knee_m + foot.ankle_height_m
    )
    assert description.robot.ankle_height_m == foot.ankle_height_m
    assert description.geometry.ankle_lever_arm_m == rig.robot.bowden.ankle_lever_arm_m
    assert description.geometry.segments.shank_length_m == foot.ankle_from_knee_m
    titles = [group.title for group in description.plots]
    assert titles[:2] == ["Vertical stage", "Thigh angle"]
    assert {"Ankle torque", "Bowden force", "Knee torque"} <= set(titles)
    # without the prosthesis: the robot's plots only, and its samples carry zeros
    plain = TESTROBOT_RIG_TYPE.describe(RigSpec(rig_type="testrobot", params=RobotParams()), None)
    assert "Ankle torque" not in [group.title for group in plain.plots]
    bare = RobotLoop(RigSpec(rig_type="testrobot", params=RobotParams()), lambda event: None)
    sample = bare.tick(next(iter(SimulatedClock(0.001, 1.0))), 0.0)
    assert bare.prosthesis is None
    assert sample.kappa == sample.ankle_torque_Nm == sample.bowden_current_A == 0.0


def test_a_start_value_of_the_landing_target_in_the_air_is_refused_naming_it() -> None:
    spec = RigSpec(
        rig_type="testrobot",
        params=RobotParams(force_peak_N=0.0),
        rig_settings=TestRobotSettings(prosthesis="biarticular"),
    )
    with pytest.raises(ValueError, match=r"force_peak_N: 0\.0 is outside \[300, 800\]"):
        RobotLoop(spec, lambda event: None)


# --- end to end --------------------------------------------------------------------------


def _latest(statuses: Collector) -> Status:
    return msgspec.convert(statuses.snapshot()[-1], Status)


class _Telemetry:
    def __init__(self) -> None:
        self.samples: list[RobotSample] = []

    def add(self, sample: object) -> None:
        payload = sample.payload.to_bytes()  # type: ignore[attr-defined]
        self.samples.extend(decode_samples(payload, "testrobot"))


def test_kappa_over_the_bus_is_applied_and_range_checked() -> None:
    statuses = Collector()
    telemetry = _Telemetry()
    with running_server("testrobot", "--config", str(EXAMPLE)) as client:
        keys = client.keys
        client.session.declare_subscriber(keys.status, statuses.add_json)
        client.session.declare_subscriber(keys.telemetry_batch, telemetry.add)
        ok, description = client.get(keys.description)
        assert ok
        assert isinstance(description, dict)
        assert description["geometry"]["ankle_lever_arm_m"] == pytest.approx(0.15)
        client.wait_for(statuses.snapshot)
        assert {"kappa", "ankle_stiffness_Nm_per_rad_kg"} <= set(_latest(statuses).params)

        ok, refusal = client.get(keys.params, {"kappa": 1.5})
        assert not ok
        assert isinstance(refusal, dict)
        assert "kappa" in refusal["fields"]
        assert "outside [0, 1]" in str(refusal["fields"]["kappa"])
        ok, reply = client.get(keys.params, {"kappa": 0.5})
        assert ok
        assert isinstance(reply, dict)
        assert reply["kappa"]["value"] == pytest.approx(0.5)
        # slewed in the loop (2 s across the range): applied in the telemetry
        client.wait_for(lambda: bool(telemetry.samples) and telemetry.samples[-1].kappa == 0.5)
        assert _latest(statuses).state == "idle"


def test_the_robot_without_the_prosthesis_refuses_kappa() -> None:
    with running_server("testrobot", "--config", str(ROOT / "examples" / "testrobot.toml")) as c:
        ok, refusal = c.get(c.keys.params, {"kappa": 0.5})
        assert not ok
        assert isinstance(refusal, dict)
        assert "is not a parameter" in str(refusal["fields"]["kappa"])
