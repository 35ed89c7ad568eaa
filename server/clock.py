"""Clocks for the control loop: time is injected, never read from a global.

`for tick in clock:` is the loop. The simulated clock lets simulated time pass (it calls
the world's `advance`) between ticks and runs as fast as the computer can; the wall
clock of the real-time server waits for each deadline instead.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class Tick:
    seq: int
    """Consecutive tick number from 0."""
    t_s: float
    """Time of the tick since the loop started."""
    monotonic_ns: int = 0
    """CLOCK_MONOTONIC at the tick's wake-up in the real-time server; 0 offline."""


class SimulatedClock:
    """Ticks of `period_s` for `duration_s`, advancing the simulated world between them."""

    def __init__(
        self, period_s: float, duration_s: float, advance: Callable[[float], None]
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
        for seq in range(self.ticks):
            if seq:
                self._advance(period)
            yield Tick(seq, seq * period)
