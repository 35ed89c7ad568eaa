"""The recorder as a real process against a real server: sessions to MCAP, every tick.

`biartic up --record` records a 20 s session: every seq once, every channel with its
JSON schema, the metadata and the design, readable with the `mcap` library, the same
values the bus carried, and `biartic report` of it gives the stride metrics of exactly
those values. A recorder killed with SIGKILL leaves a file that reads up
to its last second and that `biartic recover` makes whole; a full disk or a directory
that cannot be written is an error in the recorder's status while the rig runs on.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import msgspec
import pytest
import zenoh
from mcap.reader import make_reader

from contract.bus import RigKeys, zenoh_config
from contract.messages import TelemetrySample
from contract.metrics import columns_from_samples, stride_metrics
from recordings.format import CHANNELS, DESIGN_ATTACHMENT, SESSION_METADATA
from recordings.session_reader import read_session
from tests.bus_helpers import Collector, ServerClient, free_port, running_server
from tests.process_helpers import WALKING_STALL_LIMIT, stop_process, wait_until

pytestmark = pytest.mark.slow

SESSION_S = 20.0


def _seqs(samples: list[dict[str, object]]) -> list[int]:
    return [int(str(s["seq"])) for s in samples]


MOTOR_STATE_FIELDS = (
    "prosthesis_motor_angle_rad",
    "prosthesis_motor_velocity_rad_s",
    "prosthesis_current_measured_A",
    "bowden_motor_angle_rad",
    "bowden_motor_velocity_rad_s",
    "bowden_current_measured_A",
)


def _recorder_status(collector: Collector) -> dict[str, object] | None:
    statuses = collector.snapshot()
    return statuses[-1] if statuses else None


def test_up_record_writes_a_session_with_every_tick(tmp_path: Path) -> None:
    port, rig = free_port(), "recup"
    endpoint = f"tcp/127.0.0.1:{port}"
    out = tmp_path / "sessions"
    argv = [
        sys.executable, "-m", "biartic", "up", "--headless", "--record", "--rig", rig,
        *WALKING_STALL_LIMIT,
        "--endpoint", endpoint, "--out", str(out),
    ]  # fmt: skip
    up = subprocess.Popen(argv, env=dict(os.environ, OPENBLAS_NUM_THREADS="1"))
    session = zenoh.open(zenoh_config(connect=[endpoint]))
    keys = RigKeys(rig)
    telemetry, recorder = Collector(), Collector()
    subscribers = [
        session.declare_subscriber(keys.telemetry, telemetry.add_json),
        session.declare_subscriber(keys.recorder_status, recorder.add_json),
    ]
    client = ServerClient(up, session, keys)
    try:
        wait_until(lambda: len(telemetry.snapshot()) > 0 and _recorder_status(recorder), 90.0)
        client.command("start")
        started = len(telemetry.snapshot())
        wait_until(lambda: len(telemetry.snapshot()) - started > SESSION_S * 1000, 60.0)
        client.command("marker", text="halfway there")
        client.command("stop")
        wait_until(lambda: client.command("marker")["state"] == "idle")
        wait_until(lambda: (_recorder_status(recorder) or {}).get("state") == "waiting")
        status = _recorder_status(recorder)
        assert status is not None
        path = Path(str(status["file"]))
        assert path.parent == out
        assert status["dropped"] == 0
    finally:
        for subscriber in subscribers:
            subscriber.undeclare()  # type: ignore[no-untyped-call]
        stop_process(up)
        session.close()  # type: ignore[no-untyped-call]

    with path.open("rb") as stream:
        reader = make_reader(stream)
        summary = reader.get_summary()
        assert summary is not None
        topics = {channel.topic: channel for channel in summary.channels.values()}
        assert set(topics) == {f"biartic/{rig}/{leaf}" for leaf in CHANNELS}
        for channel in topics.values():
            schema = summary.schemas[channel.schema_id]
            assert schema.encoding == "jsonschema"
            assert json.loads(schema.data)["$ref"].startswith("#/$defs/")
            assert channel.message_encoding == "json"
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
        assert metadata[SESSION_METADATA]["rig"] == rig
        assert json.loads(metadata[SESSION_METADATA]["start_params"])["kappa"] == 0.3
        assert [a.name for a in reader.iter_attachments()] == [DESIGN_ATTACHMENT]

    recorded = read_session(path)
    assert recorded.complete
    seqs = [s.seq for s in recorded.samples]
    assert seqs == list(range(seqs[0], seqs[0] + len(seqs)))  # every seq once, in order
    assert len(seqs) > SESSION_S * 1000
    live = {int(str(s["seq"])): s for s in telemetry.snapshot()}
    for sample in recorded.samples[:: len(seqs) // 50]:
        assert live[sample.seq]["ankle_torque_Nm"] == sample.ankle_torque_Nm
    # the drives' own motor-side state, for identification: carried and recorded alike
    for name in MOTOR_STATE_FIELDS:
        values = [getattr(sample, name) for sample in recorded.samples]
        assert max(abs(v) for v in values) > 0.0, name
        for sample in recorded.samples[:: len(seqs) // 50]:
            assert live[sample.seq][name] == getattr(sample, name)
    assert recorded.events[0].state == "running"
    assert any(e.kind == "marker" and e.detail == "halfway there" for e in recorded.events)
    assert recorded.metadata["biartic.result"]["gaps"] == "0"
    assert recorded.design is not None
    assert "ankle" in recorded.design

    # the report of the file: the metrics of what the bus carried in the same ticks
    out = tmp_path / "report"
    done = subprocess.run(
        [sys.executable, "-m", "biartic", "report", str(path), "--out", str(out)],
        capture_output=True,
        check=False,
    )
    assert done.returncode == 0, done.stderr
    reported = json.loads((out / "metrics.json").read_text())["summary"]
    same_ticks = [msgspec.convert(live[seq], TelemetrySample) for seq in seqs]
    toe_off = float(recorded.metadata[SESSION_METADATA]["toe_off_phase"])
    expected = stride_metrics(columns_from_samples(same_ticks), None, toe_off_phase=toe_off)
    assert expected.summary.strides >= 10
    assert reported == msgspec.to_builtins(expected.summary)


@pytest.fixture(scope="module")
def server() -> Iterator[ServerClient]:
    with running_server("rectest") as client:
        client.command("start")
        yield client


def _recorder(server: ServerClient, out: Path) -> subprocess.Popen[bytes]:
    argv = server.process.args
    assert isinstance(argv, list)
    endpoint = str(argv[argv.index("--listen") + 1])
    return subprocess.Popen(
        [sys.executable, "-m", "biartic", "record", "--rig", "rectest", "--out", str(out),
         "--connect", endpoint],
        env=dict(os.environ, OPENBLAS_NUM_THREADS="1"),
    )  # fmt: skip


def test_a_session_names_the_device_parameter_file_the_rig_runs_with(tmp_path: Path) -> None:
    """The status says which file the controllers were designed from; each session's
    metadata says it too. The file restates a nominal value: the designs are cached."""
    params = tmp_path / "device-params.toml"
    params.write_text(
        "[identification]\nrecording = 'bench.mcap'\n"
        "[ankle]\ntorque_constant_Nm_per_A = { value = 0.0335, source = 'data sheet' }\n",
        encoding="utf-8",
    )
    named = f"{params}: ankle.torque_constant_Nm_per_A (identified from bench.mcap)"
    out = tmp_path / "sessions"
    with running_server("recparams", "--device-params", str(params)) as server:
        statuses = Collector()
        watched = server.session.declare_subscriber(server.keys.status, statuses.add_json)
        try:
            wait_until(lambda: len(statuses.snapshot()) > 0)
        finally:
            watched.undeclare()  # type: ignore[no-untyped-call]
        drivers = statuses.snapshot()[-1]["drivers"]
        assert isinstance(drivers, dict)
        assert drivers["device_params"] == named
        server.command("start")
        argv = server.process.args
        assert isinstance(argv, list)
        endpoint = str(argv[argv.index("--listen") + 1])
        # up while the rig runs: its session starts with the first status it gets
        recorder = subprocess.Popen(
            [sys.executable, "-m", "biartic", "record", "--rig", "recparams", "--out", str(out),
             "--connect", endpoint],
            env=dict(os.environ, OPENBLAS_NUM_THREADS="1"),
        )  # fmt: skip
        try:
            wait_until(lambda: len(list(out.glob("*.mcap"))) == 1, 60.0)
        finally:
            stop_process(recorder)
    (path,) = out.glob("*.mcap")
    assert read_session(path).metadata[SESSION_METADATA]["device_params"] == named


def _watch_recorder(server: ServerClient) -> tuple[Collector, zenoh.Subscriber[None]]:
    collector = Collector()
    subscriber = server.session.declare_subscriber(server.keys.recorder_status, collector.add_json)
    return collector, subscriber


def test_a_recorder_killed_mid_session_leaves_a_file_that_recovers(
    server: ServerClient, tmp_path: Path
) -> None:
    statuses, subscriber = _watch_recorder(server)
    recorder = _recorder(server, tmp_path)
    try:
        # the recorder comes up while the rig runs: its session starts at once
        wait_until(
            lambda: float(str((_recorder_status(statuses) or {}).get("duration_s", 0))) > 4.0
        )
        written_s = float(str((_recorder_status(statuses) or {})["duration_s"]))
        recorder.send_signal(signal.SIGKILL)
        recorder.wait()
    finally:
        subscriber.undeclare()  # type: ignore[no-untyped-call]
        stop_process(recorder)
    (path,) = tmp_path.glob("*.mcap")
    cut = read_session(path)
    assert not cut.complete
    assert cut.problem
    seqs = [s.seq for s in cut.samples]
    assert seqs == list(range(seqs[0], seqs[0] + len(seqs)))
    # at most the last second is lost, and the status it had published was up to 0.5 s old
    assert cut.samples[-1].t_s - cut.samples[0].t_s >= written_s - 1.0 - 0.5
    done = subprocess.run(
        [sys.executable, "-m", "biartic", "recover", str(path)], capture_output=True, check=False
    )
    assert done.returncode == 0, done.stderr
    whole = read_session(path.with_name(f"{path.stem}.recovered.mcap"))
    assert whole.complete
    assert [s.seq for s in whole.samples] == seqs
    assert whole.metadata["biartic.result"]["ended"].startswith("recovered from")


def _rig_runs_on(server: ServerClient) -> None:
    state = server.command("marker")
    assert state["state"] == "running"
    before = int(str(state["seq"]))
    wait_until(lambda: int(str(server.command("marker")["seq"])) > before + 500)


def test_a_directory_that_cannot_be_written_is_an_error_the_rig_runs_on(
    server: ServerClient, tmp_path: Path
) -> None:
    blocker = tmp_path / "a-file"
    blocker.write_text("not a directory")
    statuses, subscriber = _watch_recorder(server)
    recorder = _recorder(server, blocker / "sessions")
    try:
        wait_until(lambda: (_recorder_status(statuses) or {}).get("state") == "error")
        error = str((_recorder_status(statuses) or {})["error"])
        assert "cannot write a session in" in error
        assert str(blocker / "sessions") in error
        _rig_runs_on(server)
        assert recorder.poll() is None
    finally:
        subscriber.undeclare()  # type: ignore[no-untyped-call]
        stop_process(recorder)


@pytest.fixture
def small_disk(tmp_path: Path) -> Iterator[Path]:
    mount_point = tmp_path / "small"
    mount_point.mkdir()
    done = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", "size=512k", "tmpfs", str(mount_point)],
        capture_output=True,
        check=False,
    )
    if done.returncode != 0:
        pytest.skip(f"cannot mount a small tmpfs here: {done.stderr.decode().strip()}")
    try:
        yield mount_point
    finally:
        subprocess.run(["umount", str(mount_point)], check=False)


def test_a_full_disk_is_an_error_the_rig_runs_on(server: ServerClient, small_disk: Path) -> None:
    statuses, subscriber = _watch_recorder(server)
    recorder = _recorder(server, small_disk)
    try:
        wait_until(lambda: (_recorder_status(statuses) or {}).get("state") == "error", 60.0)
        error = str((_recorder_status(statuses) or {})["error"])
        assert "disk full" in error
        _rig_runs_on(server)
        assert recorder.poll() is None
    finally:
        subscriber.undeclare()  # type: ignore[no-untyped-call]
        stop_process(recorder)
    (path,) = small_disk.glob("*.mcap")
    kept = read_session(path)  # what fitted reads back, tick by tick
    seqs = [s.seq for s in kept.samples]
    assert seqs, "the disk holds at least a second of samples before it is full"
    assert seqs == list(range(seqs[0], seqs[0] + len(seqs)))


def test_an_experiment_is_recorded_as_a_session_of_its_own(tmp_path: Path) -> None:
    """The recorder opens a session at the experiment state, as at a start, and closes
    it at the idle that ends the experiment: one file with the experiment's events."""
    out = tmp_path / "sessions"
    with running_server("recexp") as server:
        argv = server.process.args
        assert isinstance(argv, list)
        endpoint = str(argv[argv.index("--listen") + 1])
        recorder = subprocess.Popen(
            [sys.executable, "-m", "biartic", "record", "--rig", "recexp", "--out", str(out),
             "--connect", endpoint],
            env=dict(os.environ, OPENBLAS_NUM_THREADS="1"),
        )  # fmt: skip
        statuses = Collector()
        watched = server.session.declare_subscriber(
            RigKeys("recexp").recorder_status, statuses.add_json
        )
        try:
            wait_until(lambda: len(statuses.snapshot()) > 0, 30.0)
            reply = server.command("experiment", name="ankle-steps")
            assert reply["ok"], reply
            wait_until(lambda: server.command("marker", text="state?")["state"] == "idle", 60.0)
            wait_until(lambda: statuses.snapshot()[-1]["state"] != "recording", 30.0)
        finally:
            watched.undeclare()  # type: ignore[no-untyped-call]
            stop_process(recorder)
    (path,) = out.glob("*.mcap")
    session = read_session(path)
    assert session.complete
    details = [e.detail for e in session.events if e.kind == "experiment"]
    assert details[0].startswith("begin ankle-steps")
    assert details[-1] == "end ankle-steps: done"
    assert sum(d.startswith("step ankle-steps") for d in details) == 6


def test_a_server_killed_mid_session_ends_the_session_as_server_lost(tmp_path: Path) -> None:
    """SIGKILL leaves no time for a last event: the server's liveliness token goes with
    its link, and the recorder ends the session then, with every tick it was sent."""
    out = tmp_path / "sessions"
    telemetry = Collector()
    with running_server("reclost") as server:
        heard = server.session.declare_subscriber(server.keys.telemetry_batch, telemetry.add_json)
        statuses, watched = _watch_recorder(server)
        argv = server.process.args
        assert isinstance(argv, list)
        endpoint = str(argv[argv.index("--listen") + 1])
        recorder = subprocess.Popen(
            [sys.executable, "-m", "biartic", "record", "--rig", "reclost", "--out", str(out),
             "--connect", endpoint],
            env=dict(os.environ, OPENBLAS_NUM_THREADS="1"),
        )  # fmt: skip
        try:
            wait_until(lambda: (_recorder_status(statuses) or {}).get("state") == "waiting", 60.0)
            server.command("start")
            wait_until(
                lambda: float(str((_recorder_status(statuses) or {}).get("duration_s", 0))) > 2.0
            )
            server.process.send_signal(signal.SIGKILL)
            server.process.wait()
            wait_until(lambda: (_recorder_status(statuses) or {}).get("state") == "waiting", 30.0)
        finally:
            heard.undeclare()  # type: ignore[no-untyped-call]
            watched.undeclare()  # type: ignore[no-untyped-call]
            stop_process(recorder)
    (path,) = out.glob("*.mcap")
    session = read_session(path)
    assert session.complete
    assert session.metadata["biartic.result"]["ended"] == "server lost"
    seqs = [s.seq for s in session.samples]
    assert seqs == list(range(seqs[0], seqs[0] + len(seqs)))
    sent = [int(str(s["seq"])) for s in telemetry.snapshot()]
    assert seqs[-1] == max(sent)  # every tick the server published, up to its last
