"""`biartic replay`: real replays of real session files (the pure parts: test_replay_clock).

The bus tests write MCAP files with SessionWriter, play them over real Zenoh sessions on
loopback (free ports) and listen with plain subscribers. A replay started `--paused`
publishes nothing until `play`, so a subscriber declared first sees every tick.
"""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import msgspec
import pytest
import zenoh
from mcap.writer import Writer

from biartic.cli import main
from contract.bus import RigKeys, zenoh_config
from contract.messages import (
    Event,
    ReplayInfo,
    Status,
    TelemetrySample,
    decode_telemetry,
)
from recordings.replay import Replay, ReplayOptions
from recordings.replay_recording import Recording
from recordings.session_reader import read_session
from tests.bus_helpers import free_port
from tests.session_files import MARKER, START, TICKS, write_session

WAIT_S = 20.0
"""How long a test waits for something that normally takes well under a second."""


@dataclass
class Listener:
    """Plain subscribers to one rig's keys, decoded, every message kept in order."""

    telemetry: list[list[TelemetrySample]] = field(default_factory=list)
    batches: list[list[TelemetrySample]] = field(default_factory=list)
    events: list[Event] = field(default_factory=list)
    statuses: list[Status] = field(default_factory=list)
    changed: threading.Condition = field(default_factory=threading.Condition)

    def subscribe(self, session: zenoh.Session, keys: RigKeys) -> list[zenoh.Subscriber[None]]:
        return [
            session.declare_subscriber(keys.telemetry, self._on_telemetry),
            session.declare_subscriber(keys.telemetry_batch, self._on_batch),
            session.declare_subscriber(keys.events, self._on_event),
            session.declare_subscriber(keys.status, self._on_status),
        ]

    def _keep(self, add: Callable[[], None]) -> None:
        with self.changed:
            add()
            self.changed.notify_all()

    def _on_telemetry(self, zsample: zenoh.Sample) -> None:
        message = decode_telemetry(zsample.payload.to_bytes())
        self._keep(lambda: self.telemetry.append(message))

    def _on_batch(self, zsample: zenoh.Sample) -> None:
        message = decode_telemetry(zsample.payload.to_bytes())
        self._keep(lambda: self.batches.append(message))

    def _on_event(self, zsample: zenoh.Sample) -> None:
        event = msgspec.json.decode(zsample.payload.to_bytes(), type=Event)
        self._keep(lambda: self.events.append(event))

    def _on_status(self, zsample: zenoh.Sample) -> None:
        status = msgspec.json.decode(zsample.payload.to_bytes(), type=Status)
        self._keep(lambda: self.statuses.append(status))

    def wait_for(self, predicate: Callable[[], bool]) -> None:
        with self.changed:
            assert self.changed.wait_for(predicate, WAIT_S), "not reached in time"

    def seqs(self, messages: list[list[TelemetrySample]]) -> list[int]:
        with self.changed:
            return [s.seq for message in messages for s in message]

    def has_seq(self, seq: int, after_jump: bool = False) -> bool:
        seqs = [s.seq for message in self.telemetry for s in message]  # caller holds the lock
        if after_jump:
            jumps = [k for k in range(1, len(seqs)) if seqs[k] != seqs[k - 1] + 1]
            return bool(jumps) and seq in seqs[jumps[0] :]
        return seq in seqs


@dataclass
class Client:
    session: zenoh.Session
    keys: RigKeys
    listener: Listener

    def control(self, request: object, key: str | None = None) -> dict[str, object]:
        body = request if isinstance(request, bytes) else json.dumps(request).encode()
        for reply in self.session.get(key or self.keys.replay, payload=body, timeout=10.0):
            assert reply.ok is not None
            answer = json.loads(reply.ok.payload.to_bytes())
            assert isinstance(answer, dict)
            return answer
        raise AssertionError("no reply")


@contextmanager
def client(endpoint: str, rig: str) -> Iterator[Client]:
    """A plain session connected to `endpoint`, subscribed, once the rig's token is seen."""
    keys = RigKeys(rig)
    session = zenoh.open(zenoh_config(connect=[endpoint]))
    alive = threading.Event()

    def on_alive(token: zenoh.Sample) -> None:
        if token.kind == zenoh.SampleKind.PUT:
            alive.set()

    listener = Listener()
    declared = [
        *listener.subscribe(session, keys),
        session.liveliness().declare_subscriber(keys.alive, on_alive, history=True),
    ]
    try:
        assert alive.wait(WAIT_S), "the replay's liveliness token did not come"
        yield Client(session, keys, listener)
    finally:
        for item in declared:
            item.undeclare()  # type: ignore[no-untyped-call]
        session.close()  # type: ignore[no-untyped-call]


@contextmanager
def replaying(path: Path, **options: object) -> Iterator[tuple[Replay, str]]:
    """A Replay of `path` in a thread of this process, listening on a free port, paused."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    settings = ReplayOptions(listen=(endpoint,), paused=True, **options)  # type: ignore[arg-type]
    with Replay(Recording(read_session(path)), settings) as replay:
        thread = threading.Thread(target=replay.run, daemon=True)
        thread.start()
        try:
            yield replay, endpoint
        finally:
            replay.stop()
            thread.join(WAIT_S)
    assert not thread.is_alive()


def test_the_replay_command_publishes_every_tick_once_as_recorded(tmp_path: Path) -> None:
    path = write_session(tmp_path / "walk.mcap")
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    argv = [
        sys.executable, "-m", "biartic", "replay", str(path), "--speed", "4", "--exit-at-end",
        "--paused", "--listen", endpoint,
    ]  # fmt: skip
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1")
    process = subprocess.Popen(argv, env=env, stderr=subprocess.PIPE, text=True)
    try:
        with client(endpoint, "replay") as rig:
            first = rig.control({"command": "position"})
            assert first == {"ok": True, "error": "", "position_s": 0.0, "seq": 0,
                             "playing": False, "speed": 4.0}  # fmt: skip
            assert rig.control({"command": "play"})["playing"] is True
            heard = rig.listener
            heard.wait_for(
                lambda: (
                    heard.has_seq(TICKS - 1)
                    and sum(map(len, heard.batches)) == TICKS
                    and any(s.replay is not None and not s.replay.playing for s in heard.statuses)
                )
            )
            _, err = process.communicate(timeout=WAIT_S)
            assert process.returncode == 0, err
            recorded = read_session(path)
            with heard.changed:
                assert all(len(message) == 1 for message in heard.telemetry)
                assert [m[0] for m in heard.telemetry] == recorded.samples  # values and all
                assert all(len(message) == 10 for message in heard.batches)
                assert [s for m in heard.batches for s in m] == recorded.samples
                assert heard.events == [START, MARKER]
                statuses = list(heard.statuses)
            replays = [s.replay for s in statuses if s.replay is not None]
            assert len(replays) == len(statuses) >= 2
            assert {s.rig for s in statuses} == {"replay"}
            assert replays[-1] == ReplayInfo(
                file="walk.mcap", position_s=2.999, start_t_s=0.0, end_t_s=2.999,
                duration_s=2.999, speed=4.0, playing=False, markers=[(1.5, "trial 3")],
            )  # fmt: skip
            assert statuses[-1].seq == TICKS - 1
            assert statuses[-1].state == "running"
        assert "end of the file" in err
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()


def test_sigterm_ends_a_playing_replay_and_withdraws_its_token(tmp_path: Path) -> None:
    path = write_session(tmp_path / "walk.mcap")
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    argv = [sys.executable, "-m", "biartic", "replay", str(path), "--listen", endpoint, "--paused"]
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1")
    process = subprocess.Popen(argv, env=env, stderr=subprocess.DEVNULL)
    gone = threading.Event()
    try:
        with client(endpoint, "replay") as rig:

            def on_token(token: zenoh.Sample) -> None:
                if token.kind == zenoh.SampleKind.DELETE:
                    gone.set()

            watch = rig.session.liveliness().declare_subscriber(rig.keys.alive, on_token)
            assert rig.control({"command": "play"})["playing"] is True
            rig.listener.wait_for(lambda: rig.listener.has_seq(10))  # playing at 1x
            process.send_signal(signal.SIGTERM)
            assert process.wait(WAIT_S) == 0
            assert gone.wait(WAIT_S)
            watch.undeclare()  # type: ignore[no-untyped-call]
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()


def test_a_seek_jumps_to_the_seek_tick_and_events_follow_it(tmp_path: Path) -> None:
    path = write_session(tmp_path / "walk.mcap")
    with (
        replaying(path, speed=4.0, rig="bench-replay") as (_, endpoint),
        client(endpoint, "bench-replay") as rig,
    ):
        reply = rig.control({"command": "seek", "t_s": 1.5})
        assert reply == {"ok": True, "error": "", "position_s": 1.5, "seq": 1500,
                         "playing": False, "speed": 4.0}  # fmt: skip
        rig.control({"command": "play"})
        heard = rig.listener
        heard.wait_for(lambda: heard.has_seq(TICKS - 1) and heard.events == [MARKER])
        assert heard.seqs(heard.telemetry) == list(range(1500, TICKS))
        heard.wait_for(lambda: sum(map(len, heard.batches)) == TICKS - 1500)
        assert heard.seqs(heard.batches) == list(range(1500, TICKS))


def test_a_seek_while_playing_jumps_back_once(tmp_path: Path) -> None:
    path = write_session(tmp_path / "walk.mcap")
    with replaying(path) as (_, endpoint), client(endpoint, "replay") as rig:
        heard = rig.listener
        assert rig.control({"command": "play"})["ok"] is True
        heard.wait_for(lambda: heard.has_seq(300))
        reply = rig.control({"command": "seek", "t_s": 0.1})
        assert (reply["ok"], reply["seq"]) == (True, 100)
        assert rig.control({"command": "speed", "speed": 10})["speed"] == 10.0
        assert rig.control({"command": "play"})["playing"] is True  # if it had ended
        heard.wait_for(lambda: heard.has_seq(TICKS - 1, after_jump=True))
        seqs = heard.seqs(heard.telemetry)
        jump = next(k for k in range(1, len(seqs)) if seqs[k] != seqs[k - 1] + 1)
        assert seqs[:jump] == list(range(jump))
        assert seqs[jump:] == list(range(100, TICKS))
        heard.wait_for(lambda: len(heard.seqs(heard.batches)) == len(seqs))
        assert heard.seqs(heard.batches) == seqs  # every tick once on both streams


def test_bad_controls_and_live_commands_are_refused_on_the_bus(tmp_path: Path) -> None:
    path = write_session(tmp_path / "walk.mcap")
    with replaying(path, rig="r1") as (_, endpoint), client(endpoint, "r1") as rig:
        assert str(rig.control(b"{oops")["error"]).startswith("payload is not valid JSON")
        refused = rig.control({"command": "speed", "speed": math.nan})
        assert refused["ok"] is False
        assert refused["error"] == "speed: must be finite, got nan"
        assert refused["speed"] == 1.0
        refused = rig.control({"command": "seek", "t_s": 3.5})
        assert refused["error"] == "t_s: 3.5 is outside [0, 2.999] s"
        assert refused["position_s"] == 0.0
        wildcard = rig.control({"command": "pause"}, key="biartic/*/replay")
        assert wildcard["ok"] is False
        assert "must name one rig (biartic/r1/replay)" in str(wildcard["error"])
        assert rig.control({"command": "position"}, key="biartic/*/replay")["ok"] is True
        for name in ("start", "estop"):
            answer = rig.control({"command": name}, key=rig.keys.command)
            assert answer["ok"] is False
            assert "is a replay of walk.mcap" in str(answer["error"])
        assert not list(rig.session.get(rig.keys.params, timeout=1.0))  # not served
        assert not rig.listener.telemetry  # nothing played


@contextmanager
def live_rig(rig: str) -> Iterator[str]:
    """A session listening on a free port that holds `rig`'s liveliness token, as a server."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    session = zenoh.open(zenoh_config(listen=[endpoint]))
    token = session.liveliness().declare_token(RigKeys(rig).alive)
    try:
        yield endpoint
    finally:
        token.undeclare()  # type: ignore[no-untyped-call]
        session.close()  # type: ignore[no-untyped-call]


def test_a_live_rigs_name_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = write_session(tmp_path / "walk.mcap", ticks=100)
    with live_rig("demo") as endpoint:
        argv = ["replay", str(path), "--rig", "demo", "--connect", endpoint, "--exit-at-end"]
        assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("biartic replay: error: rig 'demo' is live")
    assert "biartic/demo/alive" in err
    assert err.count("\n") == 1


def test_a_rig_name_another_replay_plays_is_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = write_session(tmp_path / "walk.mcap", ticks=100)
    with replaying(path, rig="demo") as (_, endpoint):
        argv = ["replay", str(path), "--rig", "demo", "--connect", endpoint, "--exit-at-end"]
        assert main(argv) == 2
    assert "rig 'demo' is being replayed already" in capsys.readouterr().err


def test_a_file_cut_short_is_replayed_up_to_the_cut(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = write_session(tmp_path / "walk.mcap", sync_every=500)
    data = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) * 6 // 10])
    samples = len(read_session(cut).samples)
    assert 0 < samples < TICKS
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    argv = ["replay", str(cut), "--listen", endpoint, "--speed", "10", "--exit-at-end"]
    assert main(argv) == 0
    err = capsys.readouterr().err
    assert f"biartic replay: warning: {cut}: " in err
    assert f"replaying the {samples} samples before the cut" in err
    assert "end of the file" in err


def _foreign_mcap(path: Path) -> Path:
    with path.open("wb") as stream:
        writer = Writer(stream)
        writer.start(profile="ros2", library="test")
        writer.finish()  # type: ignore[no-untyped-call]
    return path


@pytest.mark.parametrize(
    ("make", "problem"),
    [
        (lambda p: p, "No such file or directory"),
        (lambda p: (p.write_text("time,torque\n0,1\n"), p)[1], "not an MCAP file"),
        (_foreign_mcap, "not a biartic session (MCAP profile 'ros2')"),
    ],
    ids=["missing", "not-mcap", "foreign-mcap"],
)
def test_a_file_that_is_not_a_session_exits_2_naming_it(
    make: Callable[[Path], Path], problem: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = make(tmp_path / "trial.mcap")
    assert main(["replay", str(path), "--exit-at-end"]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"biartic replay: error: {path}: ")
    assert problem in err
    assert err.count("\n") == 1


@pytest.mark.parametrize(
    ("args", "problem"),
    [
        (["--speed", "20"], "--speed 20 must be within [0.1, 10]"),
        (["--speed", "nan"], "argument --speed:"),
        (["--rig", "a/b"], "rig name 'a/b'"),
    ],
)
def test_bad_arguments_exit_2_naming_them(
    args: list[str], problem: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = write_session(tmp_path / "walk.mcap", ticks=10)
    assert main(["replay", str(path), *args]) == 2
    assert problem in capsys.readouterr().err
