"""Calibration: the offsets from a run of readings, the file, and the command on the
simulated rig, whose gyroscope has a real bias (drivers/sim/devices.py).

The math is checked on runs made here with known offsets and noise; the command runs
in a RigLoop ticked in this process, as the loop process would tick it. The CAN rig's
calibration (file next to the config, start refused until calibrated) is in
test_can_calibration.py.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from contract.messages import Event
from contract.requests import CalibrateCommand, decode_command
from contract.states import RigState
from drivers.calibration_file import CalibrationFile, CalibrationFileError, calibration_path
from drivers.interfaces import Calibration, CalibrationOffsets
from drivers.params.ankle_prosthesis import AnkleProsthesisParams
from drivers.sim.backend import SimulatedBackend
from server.calibration import (
    CalibrationLimits,
    CalibrationRefusedError,
    CalibrationRun,
    RawRun,
    gyro_bias_rad_s,
    load_cell_tare_N,
    motor_zero_rad,
    offsets_from_run,
    pose_offset_rad,
)
from server.clock import Tick
from server.rig_loop import RigLoop
from server.rig_spec import RigSpec
from server.sensing import SensorFrame

PERIOD_S = 0.001
TICKS = 500
ANKLE = AnkleProsthesisParams()
Q = ANKLE.gear_ratio_rad_per_rad
K = ANKLE.spring_stiffness_Nm_per_rad
TRUE = CalibrationOffsets(
    load_cell_N=3.2,
    gyro_bias_rad_s=0.015,
    prosthesis_motor_rad=0.0,  # set below: where the spring is unloaded
    ankle_encoder_rad=0.021,
    knee_encoder_rad=-0.034,
)


def _still_run(seed: int = 1, ticks: int = TICKS) -> RawRun:
    """Raw readings of a rig at rest in the reference pose, offsets TRUE, with noise."""
    rng = np.random.default_rng(seed)
    ankle_raw = TRUE.ankle_encoder_rad + rng.normal(0.0, 2e-4, ticks)
    # the spring is unloaded at the true ankle angle 0: q_P phi_true + 0 = 0, phi_true = 0
    motor_raw = 1.7 + rng.normal(0.0, 1e-3, ticks)
    return RawRun(
        load_cell_N=TRUE.load_cell_N + rng.normal(0.0, 1.5, ticks),
        gyro_rad_s=TRUE.gyro_bias_rad_s + rng.normal(0.0, 0.02, ticks),
        prosthesis_motor_rad=motor_raw,
        ankle_rad=ankle_raw,
        knee_rad=TRUE.knee_encoder_rad + rng.normal(0.0, 2e-4, ticks),
    )


def _with(run: RawRun, **columns: object) -> RawRun:
    values = {name: getattr(run, name) for name in RawRun.__dataclass_fields__}
    values.update(columns)
    return RawRun(**values)


# the math ---------------------------------------------------------------------------------


def test_each_offset_is_its_reading_in_the_reference_pose() -> None:
    run = _still_run()
    within = 4.0 / math.sqrt(TICKS)  # four standard errors of a mean
    assert load_cell_tare_N(run.load_cell_N) == pytest.approx(TRUE.load_cell_N, abs=1.5 * within)
    assert gyro_bias_rad_s(run.gyro_rad_s) == pytest.approx(TRUE.gyro_bias_rad_s, abs=0.02 * within)
    assert pose_offset_rad(run.ankle_rad) == pytest.approx(TRUE.ankle_encoder_rad, abs=1e-4)
    assert pose_offset_rad(run.knee_rad, reference_rad=0.1) == pytest.approx(
        TRUE.knee_encoder_rad - 0.1, abs=1e-4
    )


def test_the_motor_zero_is_where_the_spring_torque_is_zero() -> None:
    motor_rad = np.full(100, 2.5)
    # a foot resting 0.05 rad dorsiflexed: the motor's zero makes q_P (phi - zero) = -alpha
    ankle_rad = np.full(100, 0.05)
    zero = motor_zero_rad(motor_rad, ankle_rad, Q)
    assert K * (Q * (motor_rad[0] - zero) + ankle_rad[0]) == pytest.approx(0.0, abs=1e-9)
    offsets = offsets_from_run(_still_run(), Q, K, CalibrationLimits())
    assert offsets.prosthesis_motor_rad == pytest.approx(1.7, abs=1e-3)


def test_offsets_from_a_still_run() -> None:
    offsets = offsets_from_run(_still_run(), Q, K, CalibrationLimits())
    assert offsets.load_cell_N == pytest.approx(TRUE.load_cell_N, abs=0.3)
    assert offsets.gyro_bias_rad_s == pytest.approx(TRUE.gyro_bias_rad_s, abs=0.004)
    assert offsets.ankle_encoder_rad == pytest.approx(TRUE.ankle_encoder_rad, abs=1e-4)
    assert offsets.knee_encoder_rad == pytest.approx(TRUE.knee_encoder_rad, abs=1e-4)


@pytest.mark.parametrize(
    ("change", "why"),
    [
        ({"gyro_rad_s": np.sin(np.linspace(0, 6, TICKS))}, "the shank moved"),
        ({"gyro_rad_s": np.full(TICKS, 0.5)}, "the shank was turning"),
        ({"ankle_rad": np.linspace(0.0, 0.1, TICKS)}, "the ankle moved"),
        ({"knee_rad": np.linspace(0.0, 0.1, TICKS)}, "the knee moved"),
        ({"prosthesis_motor_rad": np.linspace(0.0, 0.5, TICKS)}, "the foot was loaded"),
        ({"load_cell_N": np.linspace(0.0, 100.0, TICKS)}, "is the cable slack?"),
        ({"load_cell_N": np.full(TICKS, 250.0)}, "the cable is not slack"),
        ({"oldest_sample_age_s": 0.02}, "the readings were stale: one was 20.0 ms old"),
    ],
)
def test_a_run_that_is_not_still_is_refused_saying_why(change: dict[str, object], why: str) -> None:
    with pytest.raises(CalibrationRefusedError, match=why):
        offsets_from_run(_with(_still_run(), **change), Q, K, CalibrationLimits())


def test_a_non_finite_reading_is_refused_naming_the_device() -> None:
    gyro = _still_run().gyro_rad_s.copy()
    gyro[7] = math.nan
    with pytest.raises(CalibrationRefusedError, match=r"not finite \(shank_imu\)"):
        offsets_from_run(_with(_still_run(), gyro_rad_s=gyro), Q, K, CalibrationLimits())


def test_a_run_seen_through_old_offsets_gives_the_raw_readings_back() -> None:
    old = CalibrationOffsets(1.0, 0.01, 0.2, 0.003, -0.004)
    run = CalibrationRun(3, "test")
    frame = SensorFrame(bowden_force_N=2.0, shank_angular_velocity_rad_s=0.005)
    frame.prosthesis_motor_angle_rad, frame.ankle_angle_rad, frame.knee_angle_rad = 0.1, 0.0, 0.0
    for _ in range(3):
        run.add(frame, 0.001)
    assert run.full
    raw = run.raw(old)
    assert raw.load_cell_N.tolist() == [3.0] * 3
    assert raw.gyro_rad_s[0] == pytest.approx(0.015)
    assert raw.prosthesis_motor_rad[0] == pytest.approx(0.3)
    assert raw.knee_rad[0] == pytest.approx(-0.004)
    assert raw.oldest_sample_age_s == 0.001


# the file ---------------------------------------------------------------------------------


def test_the_file_sits_beside_the_config_and_reads_back_exactly(tmp_path: Path) -> None:
    path = calibration_path(tmp_path / "RIG.toml")
    assert path == tmp_path / "RIG.calibration.toml"
    calibration = Calibration(
        CalibrationOffsets(1.0 / 3.0, -0.0123, 2.0e-7, 0.5, -1e-3), "2026-03-02T10:15:00+00:00"
    )
    store = CalibrationFile(path, "lab-a")
    assert store.load() is None  # no file yet
    store.save(calibration)
    assert store.load() == calibration
    text = path.read_text(encoding="utf-8")
    assert 'rig = "lab-a"' in text
    assert "gyro_bias_rad_s = -0.0123" in text
    assert sorted(p.name for p in tmp_path.iterdir()) == ["RIG.calibration.toml"]  # no temp


@pytest.mark.parametrize(
    ("text", "field"),
    [
        ("not toml [", "file"),
        ('rig = "lab-b"\ntaken_at = "x"\n[offsets]\n', "rig"),
        ('rig = "lab-a"\n[offsets]\n', "taken_at"),
        (
            'rig = "lab-a"\ntaken_at = "x"\n[offsets]\nload_cell_N = 1.0\n',
            "offsets.gyro_bias_rad_s",
        ),
        ('rig = "lab-a"\ntaken_at = "x"\nspeed = 3\n', "speed"),
    ],
)
def test_a_bad_file_is_an_error_naming_the_file_and_field(
    tmp_path: Path, text: str, field: str
) -> None:
    path = tmp_path / "RIG.calibration.toml"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(CalibrationFileError) as caught:
        CalibrationFile(path, "lab-a").load()
    assert caught.value.field == field
    assert str(path) in str(caught.value)


# the command on the simulated rig ---------------------------------------------------------


class Rig:
    def __init__(self) -> None:
        self.events: list[Event] = []
        self.loop = RigLoop(RigSpec(realtime=False), self.events.append)
        self.seq = 0

    def run(self, ticks: int) -> None:
        for _ in range(ticks):
            self.loop.tick(Tick(self.seq, self.seq * PERIOD_S), 0.0)
            self.seq += 1

    def state(self) -> RigState:
        return self.loop.state

    def calibration_events(self) -> list[str]:
        return [e.detail for e in self.events if e.kind == "calibration"]

    @property
    def sim(self) -> SimulatedBackend:
        backend = self.loop.backend
        assert isinstance(backend, SimulatedBackend)
        return backend


def test_the_command_is_part_of_the_contract() -> None:
    assert decode_command(b'{"command": "calibrate"}') == CalibrateCommand()


def test_calibrate_finds_the_simulated_gyroscope_bias_within_its_noise() -> None:
    rig = Rig()
    rig.run(300)  # walking
    true_bias = rig.sim.rig.imu.bias_rad_s
    assert abs(true_bias) > 0.001  # the seed's gyroscope has a bias worth finding
    assert rig.loop.command("calibrate", "test").ok
    assert rig.loop.command("start", "test").error == "start refused: a calibration is running"
    assert rig.loop.command("calibrate", "test").error.endswith("a calibration is running")
    rig.run(TICKS + 1)
    events = rig.calibration_events()
    assert events[0].startswith("calibration started by test: hold the cable slack")
    assert events[-1] == "calibration done: kept in memory only", events
    assert any(e.startswith("gyroscope bias") and e.endswith("rad/s") for e in events)
    found = rig.sim.calibration.calibration.offsets
    noise = rig.sim.config.imu.gyro_noise_rad_s
    assert found.gyro_bias_rad_s == pytest.approx(true_bias, abs=4 * noise / math.sqrt(TICKS))
    assert abs(found.load_cell_N) < 1.0
    assert rig.sim.rig.imu.bias_offset_rad_s == found.gyro_bias_rad_s  # applied
    assert rig.loop.calibrator.status() == (
        True,
        f"taken {rig.sim.calibration.calibration.taken_at} (in memory)",
    )
    assert not rig.sim.rig.wearer.holding  # the wearer walks on
    assert rig.loop.command("start", "test").ok
    rig.run(500)
    assert rig.state() is RigState.RUNNING


def test_calibrate_is_refused_unless_idle() -> None:
    rig = Rig()
    assert rig.loop.command("start", "test").ok
    rig.run(10)
    result = rig.loop.command("calibrate", "test")
    assert (result.ok, result.error) == (False, "calibrate refused in state running: stop first")
    rig.loop.command("estop", "test")
    rig.run(1)
    assert rig.loop.command("calibrate", "test").error == (
        "calibrate refused in state estop: reset first"
    )
    assert rig.calibration_events() == []


@pytest.mark.parametrize(
    ("fault", "why"),
    [
        # idle, a stale reading latches no fault (zero current): the run itself refuses
        ("stale_force", "calibration failed: the readings were stale: one was "),
        # a non-finite reading is a fault in every state: the rig leaves idle
        ("nan_ankle_angle", "calibration failed: the rig left idle: fault (non_finite"),
    ],
)
def test_stale_or_non_finite_readings_end_the_calibration_saying_why(fault: str, why: str) -> None:
    rig = Rig()
    rig.run(10)
    assert rig.loop.command("calibrate", "test").ok
    rig.run(100)
    rig.loop.inject(fault)
    rig.run(500)
    last = rig.calibration_events()[-1]
    assert last.startswith(why), last
    assert last.endswith("the calibration before it stays")
    assert rig.sim.calibration.calibration.taken_at == "as built"


def test_an_estop_ends_the_calibration() -> None:
    rig = Rig()
    assert rig.loop.command("calibrate", "test").ok
    rig.run(50)
    rig.loop.command("estop", "test")
    rig.run(2)
    assert rig.calibration_events()[-1].startswith("calibration failed: the rig left idle: estop")
    assert not rig.loop.calibrator.running
