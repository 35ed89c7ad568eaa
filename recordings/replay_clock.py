"""The replay's timeline: which recorded ticks are due at a given moment, and the controls.

`ReplayClock` is a deadline clock over the recording's tick times: while playing, the
playhead is `anchor_t_s + (now_s - anchor_wall_s) x speed`, so a tick is due at an
absolute time computed from its own `t_s` and lateness never accumulates. Every change
(play, pause, speed, seek) re-anchors at `now_s`. Nothing here reads a clock or touches
the bus: every method takes `now_s` (a monotonic time), so tests drive it with numbers.
`parse_control` decodes a control query's payload (contract/requests.py) and checks its
number against the clock, or says what is wrong with it, naming the field.
Dataflow position: inside the replay (recordings/replay.py), between the file and the bus.
"""

from __future__ import annotations

import math
from bisect import bisect_left, bisect_right
from collections.abc import Sequence

from contract.requests import (
    ReplayControl,
    RequestError,
    SeekControl,
    SpeedControl,
    decode_replay_control,
)

SPEED_MIN = 0.1
SPEED_MAX = 10.0
_EPS_S = 1e-9
"""Slack for tick times computed through a speed (float rounding, well below a tick)."""


class ReplayClock:
    """Playhead, play state and speed over the tick times of one recording."""

    def __init__(self, times_s: Sequence[float], speed: float = 1.0) -> None:
        if not times_s:
            raise ValueError("a replay needs at least one sample")
        self._times = list(times_s)
        self.speed = check_speed(speed)
        self.playing = False
        self._next = 0
        self._anchor_t_s = self._times[0]
        self._anchor_wall_s = 0.0

    @property
    def start_t_s(self) -> float:
        return self._times[0]

    @property
    def end_t_s(self) -> float:
        return self._times[-1]

    @property
    def next_index(self) -> int:
        """The index of the next sample to publish (len of the timeline when all are out)."""
        return self._next

    @property
    def finished(self) -> bool:
        """Playing, and the last sample has been taken: time to pause at the end."""
        return self.playing and self._next >= len(self._times)

    def playhead_s(self, now_s: float) -> float:
        """The recording's time reached at `now_s`, within [start_t_s, end_t_s]."""
        if not self.playing:
            return self._anchor_t_s
        t_s = self._anchor_t_s + (now_s - self._anchor_wall_s) * self.speed
        return min(max(t_s, self.start_t_s), self.end_t_s)

    def index_at(self, t_s: float) -> int:
        """The index of the newest sample at or before `t_s` (0 before the first)."""
        return max(bisect_right(self._times, t_s + _EPS_S) - 1, 0)

    def take_due(self, now_s: float, limit: int | None = None) -> range:
        """The indices of the samples due by `now_s` and not yet taken (none while paused).

        At most `limit` of them, so that a caller far behind still answers its controls.
        """
        if not self.playing:
            return range(self._next, self._next)
        end = bisect_right(self._times, self.playhead_s(now_s) + _EPS_S, lo=self._next)
        if limit is not None:
            end = min(end, self._next + limit)
        due = range(self._next, end)
        self._next = end
        return due

    def wake_at(self, now_s: float) -> float | None:
        """When the next sample falls due (maybe already past); None while paused or done."""
        if not self.playing or self._next >= len(self._times):
            return None
        return self._anchor_wall_s + (self._times[self._next] - self._anchor_t_s) / self.speed

    def play(self, now_s: float) -> None:
        """Play from the playhead; at the end of the file, from the start again."""
        if self.playing:
            return
        if self._next >= len(self._times):
            self._next = 0
            self._anchor_t_s = self.start_t_s
        self._anchor_wall_s = now_s
        self.playing = True

    def pause(self, now_s: float) -> None:
        self._anchor_t_s = self.playhead_s(now_s)
        self._anchor_wall_s = now_s
        self.playing = False

    def set_speed(self, speed: float, now_s: float) -> None:
        self._anchor_t_s = self.playhead_s(now_s)
        self._anchor_wall_s = now_s
        self.speed = check_speed(speed)

    def seek(self, t_s: float, now_s: float) -> int:
        """Move to the first sample at or after `t_s`; it is the next published. Its index."""
        problem = self.seek_problem(t_s)
        if problem:
            raise ValueError(problem)
        index = min(bisect_left(self._times, t_s - _EPS_S), len(self._times) - 1)
        self._next = index
        self._anchor_t_s = self._times[index]
        self._anchor_wall_s = now_s
        return index

    def seek_problem(self, t_s: float) -> str:
        """Why `t_s` is not a place to seek to; empty if it is."""
        return _range_problem("t_s", t_s, self.start_t_s, self.end_t_s, " s")


def check_speed(speed: float) -> float:
    problem = _speed_problem(speed)
    if problem:
        raise ValueError(problem)
    return speed


def _speed_problem(speed: float) -> str:
    return _range_problem("speed", speed, SPEED_MIN, SPEED_MAX, "")


def _range_problem(name: str, value: float, low: float, high: float, unit: str) -> str:
    if not math.isfinite(value):
        return f"{name}: must be finite, got {value}"
    if not low - _EPS_S <= value <= high + _EPS_S:
        return f"{name}: {value:g} is outside [{low:g}, {high:g}]{unit}"
    return ""


def parse_control(payload: bytes | None, clock: ReplayClock) -> ReplayControl | str:
    """The control in a query's payload (contract.requests), or why it is not one, naming
    the field; an empty payload asks for the position. Ranges are this clock's."""
    try:
        control = decode_replay_control(payload)
    except RequestError as error:
        return str(error)
    if isinstance(control, SpeedControl):
        return _speed_problem(control.speed) or control
    if isinstance(control, SeekControl):
        return clock.seek_problem(control.t_s) or control
    return control
