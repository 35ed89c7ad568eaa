"""The replay's timeline: which recorded ticks are due at a given moment, and the controls.

`ReplayClock` is a deadline clock over the recording's tick times: while playing, the
playhead is `anchor_t_s + (now_s - anchor_wall_s) x speed`, so a tick is due at an
absolute time computed from its own `t_s` and lateness never accumulates. Every change
(play, pause, speed, seek) re-anchors at `now_s`. Nothing here reads a clock or touches
the bus: every method takes `now_s` (a monotonic time), so tests drive it with numbers.
`parse_control` turns a control query's payload into a `Control`, or says what is wrong
with it, naming the field.
Dataflow position: inside the replay (recordings/replay.py), between the file and the bus.
"""

from __future__ import annotations

import json
import math
from bisect import bisect_left, bisect_right
from collections.abc import Callable, Sequence
from dataclasses import dataclass

SPEED_MIN = 0.1
SPEED_MAX = 10.0
_EPS_S = 1e-9
"""Slack for tick times computed through a speed (float rounding, well below a tick)."""
COMMANDS = ("play", "pause", "speed", "seek", "position")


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


@dataclass(frozen=True, slots=True)
class Control:
    """One decoded control query: a command and its number (speed or t_s), if it takes one."""

    command: str
    value: float | None = None


def parse_control(payload: bytes | None, clock: ReplayClock) -> Control | str:
    """The control in a query's payload, or why it is not one (naming the field).

    An empty payload asks for the position, like `{"command": "position"}`. NaN and
    Infinity are decoded (Python's json accepts them) so that they are rejected by name.
    """
    if not payload:
        return Control("position")
    try:
        request = json.loads(payload)
    except (ValueError, UnicodeDecodeError) as error:
        return f"payload is not valid JSON ({error})"
    if not isinstance(request, dict) or not isinstance(request.get("command"), str):
        return 'payload must be {"command": "<name>", ...}'
    name = request["command"]
    if name not in COMMANDS:
        return f"unknown command {name!r} ({', '.join(COMMANDS)})"
    numbers: dict[str, tuple[str, Callable[[float], str]]] = {
        "speed": ("speed", _speed_problem),
        "seek": ("t_s", clock.seek_problem),
    }
    if name in numbers:
        return _number(request, *numbers[name])
    return Control(name)


def _number(request: dict[str, object], field: str, check: Callable[[float], str]) -> Control | str:
    value = request.get(field)
    if value is None:
        return f"{field}: missing; {request['command']} needs a number"  # or null
    if isinstance(value, bool) or not isinstance(value, int | float):
        return f"{field}: must be a number, got {type(value).__name__}"
    problem = check(float(value))
    return problem or Control(str(request["command"]), float(value))
