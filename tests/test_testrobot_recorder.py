"""The test robot's sessions over the bus: replayed, and recorded by the real recorder, from
a small publisher of a robot's messages and from a real robot server.

Zenoh sessions on loopback; the samples and files of tests/robot_sessions.py.
"""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import msgspec
import pytest
import zenoh

from contract.bus import RigKeys, zenoh_config
from contract.messages import (
    RecorderStatus,
    Status,
)
from contract.rig_types import decode_samples
from contract.states import RigState
from contract.testrobot import RIG_TYPE, RobotSample
from recordings.format import SESSION_METADATA
from recordings.recorder import Recorder, RecorderOptions
from recordings.replay import Replay, ReplayOptions
from recordings.replay_recording import Recording
from recordings.session_reader import read_session
from tests.bus_helpers import Collector, free_port, running_server
from tests.robot_sessions import (
    EXAMPLE,
    PARAMS,
    PERIOD_S,
    WAIT_S,
    close_to,
    expected_metrics,
    robot_samples,
    robot_status,
    run_report,
    state_event,
    write_robot_session,
)


@pytest.fixture(scope="module")
def walked() -> list[RobotSample]:
    return robot_samples()


# replay ----------------------------------------------------------------------------------


@dataclass
class Heard:
    """What a plain subscriber to a robot rig's keys received, decoded, in order."""

    telemetry: list[RobotSample] = field(default_factory=list)
    batches: list[RobotSample] = field(default_factory=list)
    statuses: list[Status] = field(default_factory=list)
    changed: threading.Condition = field(default_factory=threading.Condition)

    def keep(self, add: Callable[[], None]) -> None:
        with self.changed:
            add()
            self.changed.notify_all()

    def wait_for(self, predicate: Callable[[], bool]) -> None:
        with self.changed:
            assert self.changed.wait_for(predicate, WAIT_S), "not reached in time"


@contextmanager
def robot_listener(endpoint: str, rig: str) -> Iterator[Heard]:
    keys, heard = RigKeys(rig), Heard()
    session = zenoh.open(zenoh_config(connect=[endpoint]))

    def on_telemetry(sample: zenoh.Sample) -> None:
        decoded = decode_samples(sample.payload.to_bytes(), RIG_TYPE)
        heard.keep(lambda: heard.telemetry.extend(decoded))

    def on_batch(sample: zenoh.Sample) -> None:
        decoded = decode_samples(sample.payload.to_bytes(), RIG_TYPE)
        heard.keep(lambda: heard.batches.extend(decoded))

    def on_status(sample: zenoh.Sample) -> None:
        status = msgspec.json.decode(sample.payload.to_bytes(), type=Status)
        heard.keep(lambda: heard.statuses.append(status))

    declared = [
        session.declare_subscriber(keys.telemetry, on_telemetry),
        session.declare_subscriber(keys.telemetry_batch, on_batch),
        session.declare_subscriber(keys.status, on_status),
    ]
    try:
        yield heard
    finally:
        for subscriber in declared:
            subscriber.undeclare()  # type: ignore[no-untyped-call]
        session.close()  # type: ignore[no-untyped-call]


def _control(endpoint: str, rig: str, request: dict[str, object]) -> dict[str, object]:
    session = zenoh.open(zenoh_config(connect=[endpoint]))
    try:
        payload = json.dumps(request).encode()
        for reply in session.get(RigKeys(rig).replay, payload=payload, timeout=10.0):
            assert reply.ok is not None
            answer: dict[str, object] = json.loads(reply.ok.payload.to_bytes())
            return answer
    finally:
        session.close()  # type: ignore[no-untyped-call]
    raise AssertionError("no reply")


@pytest.mark.parametrize("statuses", [True, False], ids=["recorded-status", "no-status"])
def test_a_replay_publishes_robot_samples_without_a_gap_and_a_robot_status(
    walked: list[RobotSample], tmp_path: Path, statuses: bool
) -> None:
    samples = walked[:3000]
    path = write_robot_session(tmp_path / "hip.mcap", samples, statuses=statuses)
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    options = ReplayOptions(rig="hip-replay", speed=10.0, listen=(endpoint,), paused=True)
    with Replay(Recording(read_session(path)), options) as replay:
        thread = threading.Thread(target=replay.run, daemon=True)
        thread.start()
        try:
            with robot_listener(endpoint, "hip-replay") as heard:
                heard.wait_for(lambda: bool(heard.statuses))  # subscribed, and paused
                assert _control(endpoint, "hip-replay", {"command": "play"})["playing"] is True
                heard.wait_for(
                    lambda: (
                        len(heard.telemetry) == len(samples) == len(heard.batches)
                        and any(
                            s.replay is not None and not s.replay.playing for s in heard.statuses
                        )
                    )
                )
                with heard.changed:
                    assert [s.seq for s in heard.telemetry] == list(range(len(samples)))
                    assert heard.telemetry == samples
                    assert heard.batches == samples
                    played = list(heard.statuses)
        finally:
            replay.stop()
            thread.join(WAIT_S)
    assert {s.rig_type for s in played} == {RIG_TYPE}
    assert {s.rig for s in played} == {"hip-replay"}
    assert played[-1].state == RigState.RUNNING
    assert played[-1].params == PARAMS


# the recorder ----------------------------------------------------------------------------


def paced(batches: range) -> Iterator[int]:
    """The first seq of each batch when a rig at twice real time would publish it.

    A server publishes events and telemetry as its ticks come, and the bus does not keep
    the order between its keys; a burst of seconds of both would reach the recorder in
    an order no rig sends.
    """
    deadline_s = time.monotonic()
    for first in batches:
        deadline_s += 0.5 * batches.step * PERIOD_S
        time.sleep(max(deadline_s - time.monotonic(), 0.0))
        yield first


@contextmanager
def robot_rig(rig: str) -> Iterator[tuple[str, zenoh.Session]]:
    """A session listening on a free port, where the test publishes as a robot's server."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    session = zenoh.open(zenoh_config(listen=[endpoint]))
    try:
        yield endpoint, session
    finally:
        session.close()  # type: ignore[no-untyped-call]


def test_the_recorder_writes_a_robots_homing_and_its_walk_as_robot_sessions(
    walked: list[RobotSample], tmp_path: Path
) -> None:
    keys = RigKeys("hip")
    block = zenoh.CongestionControl.BLOCK
    with robot_rig("hip") as (endpoint, rig):
        recorder = Recorder(RecorderOptions(rig="hip", directory=tmp_path, connect=(endpoint,)))
        statuses: list[RecorderStatus] = []
        seen = threading.Condition()

        def on_recorder(sample: zenoh.Sample) -> None:
            with seen:
                statuses.append(msgspec.json.decode(sample.payload.to_bytes(), type=RecorderStatus))
                seen.notify_all()

        watch = rig.declare_subscriber(keys.recorder_status, on_recorder)
        thread = threading.Thread(target=recorder.run, daemon=True)
        thread.start()
        try:
            with seen:
                assert seen.wait_for(lambda: bool(statuses), WAIT_S)  # connected
            batches = rig.declare_publisher(keys.telemetry_batch, congestion_control=block)
            events = rig.declare_publisher(keys.events, congestion_control=block)
            status = rig.declare_publisher(keys.status, congestion_control=block)
            homing = [
                (100, state_event(100, RigState.HOMING, "idle -> homing: home by test")),
                (900, state_event(900, RigState.IDLE, "homing -> idle: homed")),
                (1500, state_event(1500, RigState.RUNNING, "idle -> running: start by test")),
                (2500, state_event(2500, RigState.STOPPING, "running -> stopping: stop by test")),
                (3000, state_event(3000, RigState.IDLE, "stopping -> idle: stopped")),
            ]
            # no status before the homing starts: its session waits for the rig's type, and
            # the telemetry until then is kept, undecoded, for its pre-roll
            for first in paced(range(0, 3200, 10)):
                if first == 300:
                    status.put(msgspec.json.encode(robot_status(first, RigState.HOMING)))
                for seq, event in homing:
                    if first <= seq < first + 10:
                        events.put(msgspec.json.encode(event))
                batches.put(msgspec.json.encode(walked[first : first + 10]))
            with seen:
                assert seen.wait_for(
                    lambda: statuses[-1].state == "waiting" and statuses[-1].samples > 1500,
                    WAIT_S,
                ), statuses[-1]
        finally:
            recorder.stop()
            thread.join(WAIT_S)
            recorder.close()
            watch.undeclare()  # type: ignore[no-untyped-call]
    files = sorted(tmp_path.glob("hip_*.mcap"), key=lambda p: p.stat().st_mtime_ns)
    assert len(files) == 2
    homed, walk = (read_session(path) for path in files)
    for session in (homed, walk):
        assert session.complete
        assert session.rig_type == RIG_TYPE
        assert session.metadata[SESSION_METADATA]["rig_type"] == RIG_TYPE
        assert session.metadata["biartic.result"]["ended"] == "stopped"
    # from the start's tick to the end's; the batch that holds the end's tick may come
    # before its event, and then the session keeps that batch whole
    for session, start, end in ((homed, 100, 900), (walk, 1500, 3000)):
        ticks = len(session.samples)
        assert end - start < ticks <= end - start + 10
        assert session.samples == walked[start : start + ticks]
    assert [e.state for e in walk.events] == [RigState.STOPPING, RigState.IDLE]
    assert [s.state for s in homed.statuses] == [RigState.HOMING]


# a real robot server -----------------------------------------------------------------------


def _latest(statuses: Collector) -> Status:
    return msgspec.convert(statuses.snapshot()[-1], Status)


def test_the_recorder_records_a_robot_servers_homing_and_walk_and_the_report_reads_it(
    tmp_path: Path,
) -> None:
    out = tmp_path / "sessions"
    statuses, recorded = Collector(), Collector()
    with running_server("testrobot", "--config", str(EXAMPLE)) as server:
        keys = server.keys
        argv = server.process.args
        assert isinstance(argv, list)
        endpoint = str(argv[argv.index("--listen") + 1])
        server.session.declare_subscriber(keys.status, statuses.add_json)
        server.session.declare_subscriber(keys.recorder_status, recorded.add_json)
        recorder = Recorder(RecorderOptions(rig="testrobot", directory=out, connect=(endpoint,)))
        thread = threading.Thread(target=recorder.run, daemon=True)
        thread.start()
        try:
            server.wait_for(lambda: recorded.snapshot() and statuses.snapshot())
            assert server.command("home")["ok"] is True
            server.wait_for(lambda: _latest(statuses).drivers.get("homed") == "yes", 60.0)
            server.wait_for(lambda: _latest(statuses).state == "idle")
            assert server.command("start")["ok"] is True
            started = _latest(statuses).seq
            server.wait_for(lambda: _latest(statuses).seq > started + 4000)  # three wraps
            assert server.command("stop")["ok"] is True
            server.wait_for(lambda: _latest(statuses).state == "idle")

            def walk_recorded() -> bool:
                shown = msgspec.convert(recorded.snapshot()[-1], RecorderStatus)
                return shown.state == "waiting" and shown.samples > 4000

            server.wait_for(walk_recorded)  # the second session closed
        finally:
            recorder.stop()
            thread.join(WAIT_S)
            recorder.close()
    homing, walk = (
        read_session(path)
        for path in sorted(out.glob("*.mcap"), key=lambda p: p.stat().st_mtime_ns)
    )
    for session in (homing, walk):
        assert session.complete
        assert session.rig_type == RIG_TYPE
        assert {s.rig_type for s in session.statuses} == {RIG_TYPE}
        seqs = [s.seq for s in session.samples]
        assert seqs == list(range(seqs[0], seqs[0] + len(seqs)))  # every tick once
    assert homing.samples[-1].seq < walk.samples[0].seq
    assert homing.events[-1].state == RigState.IDLE  # homed: the homing's session ends
    assert homing.metadata["biartic.result"]["ended"] == "stopped"
    assert [e.state for e in walk.events if e.kind == "state"][-2:] == [
        RigState.STOPPING,
        RigState.IDLE,
    ]
    assert len(walk.samples) > 4000
    code, text, err = run_report(walk.path, tmp_path / "report")
    assert code == 0, err
    summary = json.loads((tmp_path / "report" / "metrics.json").read_text())["summary"]
    expected = expected_metrics(walk.samples_of(RobotSample))
    del expected["peaks"], expected["starts"]
    assert summary == close_to(expected)
    assert summary["strides"] >= 2
    assert "(rig type testrobot)" in text.splitlines()[0]
