"""Clocks for the control loop: time is injected, never read from a global.

`for tick in clock:` is the loop. The simulated clock lets simulated time pass (it calls
the world's `advance`) between ticks and runs as fast as the computer can; the real-time
server's ticks come from `deadline_ticks` over its wall-clock deadlines
(server/realtime.py, `DeadlineClock`), and a test gives it scripted deadlines instead.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Protocol


@dataclass(frozen=True, slots=True)
class Tick:
    seq: int
    """Consecutive tick number from 0: one per tick that ran."""
    t_s: float
    """Time of the deadline the tick serves since the loop started. Deadlines skipped
    after a stall count, so `t_s` keeps the wall clock's time and can step by more than
    one period; `seq` does not skip."""
    monotonic_ns: int = 0
    """CLOCK_MONOTONIC at the tick's wake-up in the real-time server; 0 offline."""


class SimulatedClock:
    """Ticks of `period_s` for `duration_s`, advancing the simulated world between them
    (`advance(dt_s)`) unless the loop syncs a backend to each tick's time itself."""

    def __init__(
        self,
        period_s: float,
        duration_s: float,
        advance: Callable[[float], None] | None = None,
    ) -> None:
        if not (math.isfinite(period_s) and period_s > 0.0):
            raise ValueError(f"period_s={period_s!r} must be a positive number")
        if not (math.isfinite(duration_s) and duration_s >= 0.0):
            raise ValueError(f"duration_s={duration_s!r} must be a non-negative number")
        self.period_s = period_s
        self.ticks = round(duration_s / period_s)
        self._advance = advance

    def __iter__(self) -> Iterator[Tick]:
        period = self.period_s
        advance = self._advance
        for seq in range(self.ticks):
            if seq and advance is not None:
                advance(period)
            yield Tick(seq, seq * period)


class Deadlines(Protocol):
    """Absolute deadlines one period apart (server/realtime.py, `DeadlineClock`)."""

    @property
    def deadline_index(self) -> int:
        """The deadline the last `wait` serves, from 0; skipped ones count."""
        ...

    def wait(self) -> int:
        """Until the next deadline; how late the wake-up was, in ns."""
        ...


def deadline_ticks(deadlines: Deadlines, period_s: float) -> Iterator[tuple[Tick, float]]:
    """(tick, lateness in s) at each deadline, for ever: the real-time loop's clock."""
    seq = 0
    while True:
        lateness_ns = deadlines.wait()
        woke_ns = time.monotonic_ns()
        yield Tick(seq, deadlines.deadline_index * period_s, woke_ns), lateness_ns * 1e-9
        seq += 1
