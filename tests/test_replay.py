"""`biartic replay`: the pure clock and controls, and real replays of real session files.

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
from hypothesis import given
from hypothesis import strategies as st
from mcap.writer import Writer

from biartic.bus import RigKeys, zenoh_config
from biartic.cli import main
from biartic.messages import (
    Event,
    LoopTiming,
    ParamInfo,
    ReplayInfo,
    Status,
    TelemetrySample,
    decode_telemetry,
)
from recordings.format import ParamSet
from recordings.replay import Replay, ReplayOptions
from recordings.replay_clock import Control, ReplayClock, parse_control
from recordings.replay_recording import Recording
from recordings.session_reader import Session, read_session
from recordings.session_writer import SessionWriter
from tests.bus_helpers import free_port

WAIT_S = 20.0
"""How long a test waits for something that normally takes well under a second."""
TICKS = 3000
MARKER = Event(seq=1500, kind="marker", detail="trial 3", t_s=1.5, who="test", state="running")
START = Event(
    seq=100, kind="state", detail="idle -> running: start by test", t_s=0.1, state="running"
)


# --- files --------------------------------------------------------------------------------


def sample(seq: int) -> TelemetrySample:
    """A tick whose every value depends on its seq, so a mix-up cannot go unseen."""
    x = math.sin(0.01 * seq)
    return TelemetrySample(
        seq=seq, t_s=seq * 0.001, gait_phase=(seq % 1000) / 1000, touchdown=seq % 1000 == 0,
        stride_time_s=1.0 + 1e-6 * seq, ankle_angle_rad=0.2 * x, ankle_angle_ref_rad=0.21 * x,
        normative_torque_Nm=100.0 * x, ankle_torque_ref_Nm=90.0 * x, ankle_torque_Nm=89.0 * x,
        prosthesis_torque_des_Nm=63.0 * x, prosthesis_torque_Nm=62.5 * x,
        bowden_force_des_N=300.0 * x, bowden_force_N=299.0 * x, knee_torque_Nm=12.0 * x,
        knee_angle_rad=0.3 * x, shank_angular_velocity_rad_s=2.0 * x,
        prosthesis_current_A=5.0 * x, bowden_current_A=4.0 * x, kappa=0.3,
        tick_monotonic_ns=10**9 + seq * 10**6,
    )  # fmt: skip


def status(seq: int, state: str = "running") -> Status:
    timing = LoopTiming(
        ticks=0, lateness_p50_us=0.0, lateness_p99_us=0.0, lateness_max_us=0.0, overruns=0,
        compute_p99_us=0.0,
    )  # fmt: skip
    return Status(
        rig="demo", server_version="0.3.0", state=state, faults=[], params={}, seq=seq,
        uptime_s=seq * 0.001, loop_last_second=timing, loop_since_start=timing,
        realtime={}, drivers={"kind": "simulated"}, telemetry_dropped=0, consoles=1,
        deadman_timeout_s=None,
    )  # fmt: skip


def write_session(path: Path, ticks: int = TICKS, *, sync_every: int = 0) -> Path:
    """A session of `ticks` samples with a start and a marker event and a status per 0.5 s.

    `sync_every` closes a chunk every so many samples, so a cut file keeps the earlier ones.
    """
    writer = SessionWriter(
        path, "demo", software_version="0.1.0", server_version="0.3.0", mode="manual",
        start_params={"kappa": 0.3}, user_mass_kg=85.0,
    )  # fmt: skip
    step = sync_every or ticks
    for first in range(0, ticks, step):
        writer.add_samples([sample(seq) for seq in range(first, min(first + step, ticks))])
        for seq in range(first, min(first + step, ticks), 500):
            writer.add_status(status(seq))
        for event in (START, MARKER):
            if first <= event.seq < first + step:
                writer.add_event(event)
        if sync_every:
            writer.sync()
    writer.close("stopped")
    return path


# --- the clock, pure ----------------------------------------------------------------------

TIMES = [seq * 0.001 for seq in range(TICKS)]


def test_nothing_is_due_while_paused() -> None:
    clock = ReplayClock(TIMES)
    assert not clock.playing
    assert list(clock.take_due(1e6)) == []
    assert clock.wake_at(1e6) is None
    assert clock.playhead_s(1e6) == 0.0


def test_ticks_fall_due_at_their_deadlines_and_a_late_wake_catches_up() -> None:
    clock = ReplayClock(TIMES)
    clock.play(100.0)
    assert list(clock.take_due(100.0)) == [0]
    assert list(clock.take_due(100.0005)) == []
    assert clock.wake_at(100.0005) == pytest.approx(100.001)
    assert list(clock.take_due(100.001)) == [1]
    assert list(clock.take_due(100.0105)) == list(range(2, 11))  # late: all at once
    assert clock.wake_at(100.0105) == pytest.approx(100.011)  # deadlines do not slip
    assert list(clock.take_due(100.5, limit=100)) == list(range(11, 111))
    assert clock.wake_at(100.5) == pytest.approx(100.111)


def test_speed_scales_the_deadlines_and_keeps_the_playhead() -> None:
    clock = ReplayClock(TIMES, speed=4.0)
    clock.play(0.0)
    assert list(clock.take_due(0.001)) == [0, 1, 2, 3, 4]
    assert clock.wake_at(0.001) == pytest.approx(0.00125)
    clock.set_speed(0.5, 0.1)
    assert clock.playhead_s(0.1) == pytest.approx(0.4)
    assert clock.playhead_s(0.3) == pytest.approx(0.5)
    with pytest.raises(ValueError, match="speed"):
        clock.set_speed(20.0, 0.3)
    assert clock.speed == 0.5


def test_pause_holds_the_playhead_and_play_goes_on_from_it() -> None:
    clock = ReplayClock(TIMES)
    clock.play(0.0)
    assert list(clock.take_due(0.0101)) == list(range(11))
    clock.pause(0.0101)
    assert clock.playhead_s(50.0) == pytest.approx(0.0101)
    assert list(clock.take_due(50.0)) == []
    clock.play(60.0)
    assert clock.wake_at(60.0) == pytest.approx(60.0009)
    assert list(clock.take_due(60.0009)) == [11]


def test_seek_makes_the_seek_tick_the_next_one_published() -> None:
    clock = ReplayClock(TIMES)
    assert clock.seek(1.5, 10.0) == 1500
    assert clock.playhead_s(10.0) == 1.5
    assert list(clock.take_due(11.0)) == []  # paused: nothing until play
    clock.play(12.0)
    assert list(clock.take_due(12.0)) == [1500]
    assert clock.seek(0.0105, 12.0) == 11  # between ticks: the next one
    assert list(clock.take_due(12.0)) == [11]
    assert clock.seek(2.999, 13.0) == 2999


@pytest.mark.parametrize("t_s", [-0.5, 3.5, math.nan, math.inf])
def test_seek_outside_the_file_is_refused_naming_t_s(t_s: float) -> None:
    clock = ReplayClock(TIMES)
    with pytest.raises(ValueError, match="t_s") as error:
        clock.seek(t_s, 0.0)
    assert "t_s" in clock.seek_problem(t_s)
    assert str(error.value) == clock.seek_problem(t_s)
    assert clock.next_index == 0


def test_the_end_pauses_there_and_play_starts_again() -> None:
    clock = ReplayClock(TIMES[:5])
    clock.play(0.0)
    assert list(clock.take_due(1.0)) == [0, 1, 2, 3, 4]
    finished_at_end = clock.finished
    clock.pause(1.0)
    assert (finished_at_end, clock.finished) == (True, False)
    assert clock.playhead_s(1.0) == pytest.approx(0.004)
    clock.play(2.0)
    assert list(clock.take_due(2.0)) == [0]


def test_a_clock_needs_samples_and_a_speed_in_range() -> None:
    with pytest.raises(ValueError, match="sample"):
        ReplayClock([])
    with pytest.raises(ValueError, match="speed"):
        ReplayClock(TIMES, speed=0.01)


@given(
    speed=st.floats(0.1, 10.0),
    steps=st.lists(st.floats(0.0, 0.05), min_size=1, max_size=60),
)
def test_every_tick_is_taken_once_in_order_and_never_early(
    speed: float, steps: list[float]
) -> None:
    times = TIMES[:200]
    clock = ReplayClock(times, speed=speed)
    now = 1000.0
    clock.play(now)
    taken: list[int] = []
    for step in [*steps, 1e3]:
        now += step
        due = list(clock.take_due(now))
        assert all(times[index] <= clock.playhead_s(now) + 1e-9 for index in due)
        taken.extend(due)
        wake = clock.wake_at(now)
        assert wake is None or wake > now - 1e-9  # nothing due is left behind
    assert taken == list(range(len(times)))


# --- the controls, pure ---------------------------------------------------------------------


def _payload(value: object) -> bytes:
    return json.dumps(value).encode()  # NaN and Infinity as Python writes them


@pytest.mark.parametrize(
    ("payload", "problem"),
    [
        (b"{not json", "payload is not valid JSON"),
        (b"\xff\xfe", "payload is not valid JSON"),
        (_payload([1, 2]), 'payload must be {"command": "<name>", ...}'),
        (_payload({"speed": 2}), 'payload must be {"command": "<name>", ...}'),
        (_payload({"command": "jump"}), "unknown command 'jump' (play, pause, speed, seek"),
        (_payload({"command": "speed"}), "speed: missing"),
        (_payload({"command": "speed", "speed": math.nan}), "speed: must be finite, got nan"),
        (_payload({"command": "speed", "speed": math.inf}), "speed: must be finite, got inf"),
        (_payload({"command": "speed", "speed": 20}), "speed: 20 is outside [0.1, 10]"),
        (_payload({"command": "speed", "speed": 0.05}), "speed: 0.05 is outside [0.1, 10]"),
        (_payload({"command": "speed", "speed": "fast"}), "speed: must be a number, got str"),
        (_payload({"command": "speed", "speed": True}), "speed: must be a number, got bool"),
        (_payload({"command": "seek"}), "t_s: missing"),
        (_payload({"command": "seek", "t_s": 99}), "t_s: 99 is outside [0, 2.999] s"),
        (_payload({"command": "seek", "t_s": -math.inf}), "t_s: must be finite, got -inf"),
    ],
)
def test_bad_controls_are_refused_naming_the_problem(payload: bytes, problem: str) -> None:
    answer = parse_control(payload, ReplayClock(TIMES))
    assert isinstance(answer, str)
    assert answer.startswith(problem)


@pytest.mark.parametrize(
    ("payload", "control"),
    [
        (None, Control("position")),
        (b"", Control("position")),
        (_payload({"command": "position"}), Control("position")),
        (_payload({"command": "play"}), Control("play")),
        (_payload({"command": "pause", "extra": 1}), Control("pause")),
        (_payload({"command": "speed", "speed": 2}), Control("speed", 2.0)),
        (_payload({"command": "seek", "t_s": 2.999}), Control("seek", 2.999)),
    ],
)
def test_good_controls_decode(payload: bytes | None, control: Control) -> None:
    assert parse_control(payload, ReplayClock(TIMES)) == control


# --- what the replay publishes as status, pure ----------------------------------------------


def _info() -> ReplayInfo:
    return ReplayInfo(
        file="x.mcap", position_s=0.0, start_t_s=0.0, end_t_s=2.999, duration_s=2.999,
        speed=1.0, playing=True, markers=[],
    )  # fmt: skip


def test_the_status_is_the_recorded_one_nearest_before_renamed() -> None:
    session = Session(
        Path("x.mcap"),
        rig="demo",
        samples=[sample(seq) for seq in range(2000)],
        statuses=[status(0, "idle"), status(500), status(1000, "estop")],
    )
    recording = Recording(session)
    assert recording.status_at(0, "replay", _info()).state == "idle"
    at = recording.status_at(999, "replay", _info())
    assert (at.rig, at.state, at.seq, at.replay) == ("replay", "running", 999, _info())
    assert at.consoles == 1  # the rest as recorded
    assert recording.status_at(1999, "replay", _info()).state == "estop"
    session.statuses = [status(500)]
    assert Recording(session).status_at(10, "replay", _info()).seq == 10  # the first one


def test_a_file_without_statuses_gets_a_minimal_status_from_its_events() -> None:
    kappa = {"kappa": ParamInfo(value=0.3, unit="", min=0.0, max=1.0)}
    session = Session(
        Path("x.mcap"),
        rig="demo",
        samples=[sample(seq) for seq in range(2000)],
        events=[MARKER, START],  # file order need not be seq order
        params=[ParamSet(seq=0, params=kappa)],
    )
    recording = Recording(session)
    assert recording.status_at(50, "replay", _info()).state == "idle"
    late = recording.status_at(1600, "replay", _info())
    assert (late.state, late.rig, late.seq, late.params) == ("running", "replay", 1600, kappa)
    assert late.replay == _info()
    assert recording.markers == [(1.5, "trial 3")]
    assert recording.first_event_from(0) == 0
    assert recording.first_event_from(101) == 1  # START went out with tick 100
    assert recording.first_event_from(1500) == 1  # MARKER goes out with tick 1500


def test_a_session_without_telemetry_cannot_be_replayed() -> None:
    with pytest.raises(ValueError, match="no telemetry"):
        Recording(Session(Path("empty.mcap")))


# --- on the bus -------------------------------------------------------------------------------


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
        body = request if isinstance(request, bytes) else _payload(request)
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
