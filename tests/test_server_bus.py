"""`biartic server --sim` as a real process, seen only through a plain Zenoh client.

Telemetry without gaps (every tick, and the batched stream), every parameter read and
set (valid values show in telemetry, invalid ones are rejected naming the field and
change nothing), the command sequence
start, estop (currents zero from the next tick), refused start, reset, start, stop, the
status and the events, fault injection through the bus, the deadman and a clean SIGTERM.
"""

from __future__ import annotations

import json
import signal
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
import zenoh

from tests.bus_helpers import Collector, ServerClient, running_server

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def server() -> Iterator[ServerClient]:
    with running_server("bustest") as client:
        yield client


@pytest.fixture(scope="module")
def telemetry(server: ServerClient) -> Iterator[Collector]:
    collector = Collector()
    subscriber = server.session.declare_subscriber(server.keys.telemetry, collector.add_json)
    yield collector
    subscriber.undeclare()  # type: ignore[no-untyped-call]


@pytest.fixture(scope="module")
def events(server: ServerClient) -> Iterator[Collector]:
    collector = Collector()
    subscriber = server.session.declare_subscriber(server.keys.events, collector.add_json)
    yield collector
    subscriber.undeclare()  # type: ignore[no-untyped-call]


def _latest(telemetry: Collector) -> dict[str, object]:
    samples = telemetry.snapshot()
    assert samples
    return samples[-1]


def _applied(server: ServerClient, name: str) -> float:
    _, params = server.get(server.keys.params)
    assert isinstance(params, dict)
    return _number(params[name]["applied"])


def _number(value: object) -> float:
    assert isinstance(value, int | float)
    return float(value)


def test_telemetry_has_no_gap_in_seq_for_ten_seconds(
    server: ServerClient, telemetry: Collector
) -> None:
    server.wait_for(lambda: len(telemetry.snapshot()) > 0)
    start = len(telemetry.snapshot())
    time.sleep(10.0)
    window = telemetry.snapshot()[start:]
    seqs = np.array([_number(s["seq"]) for s in window])
    assert len(seqs) > 5000  # ten seconds at 1 kHz, give or take the start
    assert np.all(np.diff(seqs) == 1)
    required = {
        "seq", "t_s", "gait_phase", "ankle_angle_rad", "ankle_angle_ref_rad",
        "ankle_torque_ref_Nm", "ankle_torque_Nm", "prosthesis_torque_des_Nm",
        "prosthesis_torque_Nm", "bowden_force_des_N", "bowden_force_N", "knee_torque_Nm",
        "knee_angle_rad", "shank_angular_velocity_rad_s", "prosthesis_current_A",
        "bowden_current_A", "kappa",
    }  # fmt: skip
    assert required <= set(window[-1])


def test_the_batched_stream_carries_the_same_ticks_ten_at_a_time(
    server: ServerClient, telemetry: Collector
) -> None:
    sizes: list[int] = []
    batches = Collector()

    def on_batch(sample: zenoh.Sample) -> None:
        batches.add_json(sample)
        sizes.append(len(json.loads(sample.payload.to_bytes())))

    subscriber = server.session.declare_subscriber(server.keys.telemetry_batch, on_batch)
    try:
        time.sleep(3.0)
    finally:
        subscriber.undeclare()  # type: ignore[no-untyped-call]
    batched = batches.snapshot()
    seqs = np.array([_number(s["seq"]) for s in batched])
    assert len(seqs) > 1500
    assert np.all(np.diff(seqs) == 1)
    assert np.median(sizes) == 10  # ten ticks of 1 ms each
    every_tick = {int(_number(s["seq"])): s for s in telemetry.snapshot()}
    assert all(every_tick[int(_number(s["seq"]))] == s for s in batched[:-20])


def test_params_get_lists_every_parameter_with_unit_and_range(server: ServerClient) -> None:
    ok, params = server.get(server.keys.params)
    assert ok
    assert isinstance(params, dict)
    assert set(params) == {
        "kappa",
        "ankle_stiffness_Nm_per_rad_kg",
        "user_mass_kg",
        "gait_speed_m_s",
    }
    assert params["kappa"] == {
        "value": 0.3, "unit": "", "min": 0.0, "max": 1.0, "applied": 0.3,
        "label": "Allocation κ", "step": 0.01, "default": 0.3, "slew_per_s": 0.5,
        "widget": "slider",
    }  # fmt: skip
    assert params["user_mass_kg"]["unit"] == "kg"
    assert params["gait_speed_m_s"]["min"] == 0.3


@pytest.mark.parametrize(
    ("payload", "field"),
    [
        (b'{"kappa": NaN}', "kappa"),
        (b'{"kappa": Infinity}', "kappa"),
        (b'{"kappa": "0.5"}', "kappa"),
        (b'{"kappa": true}', "kappa"),
        (b'{"kappa": 1.5}', "kappa"),
        (b'{"user_mass_kg": -3}', "user_mass_kg"),
        (b'{"gait_speed_m_s": 9}', "gait_speed_m_s"),
        (b'{"thrust_N": 1}', "thrust_N"),
        (b'{"kappa": 0.5, "ankle_stiffness_Nm_per_rad_kg": 99}', "ankle_stiffness_Nm_per_rad_kg"),
        (b"{kappa: 0.5", "payload"),
        (b"[0.5]", "payload"),
    ],
)
def test_invalid_params_are_rejected_naming_the_field_and_change_nothing(
    server: ServerClient, telemetry: Collector, payload: bytes, field: str
) -> None:
    _, before = server.get(server.keys.params)
    ok, reply = server.get(server.keys.params, payload)
    assert not ok
    assert isinstance(reply, dict)
    assert field in reply["fields"]
    assert field in reply["error"]
    _, after = server.get(server.keys.params)
    assert after == before
    assert _number(_latest(telemetry)["kappa"]) == before["kappa"]["value"]  # type: ignore[index]


def test_valid_params_apply_atomically_and_show_in_telemetry(
    server: ServerClient, telemetry: Collector, events: Collector
) -> None:
    ok, reply = server.get(
        server.keys.params,
        {"kappa": 0.45, "ankle_stiffness_Nm_per_rad_kg": 5.0, "user_mass_kg": 70.0},
        who="test-client",
    )
    assert ok
    assert isinstance(reply, dict)
    assert reply["kappa"]["value"] == 0.45
    assert reply["user_mass_kg"]["value"] == 70.0
    server.wait_for(lambda: _number(_latest(telemetry)["kappa"]) == 0.45)
    server.wait_for(lambda: _applied(server, "ankle_stiffness_Nm_per_rad_kg") == 5.0)
    # k_A = m * k_A/m shows as the slope of M_ref - M_H against alpha - alpha_H (eq. 24)
    start = len(telemetry.snapshot())
    server.wait_for(lambda: len(telemetry.snapshot()) > start + 2000)
    window = telemetry.snapshot()[start:]
    spring_Nm = np.array([_number(s["ankle_torque_ref_Nm"]) for s in window]) - np.array(
        [_number(s["normative_torque_Nm"]) for s in window]
    )
    deflection = np.array([_number(s["ankle_angle_rad"]) for s in window]) - np.array(
        [_number(s["ankle_angle_ref_rad"]) for s in window]
    )
    big = np.abs(deflection) > 0.01
    assert np.allclose(spring_Nm[big] / deflection[big], 70.0 * 5.0, rtol=1e-6)
    event = next(e for e in reversed(events.snapshot()) if e["kind"] == "param")
    assert event["who"] == "test-client"
    assert event["new"] == {
        "kappa": 0.45,
        "ankle_stiffness_Nm_per_rad_kg": 5.0,
        "user_mass_kg": 70.0,
    }
    assert event["old"] == {
        "kappa": 0.3,
        "ankle_stiffness_Nm_per_rad_kg": 4.0,
        "user_mass_kg": 85.0,
    }


def test_gait_speed_drives_the_treadmill_and_the_reference(
    server: ServerClient, telemetry: Collector
) -> None:
    ok, _ = server.get(server.keys.params, {"gait_speed_m_s": 1.5})
    assert ok
    # T(v) = 1.2355 v^-0.573: 1.236 s at 1 m/s, 0.982 s at 1.5 m/s; the estimator's
    # previous stride time follows within a few strides
    server.wait_for(lambda: _number(_latest(telemetry)["stride_time_s"]) < 1.1, timeout_s=30.0)
    ok, _ = server.get(server.keys.params, {"gait_speed_m_s": 1.0})
    assert ok


def test_command_sequence_start_estop_refused_start_reset_start_stop(
    server: ServerClient, telemetry: Collector, events: Collector
) -> None:
    reply = server.command("start")
    assert reply["ok"]
    assert reply["state"] == "running"
    server.wait_for(lambda: abs(_number(_latest(telemetry)["prosthesis_current_A"])) > 0.5)
    estop = server.command("estop")
    assert estop["ok"]
    assert estop["state"] == "estop"
    estop_seq = _number(estop["seq"])
    server.wait_for(lambda: _number(_latest(telemetry)["seq"]) > estop_seq + 500)
    after = [s for s in telemetry.snapshot() if _number(s["seq"]) > estop_seq]
    assert all(s["prosthesis_current_A"] == 0.0 and s["bowden_current_A"] == 0.0 for s in after)
    refused = server.command("start")
    assert not refused["ok"]
    assert refused["state"] == "estop"
    assert "reset" in str(refused["error"])
    assert server.command("reset")["state"] == "idle"
    assert server.command("start")["state"] == "running"
    stopping = server.command("stop")
    assert stopping["ok"]
    assert stopping["state"] == "stopping"
    server.wait_for(lambda: any("stopping -> idle" in str(e["detail"]) for e in events.snapshot()))
    marker = server.command("marker", text="subject ready")
    assert marker["ok"]
    server.wait_for(lambda: any(e["kind"] == "marker" for e in events.snapshot()))
    kinds = [(e["kind"], e["detail"]) for e in events.snapshot() if e["kind"] == "state"]
    assert any("running -> estop" in str(d) for _, d in kinds)
    assert all(isinstance(e["seq"], int) for e in events.snapshot())
    bad = server.get(server.keys.command, b"not json")
    assert bad[0]
    assert isinstance(bad[1], dict)
    assert not bad[1]["ok"]
    unknown = server.command("launch")
    assert not unknown["ok"]
    assert "launch" in str(unknown["error"])


def test_status_reports_state_faults_params_timing_and_health(server: ServerClient) -> None:
    statuses = Collector()
    subscriber = server.session.declare_subscriber(server.keys.status, statuses.add_json)
    try:
        server.wait_for(lambda: len(statuses.snapshot()) >= 2)
    finally:
        subscriber.undeclare()  # type: ignore[no-untyped-call]
    status = statuses.snapshot()[-1]
    assert status["rig"] == "bustest"
    assert status["state"] in {"idle", "running", "stopping", "estop", "fault"}
    assert isinstance(status["faults"], list)
    params = status["params"]
    assert isinstance(params, dict)
    assert set(params) >= {"kappa", "user_mass_kg"}
    for window in ("loop_last_second", "loop_since_start"):
        timing = status[window]
        assert isinstance(timing, dict)
        assert timing["ticks"] > 0
        assert (
            timing["lateness_p50_us"] <= timing["lateness_p99_us"] <= timing["lateness_max_us"] + 1
        )
        assert isinstance(timing["overruns"], int)
    assert status["drivers"]["kind"] == "simulated"  # type: ignore[index]
    assert status["drivers"]["calibrated"] == "yes"  # type: ignore[index]
    assert status["drivers"]["calibration"] == "as built (simulated)"  # type: ignore[index]
    for count in ("late_frames", "short_cycles", "bad_frames"):  # no bus: zero
        assert status["drivers"][count] == "0"  # type: ignore[index]
    assert status["server_version"]


def test_injected_faults_end_in_fault_with_zero_current(
    server: ServerClient, telemetry: Collector
) -> None:
    for fault in (
        "nan_ankle_angle", "stale_force", "bowden_drive_silent", "cable_overload",
        "prosthesis_overload", "ankle_out_of_range", "stall",
    ):  # fmt: skip
        server.command("reset")
        assert server.command("start")["state"] == "running", fault
        server.wait_for(lambda: abs(_number(_latest(telemetry)["prosthesis_current_A"])) > 0.1)
        injected = server.command("inject", fault=fault)
        assert injected["ok"], fault
        server.wait_for(lambda: server.command("marker")["state"] == "fault")
        server.command("inject", fault="none")
        fault_seq = _number(server.command("marker")["seq"])
        server.wait_for(lambda seq=fault_seq: _number(_latest(telemetry)["seq"]) > seq + 200)
        after = [s for s in telemetry.snapshot() if _number(s["seq"]) > fault_seq]
        assert all(s["prosthesis_current_A"] == 0.0 and s["bowden_current_A"] == 0.0 for s in after)
        assert not server.command("start")["ok"], fault  # latched
    assert server.command("reset")["state"] == "idle"
    bad = server.command("inject", fault="meteor")
    assert not bad["ok"]


def test_wildcard_changes_are_refused_but_estop_reaches_every_rig(server: ServerClient) -> None:
    ok, reply = server.get("biartic/*/params", {"kappa": 0.2})
    assert not ok
    assert isinstance(reply, dict)
    assert "one rig" in str(reply["error"])
    server.command("reset")
    ok, start = server.get("biartic/*/command", {"command": "start"})
    assert ok
    assert isinstance(start, dict)
    assert not start["ok"]
    ok, estop = server.get("biartic/*/command", {"command": "estop"})
    assert isinstance(estop, dict)
    assert estop["ok"]
    assert estop["state"] == "estop"
    assert server.command("reset")["state"] == "idle"


def test_deadman_faults_the_rig_when_every_console_is_gone(tmp_path: Path) -> None:
    # a second loop on the same machine runs at normal priority, not to fight the first;
    # a loaded machine makes it overrun, so only the deadman may fault it here
    config = tmp_path / "rig.toml"
    config.write_text("[safety]\noverrun_threshold_s = 1.0\n", encoding="utf-8")
    extra = ("--config", str(config), "--deadman", "0.5", "--no-realtime")
    with running_server("deadman", *extra) as server:
        statuses = Collector()
        subscriber = server.session.declare_subscriber(server.keys.status, statuses.add_json)
        heartbeat = server.session.declare_publisher(server.keys.heartbeat("console-1"))
        try:
            for _ in range(10):
                heartbeat.put(b"{}")
                time.sleep(0.05)
            assert server.command("start")["state"] == "running"
            for _ in range(10):  # a live console keeps it running
                heartbeat.put(b"{}")
                time.sleep(0.05)
            assert server.command("marker")["state"] == "running"
            server.wait_for(lambda: server.command("marker")["state"] == "fault")
            server.wait_for(
                lambda: bool(statuses.snapshot()) and statuses.snapshot()[-1]["state"] == "fault"
            )
            faults = statuses.snapshot()[-1]["faults"]
            assert isinstance(faults, list)
            assert any("deadman" in str(f) for f in faults)
        finally:
            heartbeat.undeclare()  # type: ignore[no-untyped-call]
            subscriber.undeclare()  # type: ignore[no-untyped-call]


def test_sigterm_stops_safely_and_the_token_goes_away() -> None:
    with running_server("shutdown", "--no-realtime") as server:
        gone: list[str] = []

        def on_token(sample: zenoh.Sample) -> None:
            if sample.kind == zenoh.SampleKind.DELETE:
                gone.append(str(sample.key_expr))

        tokens = server.session.liveliness().declare_subscriber(server.keys.alive, on_token)
        try:
            assert server.command("start")["state"] == "running"
            server.process.send_signal(signal.SIGTERM)
            assert server.process.wait(10.0) == 0
            server.wait_for(lambda: gone == [server.keys.alive], timeout_s=10.0)
        finally:
            tokens.undeclare()  # type: ignore[no-untyped-call]


def test_bad_config_file_names_the_file_and_the_field(tmp_path: object) -> None:
    import subprocess  # noqa: PLC0415
    import sys  # noqa: PLC0415

    assert isinstance(tmp_path, Path)
    config = tmp_path / "rig.toml"
    config.write_text("[params]\nkappa = 1.7\n", encoding="utf-8")
    result = subprocess.run(
        [sys.executable, "-m", "biartic", "server", "--config", str(config)],
        capture_output=True, text=True, timeout=60, check=False,
    )  # fmt: skip
    assert result.returncode == 2
    assert str(config) in result.stderr
    assert "params.kappa" in result.stderr
