"""The whole tick (server/rig_loop.py) on the CAN backend, against the emulated rig.

`RigLoop` builds the backend from its spec through the factory, brings it up over
python-can (tests/can_wire.py: the emulated drives and sensor nodes with the simulated
world behind them, one period per SYNC) and runs its tick, idle and then walking with
both controllers (calibrated first, the wearer holding the pose), as the loop process
would, only faster than the wall clock.
"""

from __future__ import annotations

import pickle
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from contract.messages import Event, TelemetrySample
from contract.states import RigState
from drivers.can.backend import CanBackend
from drivers.can.bringup import DriveBringUpError
from drivers.can.emulator.drive_states import DriveState
from drivers.can.emulator.node_faults import NodeFault
from server.clock import Tick
from server.rig_config import RigConfigError, load_rig_config
from server.rig_loop import RigLoop
from server.rig_spec import RigSpec
from server.safety import SafetyLimits
from server.stack import ControlStack
from tests.can_wire import EXAMPLE, EmulatedCanRig, register_wire, wire_config

PERIOD_S = 0.001
STALE_AFTER_S = 0.05


@pytest.fixture
def rig(monkeypatch: pytest.MonkeyPatch) -> Iterator[EmulatedCanRig]:
    register_wire(monkeypatch)
    with EmulatedCanRig(wire_config()) as emulated:
        yield emulated


class Loop:
    def __init__(self, rig: EmulatedCanRig) -> None:
        self.events: list[Event] = []
        limits = SafetyLimits(stale_after_s=STALE_AFTER_S)
        spec = RigSpec(drivers="can", can=rig.config, realtime=False, limits=limits)
        self.loop = RigLoop(spec, self.events.append)
        self.seq = 0
        # the CAN rig starts only calibrated: the wearer holds the pose while it is taken
        rig.world.hold_reference_pose(True)
        assert self.loop.command("calibrate", "test").ok
        self.run(round(spec.calibration.duration_s / PERIOD_S) + 1)
        rig.world.hold_reference_pose(False)
        assert self.events[-1].detail == "calibration done: kept in memory only", self.events[-1]

    def run(self, ticks: int) -> list[TelemetrySample]:
        samples = []
        for _ in range(ticks):
            samples.append(self.loop.tick(Tick(self.seq, self.seq * PERIOD_S), 0.0))
            self.seq += 1
        return samples

    def state(self) -> RigState:
        """Read through a call, so a type checker does not narrow it across commands."""
        return self.loop.state

    def faults(self) -> list[str]:
        return [e.detail for e in self.events if e.kind == "fault"]


def test_the_tick_runs_end_to_end_on_the_can_backend(rig: EmulatedCanRig) -> None:
    loop = Loop(rig)
    try:
        assert isinstance(loop.loop.backend, CanBackend)
        idle = loop.run(300)
        assert loop.faults() == []
        assert all(s.prosthesis_current_A == 0.0 == s.bowden_current_A for s in idle)
        assert loop.loop.command("start", "test").ok
        running = loop.run(700)
        assert loop.faults() == [], loop.faults()
        assert loop.state() is RigState.RUNNING
        world = rig.world
        # what the controllers commanded is what the emulated drives' motors were given
        assert max(abs(s.prosthesis_current_A) for s in running) > 0.5
        last = running[-2]  # applied at the SYNC of the last tick
        assert world.ankle_drive.commanded_current_A == pytest.approx(
            last.prosthesis_current_A, abs=8.0 / 1000
        )
        assert world.bowden_drive.commanded_current_A == pytest.approx(
            last.bowden_current_A, abs=8.0 / 1000
        )
        # the telemetry reads the world through the bus
        assert running[-1].ankle_angle_rad == pytest.approx(
            world.ankle_encoder.read().angle_rad, abs=1e-4
        )
    finally:
        loop.loop.close()
    assert rig.world.ankle_drive.commanded_current_A == 0.0
    assert rig.world.bowden_drive.commanded_current_A == 0.0


def test_a_silent_sensor_node_faults_the_loop_with_zero_current(rig: EmulatedCanRig) -> None:
    loop = Loop(rig)
    try:
        loop.loop.command("start", "test")
        loop.run(300)
        rig.sensors["load_cell"].inject(NodeFault.SILENT)
        # each tick now spends its whole drain budget waiting for the missing frame, so
        # the load cell's reading ages by at least that much per tick
        budget_s = rig.config.master.drain_budget_us * 1e-6
        after = loop.run(round(2 * STALE_AFTER_S / budget_s))
        assert loop.state() is RigState.FAULT
        (fault,) = loop.faults()
        assert fault.startswith("stale_sensor: bowden_force_sensor")
        assert (after[-1].prosthesis_current_A, after[-1].bowden_current_A) == (0.0, 0.0)
        assert rig.world.ankle_drive.commanded_current_A == 0.0
    finally:
        loop.loop.close()


def test_an_emcy_faults_the_loop_until_reset(rig: EmulatedCanRig) -> None:
    loop = Loop(rig)
    try:
        loop.loop.command("start", "test")
        loop.run(300)
        rig.drives["bowden_drive"].inject(NodeFault.EMCY)
        loop.run(5)
        assert loop.state() is RigState.FAULT
        assert loop.faults()[0].startswith("drive_fault: bowden_drive: EMCY 0x2310")
        assert loop.loop.command("reset", "test").ok
        loop.run(50)
        assert loop.state() is RigState.IDLE
        assert loop.loop.command("start", "test").ok
        loop.run(300)
        assert loop.state() is RigState.RUNNING
        assert abs(rig.world.bowden_drive.commanded_current_A) > 0.0
    finally:
        loop.loop.close()


def test_a_rig_without_its_drives_fails_to_start_naming_the_drive(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    register_wire(monkeypatch)
    with (
        EmulatedCanRig(wire_config(), drives=()) as rig,
        pytest.raises(DriveBringUpError, match=r"^ankle_drive: identity: .*no answer"),
    ):
        RigLoop(RigSpec(drivers="can", can=rig.config, realtime=False), lambda e: None)


# the rig config ---------------------------------------------------------------------------


def test_the_emulated_rigs_config_gives_a_can_spec() -> None:
    spec = load_rig_config(EXAMPLE)
    assert spec.drivers == "can"
    assert spec.can is not None
    assert spec.can.channels["drives"].interface == "biartic-hub"
    assert spec.can.drives["bowden_drive"].node_id == 2
    assert spec.can.dbc == EXAMPLE.parent / "rig-sensors.dbc"
    assert spec.can.wearer.shank_length_m == 0.45
    assert pickle.loads(pickle.dumps(spec)) == spec  # the loop process is spawned with it


def test_can_drivers_need_a_can_table(tmp_path: Path) -> None:
    path = tmp_path / "RIG.toml"
    path.write_text('[rig]\ndrivers = "can"\n', encoding="utf-8")
    with pytest.raises(RigConfigError) as caught:
        load_rig_config(path)
    assert caught.value.field == "can"
    assert str(path) in str(caught.value)


@pytest.mark.parametrize(
    ("old", "new", "field"),
    [
        ("node_id = 2\n", "node_id = 200\n", "can.drives.bowden_drive.node_id"),
        ("[can.sensors]\n", "[can.wearer]\nthigh_length_m = 3.0\n[can.sensors]\n",
         "can.wearer.thigh_length_m"),
        ("[can.sensors]\n", "[can.wearer]\nhip_m = 0.4\n[can.sensors]\n", "can.wearer.hip_m"),
    ],
)  # fmt: skip
def test_a_bad_can_table_names_the_file_and_field(
    tmp_path: Path, old: str, new: str, field: str
) -> None:
    text = EXAMPLE.read_text(encoding="utf-8")
    assert old in text
    path = tmp_path / "RIG.toml"
    path.write_text(text.replace(old, new, 1), encoding="utf-8")
    with pytest.raises(RigConfigError) as caught:
        load_rig_config(path)
    assert caught.value.field == field
    assert str(path) in str(caught.value)


def test_the_wearers_segments_come_from_the_can_table(tmp_path: Path) -> None:
    text = EXAMPLE.read_text(encoding="utf-8").replace(
        "[can.sensors]\n",
        "[can.wearer]\nthigh_length_m = 0.5\nshank_length_m = 0.41\n[can.sensors]\n",
        1,
    )
    path = tmp_path / "RIG.toml"
    path.write_text(text, encoding="utf-8")
    (tmp_path / "rig-sensors.dbc").write_bytes((EXAMPLE.parent / "rig-sensors.dbc").read_bytes())
    spec = load_rig_config(path)
    assert spec.can is not None
    segments = CanBackend(spec.can).segments
    assert (segments.thigh_length_m, segments.shank_length_m) == (0.5, 0.41)


def test_the_drives_are_enabled_only_once_the_controllers_are_built(
    rig: EmulatedCanRig, monkeypatch: pytest.MonkeyPatch
) -> None:
    """From `enable` on, the drives want the loop's heartbeat within 50 ms; the designs
    of a cold cache take seconds, so they come first."""
    seen: list[DriveState] = []

    def build(*args: Any, **kwargs: Any) -> ControlStack:
        seen.append(rig.drives["ankle_drive"].state)
        return ControlStack(*args, **kwargs)

    monkeypatch.setattr("server.rig_loop.ControlStack", build)
    spec = RigSpec(drivers="can", can=rig.config, realtime=False)
    loop = RigLoop(spec, lambda _event: None)
    try:
        assert seen, "no controllers built"
        assert DriveState.OPERATION_ENABLED not in seen, seen
        assert rig.drives["ankle_drive"].state is DriveState.OPERATION_ENABLED
    finally:
        loop.close()
