"""Calibration of the CAN rig, in process against the emulated nodes (tests/can_wire.py).

The CAN rig starts uncalibrated unless its calibration file is beside its RIG.toml, and
refuses `start` until it is calibrated. The test plays the operator: the emulated
world's wearer holds the reference pose while `calibrate` runs, as a person would be
asked to; the file is then written beside the config, the offsets are applied in the
backend's decoding, and a restart reads the file back. A corrupt or foreign file leaves
the rig uncalibrated, naming the file and the field.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest

from contract.messages import Event
from contract.states import RigState
from drivers.calibration_file import CalibrationFile
from drivers.can.backend import CanBackend
from drivers.can.devices import CanImu
from server.clock import Tick
from server.rig_loop import NOT_CALIBRATED, RigLoop
from server.rig_spec import RigSpec
from tests.can_wire import EmulatedCanRig, register_wire, wire_config
from tests.process_helpers import wait_until

PERIOD_S = 0.001
RIG = "emulated"


@pytest.fixture
def rig(monkeypatch: pytest.MonkeyPatch) -> Iterator[EmulatedCanRig]:
    register_wire(monkeypatch)
    with EmulatedCanRig(wire_config()) as emulated:
        yield emulated


class Loop:
    def __init__(self, rig: EmulatedCanRig, config_file: Path) -> None:
        self.events: list[Event] = []
        spec = RigSpec(
            rig=RIG, drivers="can", can=rig.config, realtime=False, config_file=config_file
        )
        self.loop = RigLoop(spec, self.events.append)
        self.seq = 0

    def run(self, ticks: int) -> None:
        for _ in range(ticks):
            self.loop.tick(Tick(self.seq, self.seq * PERIOD_S), 0.0)
            self.seq += 1

    def state(self) -> RigState:
        return self.loop.state

    @property
    def backend(self) -> CanBackend:
        backend = self.loop.backend
        assert isinstance(backend, CanBackend)
        return backend

    def calibrate(self, rig: EmulatedCanRig, hold: bool = True) -> list[str]:
        """`calibrate` with the world's wearer in the reference pose (or walking)."""
        rig.world.hold_reference_pose(hold)
        try:
            assert self.loop.command("calibrate", "test").ok
            self.run(round(self.loop.spec.calibration.duration_s / PERIOD_S) + 2)
        finally:
            if hold:
                rig.world.hold_reference_pose(False)
        return [e.detail for e in self.events if e.kind == "calibration"]


def test_an_uncalibrated_rig_refuses_start_until_calibrated(
    rig: EmulatedCanRig, tmp_path: Path
) -> None:
    config = tmp_path / "RIG.toml"
    loop = Loop(rig, config)
    try:
        assert loop.loop.calibrator.status() == (False, "none: no RIG.calibration.toml yet")
        loop.run(100)
        refused = loop.loop.command("start", "test")
        assert (refused.ok, refused.error) == (False, NOT_CALIBRATED)
        assert refused.error == (
            "start refused: the rig is not calibrated; send calibrate with the cable slack, "
            "the shank still and the foot in the reference pose"
        )
        events = loop.calibrate(rig)
        path = tmp_path / "RIG.calibration.toml"
        assert events[-1] == f"calibration done: kept in {path}", events
        # the file is written by a thread of its own, off the tick: the status says when
        wait_until(lambda: loop.loop.calibrator.status()[1].endswith(f"({path})"))
        kept = CalibrationFile(path, RIG).load()
        assert kept is not None
        assert kept == loop.backend.calibration.calibration
        bias = rig.world.imu.bias_rad_s
        assert kept.offsets.gyro_bias_rad_s == pytest.approx(bias, abs=0.005)
        # applied in the decoding: the gyroscope of the still shank now reads about zero
        rig.world.hold_reference_pose(True)
        loop.run(200)
        gyro = loop.backend.devices.shank_imu.read().angular_velocity_rad_s
        assert abs(gyro) < 0.1
        imu = loop.backend.devices.shank_imu
        assert isinstance(imu, CanImu)
        assert imu.bias_offset_rad_s == kept.offsets.gyro_bias_rad_s
        rig.world.hold_reference_pose(False)
        assert loop.loop.command("start", "test").ok
        loop.run(200)
        assert loop.state() is RigState.RUNNING
    finally:
        loop.loop.close()


def test_a_restart_reads_the_calibration_back(rig: EmulatedCanRig, tmp_path: Path) -> None:
    config = tmp_path / "RIG.toml"
    first = Loop(rig, config)
    try:
        first.calibrate(rig)
        taken = first.backend.calibration.calibration
    finally:
        first.loop.close()
    second = Loop(rig, config)
    try:
        assert second.backend.calibration.calibration == taken
        assert taken is not None
        calibrated, summary = second.loop.calibrator.status()
        assert calibrated is True
        assert summary == f"taken {taken.taken_at} ({tmp_path / 'RIG.calibration.toml'})"
        imu = second.backend.devices.shank_imu
        assert isinstance(imu, CanImu)
        assert imu.bias_offset_rad_s == taken.offsets.gyro_bias_rad_s
        second.run(50)
        assert second.loop.command("start", "test").ok
    finally:
        second.loop.close()


@pytest.mark.parametrize(
    ("text", "field"),
    [
        ("rig = \n", "file"),
        ('rig = "another"\ntaken_at = "2026-01-01T00:00:00+00:00"\n[offsets]\n', "rig"),
    ],
)
def test_a_corrupt_or_foreign_file_leaves_the_rig_uncalibrated_naming_it(
    rig: EmulatedCanRig, tmp_path: Path, text: str, field: str
) -> None:
    path = tmp_path / "RIG.calibration.toml"
    path.write_text(text, encoding="utf-8")
    loop = Loop(rig, tmp_path / "RIG.toml")
    try:
        calibrated, summary = loop.loop.calibrator.status()
        assert calibrated is False
        assert summary.startswith(f"none: {path}: {field}: ")
        assert summary.endswith("(ignored: calibrate to replace it)")
        loop.run(20)
        assert loop.loop.command("start", "test").error == NOT_CALIBRATED
        loop.calibrate(rig)  # a new calibration replaces the file, off the tick
        wait_until(lambda: loop.loop.calibrator.status()[1].endswith(f"({path})"))
        assert CalibrationFile(path, RIG).load() == loop.backend.calibration.calibration
    finally:
        loop.loop.close()


def test_a_walking_wearer_is_not_calibrated(rig: EmulatedCanRig, tmp_path: Path) -> None:
    loop = Loop(rig, tmp_path / "RIG.toml")
    try:
        loop.run(300)
        events = loop.calibrate(rig, hold=False)
        assert events[-1].startswith("calibration failed: the shank moved: the gyroscope's")
        assert events[-1].endswith("the rig stays uncalibrated")
        assert not (tmp_path / "RIG.calibration.toml").exists()
        assert loop.loop.command("start", "test").error == NOT_CALIBRATED
    finally:
        loop.loop.close()
