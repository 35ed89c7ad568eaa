"""`biartic emulate` as a master sees it: a real emulator process on its own hubs, and this
test process as the master, with python-can buses and canopen's SDO client.

Each emulator gets a copy of examples/rig-emulated.toml with channel names unique to the
test, so tests never meet another's hubs. What the master knows of the rig (ids, the DBC)
is read here from the config and decoded with cantools, not with the emulator's codecs.
Frames are awaited with deadlines, never with sleeps; nothing here asserts a duration.
"""

from __future__ import annotations

import itertools
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import can
import canopen
import cantools
import pytest
from cantools.database.can import Database

from biartic.cli import main
from drivers.backends import SimSettings
from drivers.can.config import load_can_config
from drivers.can.emulator.fault_schedule import ScheduledFault, parse_fault
from drivers.can.emulator.node_faults import NodeFault
from drivers.can.emulator.rig import EmulatedRig
from drivers.can.sensor_codecs import load_sensor_codecs
from server.normative import normative_curves
from tests.child_stderr import StderrLines

ROOT = Path(__file__).resolve().parent.parent
EXAMPLE = ROOT / "examples" / "rig-emulated.toml"
DBC = ROOT / "examples" / "rig-sensors.dbc"
TIMEOUT_S = 20.0
"""How long an awaited frame or line may take before a test fails (never when it works)."""

SYNC, NMT, HEARTBEAT_1, HEARTBEAT_2 = 0x080, 0x000, 0x701, 0x702
TPDO1, TPDO2 = (0x181, 0x182), (0x281, 0x282)
SENSOR_IDS = {"AnkleEncoder": 0x110, "KneeEncoder": 0x111, "LoadCell": 0x120, "ShankImu": 0x130}
MAP_STATUSWORD, MAP_POSITION = 0x6041_0010, 0x6064_0020
PRODUCT_CODE = 0x6050_0000

_runs = itertools.count()


def _frame(can_id: int, data: bytes = b"") -> can.Message:
    return can.Message(arbitration_id=can_id, data=data, is_extended_id=False)


def _rig_config(tmp_path: Path, mutate: dict[str, str] | None = None) -> tuple[Path, str, str]:
    """A copy of the example with unique channel names; `mutate` replaces text in it."""
    run = f"{os.getpid()}-{next(_runs)}"
    drives, sensors = f"test-emulate-{run}-drives", f"test-emulate-{run}-sensors"
    text = EXAMPLE.read_text(encoding="utf-8")
    text = text.replace('"emulated-drives"', f'"{drives}"')
    text = text.replace('"emulated-sensors"', f'"{sensors}"')
    for old, new in (mutate or {}).items():
        assert old in text, old
        text = text.replace(old, new)
    shutil.copy(DBC, tmp_path / DBC.name)
    config = tmp_path / "rig.toml"
    config.write_text(text, encoding="utf-8")
    return config, drives, sensors


class Emulator(StderrLines):
    """`biartic emulate` running, with its stderr lines and its two channels' names."""

    def __init__(self, process: subprocess.Popen[bytes], drives: str, sensors: str) -> None:
        super().__init__(process, TIMEOUT_S)
        self.drives = drives
        self.sensors = sensors

    def end(self) -> None:
        """Kill it if it still runs; its stderr read to the end and closed."""
        if self.process.poll() is None:
            self.process.kill()
            self.process.wait()
        self.pump.join(TIMEOUT_S)

    def stop(self) -> int:
        self.process.send_signal(signal.SIGTERM)
        status = self.process.wait(TIMEOUT_S)
        self.end()
        self.wait_line("stopped")
        return status


def _start(config: Path, drives: str, sensors: str, *options: str) -> Emulator:
    """The emulator with its wearer walking from the first SYNC, at zero current."""
    argv = [sys.executable, "-m", "biartic", "emulate", "--config", str(config), *options]
    process = subprocess.Popen(
        [*argv, "--walk-at-once"],
        stderr=subprocess.PIPE,
    )
    emulator = Emulator(process, drives, sensors)
    emulator.wait_line("ready")
    return emulator


@pytest.fixture
def emulator_factory(tmp_path: Path) -> Iterator[list[Emulator]]:
    started: list[Emulator] = []
    yield started
    for emulator in started:
        emulator.end()


class Master:
    """Buses on both channels and the cycle a master runs: SYNC on each, then drain."""

    def __init__(self, emulator: Emulator) -> None:
        self.drives = can.Bus(interface="biartic-hub", channel=emulator.drives)
        self.sensors = can.Bus(interface="biartic-hub", channel=emulator.sensors)
        dbc = cantools.database.load_file(DBC, database_format="dbc")
        assert isinstance(dbc, Database)
        self.dbc = dbc

    def close(self) -> None:
        self.drives.shutdown()
        self.sensors.shutdown()

    def await_ids(
        self, bus: can.BusABC, wanted: set[int], seen: list[can.Message] | None = None
    ) -> dict[int, bytes]:
        """The first frame of each wanted id; every frame received goes to `seen`."""
        got: dict[int, bytes] = {}
        deadline = time.monotonic() + TIMEOUT_S
        while set(got) != wanted:
            left = deadline - time.monotonic()
            assert left > 0, f"frames {sorted(map(hex, wanted - set(got)))} did not come"
            msg = bus.recv(left)
            if msg is not None and seen is not None:
                seen.append(msg)
            if msg is not None and msg.arbitration_id in wanted and not msg.is_error_frame:
                got.setdefault(msg.arbitration_id, bytes(msg.data))
        return got

    def cycle(self, sensor_ids: set[int]) -> tuple[dict[int, bytes], dict[str, dict[str, float]]]:
        """One SYNC on each channel; the drives' TPDOs and the decoded sensor frames."""
        self.drives.send(_frame(SYNC))
        self.sensors.send(_frame(SYNC))
        tpdos = self.await_ids(self.drives, {*TPDO1, *TPDO2})
        frames = self.await_ids(self.sensors, sensor_ids)
        decoded = {}
        for can_id, data in frames.items():
            message = self.dbc.get_message_by_frame_id(can_id)
            values = message.decode(data, decode_choices=False)
            assert isinstance(values, dict)
            decoded[message.name] = {name: float(v) for name, v in values.items()}  # type: ignore[arg-type]
        return tpdos, decoded

    def drain(self) -> list[can.Message]:
        frames = []
        for bus in (self.drives, self.sensors):
            while (msg := bus.recv(0)) is not None:
                frames.append(msg)
        return frames


def _map_tpdo1_with_position(node: canopen.RemoteNode, node_id: int) -> None:
    """TPDO1 as the rig maps it, statusword and position, with the COB-ID bit 31 dance."""
    cob_id = 0x180 + node_id
    node.sdo.download(0x1800, 1, (cob_id | 1 << 31).to_bytes(4, "little"))
    node.sdo.download(0x1A00, 0, b"\x00")
    node.sdo.download(0x1A00, 1, MAP_STATUSWORD.to_bytes(4, "little"))
    node.sdo.download(0x1A00, 2, MAP_POSITION.to_bytes(4, "little"))
    node.sdo.download(0x1A00, 0, b"\x02")
    node.sdo.download(0x1800, 1, cob_id.to_bytes(4, "little"))


# the emulator process ------------------------------------------------------------------


def test_a_master_sees_boot_up_identity_pdos_and_the_wearer_walking(
    tmp_path: Path, emulator_factory: list[Emulator]
) -> None:
    config, drives, sensors = _rig_config(tmp_path)
    emulator = _start(config, drives, sensors)
    emulator_factory.append(emulator)
    master = Master(emulator)
    try:
        boot = master.await_ids(master.drives, {HEARTBEAT_1, HEARTBEAT_2})
        assert boot == {HEARTBEAT_1: b"\x00", HEARTBEAT_2: b"\x00"}  # boot-up

        network = canopen.Network()
        network.connect(interface="biartic-hub", channel=drives)
        try:
            for node_id in (1, 2):
                node = network.add_node(node_id, canopen.ObjectDictionary())  # type: ignore[no-untyped-call]
                assert isinstance(node, canopen.RemoteNode)
                assert int.from_bytes(node.sdo.upload(0x1018, 2), "little") == PRODUCT_CODE
                assert int.from_bytes(node.sdo.upload(0x1018, 1), "little") == 0xFB  # maxon
                rated_mA = int.from_bytes(node.sdo.upload(0x3001, 1), "little")
                assert rated_mA == 8000  # rated_current_A of the config
                _map_tpdo1_with_position(node, node_id)
        finally:
            network.disconnect()
        master.drives.send(_frame(NMT, bytes((0x01, 0))))  # all nodes operational

        sensor_ids = set(SENSOR_IDS.values())
        knee, ankle, positions = [], [], []
        for _ in range(400):
            tpdos, decoded = master.cycle(sensor_ids)
            statusword = int.from_bytes(tpdos[TPDO1[0]][:2], "little")
            assert statusword & 0x4F == 0x40  # switch on disabled: nobody enabled it
            assert len(tpdos[TPDO1[0]]) == 6
            positions.append(int.from_bytes(tpdos[TPDO1[0]][2:], "little", signed=True))
            knee.append(decoded["KneeEncoder"]["KneeAngle"])
            ankle.append(decoded["AnkleEncoder"]["AnkleAngle"])
            imu = decoded["ShankImu"]
            assert 0.0 < imu["AccelAlongShank"] < 25.0  # gravity and the swing
            assert abs(imu["GyroSagittal"]) < 10.0
            assert -100.0 < decoded["LoadCell"]["CableForce"] < 2500.0
        assert all(-0.2 < k < 1.4 for k in knee)
        assert all(-0.6 < a < 0.6 for a in ankle)
        assert max(knee) - min(knee) > 0.1, "the wearer does not walk at zero current"
        assert max(ankle) - min(ankle) > 0.01
        assert len(set(knee)) > 100
    finally:
        master.close()
    assert emulator.stop() == 0


def test_a_scheduled_fault_silences_its_node_and_is_logged(
    tmp_path: Path, emulator_factory: list[Emulator]
) -> None:
    config, drives, sensors = _rig_config(tmp_path)
    log = tmp_path / "run.log"
    emulator = _start(config, drives, sensors, "--log", str(log), "--fault", "imu:silent@0.2")
    emulator_factory.append(emulator)
    master = Master(emulator)
    imu, others = SENSOR_IDS["ShankImu"], set(SENSOR_IDS.values()) - {SENSOR_IDS["ShankImu"]}
    try:
        master.await_ids(master.drives, {HEARTBEAT_1, HEARTBEAT_2})
        master.drives.send(_frame(NMT, bytes((0x01, 0))))
        _, first = master.cycle(set(SENSOR_IDS.values()))
        assert "ShankImu" in first
        deadline = time.monotonic() + TIMEOUT_S
        while not any("fault imu:silent" in line for line in emulator.refresh()):
            assert time.monotonic() < deadline, "the fault never struck"
            master.cycle(others)
        struck = emulator.wait_line(
            r"fault imu:silent at t=(\d+\.\d{3}) s \(monotonic (\d+\.\d{6})\)"
        )
        assert float(struck.group(1)) >= 0.2
        master.drain()
        for _ in range(50):
            master.drives.send(_frame(SYNC))
            master.sensors.send(_frame(SYNC))
            master.await_ids(master.drives, {*TPDO1, *TPDO2})
            got = master.await_ids(master.sensors, others)
            assert imu not in got
        assert all(m.arbitration_id != imu for m in master.drain())
    finally:
        master.close()
    assert emulator.stop() == 0

    sidecar = json.loads((tmp_path / "run.faults.json").read_text(encoding="utf-8"))
    assert sidecar["clock"] == "CLOCK_MONOTONIC"
    (fault,) = sidecar["faults"]
    assert (fault["node"], fault["kind"], fault["after_first_sync_s"]) == ("imu", "silent", 0.2)
    effect_s = fault["effect_monotonic_s"]
    assert f"{effect_s:.6f}" == struck.group(2)
    assert effect_s - sidecar["first_sync_monotonic_s"] == pytest.approx(fault["effect_t_s"])

    frames = list(can.LogReader(log))
    by_channel = {
        channel: [m for m in frames if m.channel == channel] for channel in (drives, sensors)
    }
    assert {m.arbitration_id for m in by_channel[drives]} >= {SYNC, HEARTBEAT_1, *TPDO1}
    assert {m.arbitration_id for m in by_channel[sensors]} >= {SYNC, *SENSOR_IDS.values()}
    assert {m.is_rx for m in frames} == {True, False}  # the master's frames and its own
    imu_times = [m.timestamp for m in by_channel[sensors] if m.arbitration_id == imu]
    assert imu_times, "the IMU sent before its fault"
    assert max(imu_times) < effect_s
    assert any(m.timestamp > effect_s for m in by_channel[sensors])
    assert log.read_text(encoding="utf-8").endswith("\n")  # closed whole


def test_bus_off_shows_an_error_frame_then_silence_and_stuck_repeats(
    tmp_path: Path, emulator_factory: list[Emulator]
) -> None:
    config, drives, sensors = _rig_config(tmp_path)
    faults = ("--fault", "ankle_drive:bus-off@0", "--fault", "knee_encoder:stuck@0")
    emulator = _start(config, drives, sensors, *faults)
    emulator_factory.append(emulator)
    master = Master(emulator)
    knee = SENSOR_IDS["KneeEncoder"]
    try:
        master.await_ids(master.drives, {HEARTBEAT_1, HEARTBEAT_2})
        master.drives.send(_frame(NMT, bytes((0x01, 0))))
        on_drives: list[can.Message] = []
        on_sensors: list[can.Message] = []
        for _ in range(100):
            master.drives.send(_frame(SYNC))
            master.sensors.send(_frame(SYNC))
            master.await_ids(master.drives, {TPDO1[1], TPDO2[1]}, on_drives)
            master.await_ids(master.sensors, {knee}, on_sensors)
        emulator.wait_line("fault knee_encoder:stuck")
        emulator.wait_line("fault ankle_drive:bus-off")
        errors = [m for m in on_drives if m.is_error_frame]
        assert len(errors) == 1
        assert errors[0].arbitration_id & 0x080  # bus error (CAN_ERR_BUSERROR)
        after = on_drives[on_drives.index(errors[0]) :]
        assert all(m.arbitration_id not in (TPDO1[0], TPDO2[0]) for m in after)
        assert sum(m.arbitration_id == TPDO1[1] for m in after) >= 90  # the other drive
        knee_data = [bytes(m.data) for m in on_sensors if m.arbitration_id == knee]
        assert len(knee_data) >= 100
        assert len(set(knee_data[1:])) == 1  # stuck from the first SYNC on
    finally:
        master.close()
    assert emulator.stop() == 0


# arguments and config -------------------------------------------------------------------


@pytest.mark.parametrize(
    ("argument", "named"),
    [
        ("imu:loud@1", "kind 'loud'"),
        ("hip_encoder:silent@1", "node 'hip_encoder'"),
        ("ankle_drive:nan@1", "cannot send NaN"),
        ("imu:silent@soon", "'soon' is not a number"),
        ("imu:silent@-1", ">= 0"),
        ("imu:silent", "NODE:KIND@SECONDS"),
    ],
)
def test_a_bad_fault_exits_2_naming_it(
    argument: str, named: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    config, _, _ = _rig_config(tmp_path)
    assert main(["emulate", "--config", str(config), "--fault", argument]) == 2
    error = capsys.readouterr().err
    assert "--fault" in error
    assert named in error


@pytest.mark.parametrize(
    ("mutate", "named"),
    [
        ({"node_id = 2\n": "node_id = 200\n"}, "can.drives.bowden_drive.node_id"),
        ({'message = "ShankImu"': 'message = "Imu"'}, "can.sensors.imu.message"),
        (
            {'[can.sensors]\nchannel = "sensors"': '[can.sensors]\nchannel = "s"'},
            "can.sensors.channel",
        ),
        ({"[rig]\n": "[sim]\nmismatch = 0.9\n\n[rig]\n"}, "sim.mismatch"),
        ({"[rig]\n": "[params]\ngait_speed_m_s = 9.0\n\n[rig]\n"}, "params.gait_speed_m_s"),
        ({"[can.master]": "[can.masters]"}, "can.masters"),
    ],
)
def test_a_bad_config_exits_2_naming_file_and_field(
    mutate: dict[str, str], named: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    config, _, _ = _rig_config(tmp_path, mutate)
    assert main(["emulate", "--config", str(config)]) == 2
    error = capsys.readouterr().err
    assert f"{config}: {named}" in error, error


def test_a_missing_config_exits_2_naming_it(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    missing = tmp_path / "nowhere.toml"
    assert main(["emulate", "--config", str(missing)]) == 2
    assert str(missing) in capsys.readouterr().err


def test_the_fault_format_round_trips() -> None:
    assert parse_fault("bowden_drive:bus-off@1.5") == ScheduledFault(
        "bowden_drive", NodeFault.BUS_OFF, 1.5
    )
    assert parse_fault("load_cell:none@3").fault is NodeFault.NONE


# the emulated rig without a process: SYNC pacing ----------------------------------------


def _rig(sent: list[tuple[str, can.Message]], stand: bool = False) -> EmulatedRig:
    import tomllib  # noqa: PLC0415

    table = tomllib.loads(EXAMPLE.read_text(encoding="utf-8"))["can"]
    config = load_can_config(table, EXAMPLE.parent)
    rig = EmulatedRig(
        config,
        load_sensor_codecs(config),
        SimSettings(seed=3),
        normative_curves(1.0),
        lambda channel, msg: sent.append((channel, msg)),
        stand_until_driven=stand,
    )
    rig.power_on("drives", 0)
    return rig


def test_the_world_stands_still_without_sync_and_runs_one_period_per_cycle() -> None:
    sent: list[tuple[str, can.Message]] = []
    rig = _rig(sent)
    for now_ns in range(0, 100_000_000, 1_000_000):
        rig.tick(now_ns)
    assert rig.world.time_s == 0.0
    for _ in range(5):
        rig.on_frame("drives", _frame(SYNC), 0)
        rig.on_frame("sensors", _frame(SYNC), 0)
        rig.advance_due()
    assert rig.steps == 5
    assert rig.world.time_s == pytest.approx(0.005)


def test_sensor_frames_do_not_depend_on_which_channel_syncs_first() -> None:
    """At its k-th SYNC every node reports the world of k-1 periods, in either order."""
    runs = []
    for drives_first in (True, False):
        sent: list[tuple[str, can.Message]] = []
        rig = _rig(sent)
        order = ("drives", "sensors") if drives_first else ("sensors", "drives")
        for _ in range(20):
            for channel in order:
                rig.on_frame(channel, _frame(SYNC), 0)
                rig.advance_due()
        runs.append([bytes(m.data) for channel, m in sent if channel == "sensors"])
    assert runs[0] == runs[1]
    assert len(runs[0]) == 80


def test_by_default_the_wearer_stands_for_calibration_until_a_drive_carries_current() -> None:
    rig = _rig([], stand=True)

    def cycles(count: int) -> list[float]:
        knee = []
        for _ in range(count):
            for channel in ("drives", "sensors"):
                rig.on_frame(channel, _frame(SYNC), 0)
            rig.advance_due()
            knee.append(rig.world.wearer.knee_angle_rad)
        return knee

    standing = cycles(500)
    assert _standing(rig)
    assert standing == [0.0] * 500  # knee extended, shank still: the reference pose
    assert rig.world.wearer.shank_velocity_rad_s == 0.0
    assert rig.world.plant.bowden_force_N == 0.0  # the cable slack
    # the server's start: the ankle drive enabled in CST with a small target torque
    sdo = 0x600 + rig.config.drives["ankle_drive"].node_id
    requests = [
        (0x000, bytes([0x01, 0x00])),  # NMT start, every node
        (sdo, bytes([0x2F, 0x60, 0x60, 0x00, 10, 0, 0, 0])),  # 0x6060 = 10, CST
        *(
            (sdo, bytes([0x2B, 0x40, 0x60, 0x00, word, 0, 0, 0]))  # 0x6040, the 402 walk
            for word in (0x06, 0x07, 0x0F)
        ),
        (sdo, bytes([0x2B, 0x71, 0x60, 0x00, 100, 0, 0, 0])),  # 0x6071 = 100 per mille
    ]
    for cob_id, data in requests:
        rig.on_frame(
            "drives", can.Message(arbitration_id=cob_id, data=data, is_extended_id=False), 0
        )
    walking = cycles(500)
    assert rig.world.ankle_drive.commanded_current_A != 0.0
    assert not _standing(rig)
    assert max(walking) - min(walking) > 0.1  # the knee bends: the wearer walks on


def _standing(rig: EmulatedRig) -> bool:
    """Read through a call, so a type checker does not narrow it across cycles."""
    return rig.standing
