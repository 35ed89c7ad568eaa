"""`biartic replay`'s pure parts: the deadline clock, the controls and the recording's
index (which status and events a position shows), with no bus and no process."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from contract.messages import (
    ParamInfo,
    ReplayInfo,
)
from contract.requests import (
    PauseControl,
    PlayControl,
    PositionControl,
    ReplayControl,
    SeekControl,
    SpeedControl,
)
from contract.states import RigState
from recordings.format import ParamSet
from recordings.replay_clock import ReplayClock, parse_control
from recordings.replay_recording import Recording
from recordings.session_reader import Session
from tests.session_files import MARKER, START, TICKS, bare_status, sample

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
        (_payload({"command": "pause", "extra": 1}), "extra: is not a field of pause"),
        (_payload({"command": "seek", "t_s": 1, "speed": 2}), "speed: is not a field of seek"),
        (b"[" * 100_000, "payload is 100000 bytes; a request has at most 65536"),
        (b"[" * 5000, 'payload must be {"command": "<name>", ...}'),
        (b'{"command": "play", "x": ' + b"[" * 5000 + b"]" * 5000 + b"}", "x: is not a field"),
    ],
)
def test_bad_controls_are_refused_naming_the_problem(payload: bytes, problem: str) -> None:
    answer = parse_control(payload, ReplayClock(TIMES))
    assert isinstance(answer, str)
    assert answer.startswith(problem)


@pytest.mark.parametrize(
    ("payload", "control"),
    [
        (None, PositionControl()),
        (b"", PositionControl()),
        (_payload({"command": "position"}), PositionControl()),
        (_payload({"command": "play"}), PlayControl()),
        (_payload({"command": "pause"}), PauseControl()),
        (_payload({"command": "speed", "speed": 2}), SpeedControl(speed=2.0)),
        (_payload({"command": "seek", "t_s": 2.999}), SeekControl(t_s=2.999)),
    ],
)
def test_good_controls_decode(payload: bytes | None, control: ReplayControl) -> None:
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
        statuses=[
            bare_status(0, RigState.IDLE),
            bare_status(500),
            bare_status(1000, RigState.ESTOP),
        ],
    )
    recording = Recording(session)
    assert recording.status_at(0, "replay", _info()).state == "idle"
    at = recording.status_at(999, "replay", _info())
    assert (at.rig, at.state, at.seq, at.replay) == ("replay", "running", 999, _info())
    assert at.consoles == 1  # the rest as recorded
    assert recording.status_at(1999, "replay", _info()).state == "estop"
    session.statuses = [bare_status(500)]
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
