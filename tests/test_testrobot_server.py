"""The hip test robot behind the generic server: `biartic server --config examples/testrobot.toml`.

A real server process on loopback, a plain Zenoh client: the status and the description
say the rig type, the telemetry is the robot's sample with no gap in seq, `start` is
refused until `home` has found the zero, the robot's own parameters are validated by the
server and applied, E-STOP latches. The rig config names the type and rejects another
type's section.
"""

from __future__ import annotations

from pathlib import Path

import msgspec
import pytest

from contract.messages import Status
from contract.rig_types import decode_samples
from contract.testrobot import RobotSample
from server.rig_config import RigConfigError, load_rig_config
from tests.bus_helpers import Collector, running_server

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "testrobot.toml"
HOMING_TIMEOUT_S = 60.0


def _latest(statuses: Collector) -> Status:
    """The newest status the rig published (twice a second)."""
    return msgspec.convert(statuses.snapshot()[-1], Status)


class _Telemetry:
    """Every robot sample the batched telemetry carried, decoded by the rig type."""

    def __init__(self) -> None:
        self.samples: list[RobotSample] = []

    def add(self, sample: object) -> None:
        payload = sample.payload.to_bytes()  # type: ignore[attr-defined]
        self.samples.extend(decode_samples(payload, "testrobot"))


def test_the_robot_homes_walks_and_stops_behind_the_generic_server() -> None:
    statuses = Collector()
    telemetry = _Telemetry()
    with running_server("testrobot", "--config", str(EXAMPLE)) as client:
        keys = client.keys
        client.session.declare_subscriber(keys.status, statuses.add_json)
        client.session.declare_subscriber(keys.telemetry_batch, telemetry.add)
        ok, description = client.get(keys.description)
        assert ok
        assert isinstance(description, dict)
        assert description["rig_type"] == "testrobot"
        assert description["robot"]["thigh_length_m"] == pytest.approx(0.425)
        assert [group["title"] for group in description["plots"]][:2] == [
            "Vertical stage",
            "Thigh angle",
        ]
        ok, design = client.get(keys.design)  # a clean refusal, not an internal error
        assert not ok
        assert design == {"error": "the testrobot rig has no controller design to show"}
        client.wait_for(statuses.snapshot)
        status = _latest(statuses)
        assert status.rig_type == "testrobot"
        assert status.drivers["homed"] == "no"
        assert set(status.params) == {
            "gait_speed_m_s",
            "vertical_bias_m",
            "force_peak_N",
            "treadmill_speed_m_s",
        }

        refused = client.command("start")
        assert refused["ok"] is False
        assert "not homed" in str(refused["error"])
        calibrate = client.command("calibrate")  # the bypass rig's command, not the robot's
        assert calibrate["ok"] is False
        assert "unknown command 'calibrate'" in str(calibrate["error"])

        assert client.command("home")["ok"] is True
        client.wait_for(lambda: _latest(statuses).drivers.get("homed") == "yes", HOMING_TIMEOUT_S)
        client.wait_for(lambda: _latest(statuses).state == "idle")

        ok, refusal = client.get(keys.params, {"vertical_bias_m": 0.5})
        assert not ok
        assert isinstance(refusal, dict)
        assert "vertical_bias_m" in refusal["fields"]
        ok, reply = client.get(keys.params, {"vertical_bias_m": 0.002})
        assert ok
        assert isinstance(reply, dict)
        assert reply["vertical_bias_m"]["value"] == pytest.approx(0.002)

        assert client.command("start")["ok"] is True
        seq_started = _latest(statuses).seq
        client.wait_for(lambda: len(telemetry.samples) > 0)
        client.wait_for(lambda: telemetry.samples[-1].seq > seq_started + 3000)
        walked = [s for s in telemetry.samples if s.seq > seq_started + 2000]
        carriage_m = [s.carriage_m for s in walked]
        thigh_rad = [s.thigh_angle_rad for s in walked]
        assert max(carriage_m) - min(carriage_m) > 0.02  # the hip rides up and down
        assert max(thigh_rad) - min(thigh_rad) > 0.3  # the thigh swings
        assert max(abs(s.carriage_ref_m - s.carriage_m) for s in walked) < 0.005
        assert walked[-1].vertical_bias_m == pytest.approx(0.002)

        estop = client.command("estop")
        assert estop["ok"] is True
        client.wait_for(lambda: _latest(statuses).state == "estop")
        seq_estop = _latest(statuses).seq
        client.wait_for(lambda: telemetry.samples[-1].seq > seq_estop + 20)
        after = [s for s in telemetry.samples if s.seq > seq_estop + 2]
        assert all(s.vertical_voltage_V == 0.0 and s.rotary_voltage_V == 0.0 for s in after)
        assert client.command("start")["ok"] is False  # latched until reset

    seqs = [s.seq for s in telemetry.samples]
    assert seqs == list(range(seqs[0], seqs[0] + len(seqs)))  # no gap


def _config(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "RIG.toml"
    path.write_text(text, encoding="utf-8")
    return path


def test_the_rig_config_names_the_type_and_its_section(tmp_path: Path) -> None:
    spec = load_rig_config(EXAMPLE)
    assert spec.rig_type == "testrobot"
    assert spec.params.force_peak_N == 0.0
    assert load_rig_config(_config(tmp_path, '[rig]\nname = "a"\n')).rig_type == "bypass"

    with pytest.raises(RigConfigError, match=r"rig\.type: rig type 'hexapod' is not one of"):
        load_rig_config(_config(tmp_path, '[rig]\ntype = "hexapod"\n'))
    with pytest.raises(RigConfigError, match="testrobot: is for rig type 'testrobot'"):
        load_rig_config(_config(tmp_path, "[rig]\n[testrobot]\nseed = 2\n"))
    with pytest.raises(RigConfigError, match=r"params\.kappa: is not a parameter"):
        load_rig_config(_config(tmp_path, '[rig]\ntype = "testrobot"\n[params]\nkappa = 0.3\n'))
    with pytest.raises(RigConfigError, match=r"params\.force_peak_N: .* is outside"):
        load_rig_config(
            _config(tmp_path, '[rig]\ntype = "testrobot"\n[params]\nforce_peak_N = 5000\n')
        )
    with pytest.raises(RigConfigError, match=r"testrobot: .*bogus"):
        load_rig_config(_config(tmp_path, '[rig]\ntype = "testrobot"\n[testrobot]\nbogus = 1\n'))
    with pytest.raises(
        RigConfigError, match=r"rig\.drivers: 'can' is not one of sim \(rig type 'testrobot'\)"
    ):
        load_rig_config(
            _config(
                tmp_path,
                '[rig]\ntype = "testrobot"\ndrivers = "can"\n[can.master]\nnode_id = 127\n',
            )
        )
