"""Memory allocated by the control tick in steady state, measured with tracemalloc.

tracemalloc records every block Python's allocators hand out and take back. Around each
`stack.step(tick)` the traced size is read before the call and after it (the returned
telemetry sample already dropped), with the peak reset before the call:

- net growth: the sum over the window of (after - before), memory the stack keeps;
- peak: the high-water mark during one call above the level before it, the transient
  working memory of a tick including the sample it returns.

Tracing starts some ticks before the window, so state that a tick replaces (a float
attribute rebound to a new float) is traced both when made and when freed. The rig's
`advance` runs between the reads and is not counted. Objects that CPython recycles from
its free lists (floats, small tuples) reach the allocator only when a list runs dry, so
these are bytes requested from the allocator, not object counts. The same instrument
around a call that does nothing gives its own reading, listed beside the stack's.
"""

from __future__ import annotations

import statistics
import sys
import tracemalloc
from array import array
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from itertools import repeat

from bench.walk import simulated_walk
from server.clock import SimulatedClock, Tick
from server.stack import ControllerKind

WARMUP_TICKS = 2_000
"""Untraced ticks before tracing starts: the gait and the estimators are settled."""
TRACED_WARMUP_TICKS = 200
"""Traced ticks before the window."""
MEASURED_TICKS = 10_000


@dataclass(frozen=True, slots=True)
class TracedCalls:
    calls: int
    net_growth_bytes: int
    """Sum over the calls of the traced size after minus before."""
    peak_median_bytes: float
    peak_max_bytes: int
    """Largest high-water mark of one call above the level before it."""
    window_growth_bytes: int
    """Traced size at the end of the window minus at its start: the calls and everything
    between them (for the stack: the rig's advance and the clock)."""


@dataclass(frozen=True, slots=True)
class AllocationResult:
    kind: ControllerKind
    step: TracedCalls
    sample_size_bytes: int
    """sys.getsizeof of one TelemetrySample, the one object a tick is meant to make."""


def _traced_calls(call: Callable[[Tick], object], ticks: Iterator[Tick], calls: int) -> TracedCalls:
    traced = tracemalloc.get_traced_memory
    reset_peak = tracemalloc.reset_peak
    net = 0
    peaks = array("q", bytes(8 * calls))  # holds no int objects that tracing would see
    start = traced()[0]
    for i in range(calls):
        tick = next(ticks)
        before = traced()[0]
        reset_peak()
        call(tick)
        after, peak = traced()
        net += after - before
        peaks[i] = peak - before
    window_growth = traced()[0] - start
    return TracedCalls(
        calls=calls,
        net_growth_bytes=net,
        peak_median_bytes=statistics.median(peaks),
        peak_max_bytes=max(peaks),
        window_growth_bytes=window_growth,
    )


def _nothing(tick: Tick) -> None:
    pass


def instrument_alone(calls: int = MEASURED_TICKS) -> TracedCalls:
    """The reading of the instrument around a call that allocates nothing."""
    tracemalloc.start()
    try:
        return _traced_calls(_nothing, repeat(Tick(0, 0.0)), calls)
    finally:
        tracemalloc.stop()


def measure(kind: ControllerKind, measured_ticks: int = MEASURED_TICKS) -> AllocationResult:
    with simulated_walk(kind) as (rig, stack):
        period_s = rig.config.period_s
        ticks = WARMUP_TICKS + TRACED_WARMUP_TICKS + measured_ticks
        clock = iter(SimulatedClock(period_s, ticks * period_s, rig.advance))
        step = stack.step
        for _ in range(WARMUP_TICKS):
            step(next(clock))
        sample_size = sys.getsizeof(step(next(clock)))
        tracemalloc.start()
        try:
            for _ in range(TRACED_WARMUP_TICKS - 1):
                step(next(clock))
            calls = _traced_calls(step, clock, measured_ticks)
        finally:
            tracemalloc.stop()
    return AllocationResult(
        kind=kind,
        step=calls,
        sample_size_bytes=sample_size,
    )
