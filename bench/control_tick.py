"""Per-call cost of one control tick (`ControlStack.step`) and of the simulated world's step.

`stack.step(tick)` is the whole tick of the real-time loop: read sensors, gait phase,
reference, allocation, both torque controllers, write currents, build the telemetry
sample. It is timed call by call with `time.perf_counter_ns` during a simulated walk;
`rig.advance` (the simulated world, which the real rig does not run) is timed the same
way through the clock's advance callback, so neither number contains the other.

Around each wall-clock pair, outside it, `time.thread_time_ns` reads the thread's CPU
time: a call that took long on the wall clock but not on the CPU was descheduled (other
load on the machine), not busy.
"""

from __future__ import annotations

import gc
import time
from dataclasses import dataclass

from bench.stats import Percentiles
from bench.walk import simulated_walk
from server.clock import SimulatedClock
from server.stack import ControllerKind

WARMUP_TICKS = 1_000
"""Ticks run before timing starts: first touchdowns, caches and branch predictors settle."""
MEASURED_TICKS = 60_000
"""One minute of simulated walking at 1 kHz."""
PERIOD_NS = 1_000_000


@dataclass(frozen=True, slots=True)
class CallTimes:
    wall: Percentiles
    cpu: Percentiles
    """Thread CPU time of the same calls."""
    slow_cpu_max_us: float | None
    """Largest CPU time among the calls over 1 ms of wall time; None if there were none."""

    @classmethod
    def of_ns(cls, wall_ns: list[int], cpu_ns: list[int]) -> CallTimes:
        slow = [cpu for wall, cpu in zip(wall_ns, cpu_ns, strict=True) if wall > PERIOD_NS]
        return cls(
            wall=Percentiles.of_ns(wall_ns, PERIOD_NS),
            cpu=Percentiles.of_ns(cpu_ns, PERIOD_NS),
            slow_cpu_max_us=max(slow) / 1e3 if slow else None,
        )


@dataclass(frozen=True, slots=True)
class TickCosts:
    kind: ControllerKind
    step: CallTimes
    """`stack.step(tick)`, the control tick."""
    advance: CallTimes
    """`rig.advance(period_s)`, the simulated world."""
    gc_collections: int
    """Garbage collections (any generation) during the timed walk; gc stays enabled."""


def _gc_collections() -> int:
    return sum(generation["collections"] for generation in gc.get_stats())


def measure(
    kind: ControllerKind, measured_ticks: int = MEASURED_TICKS, warmup_ticks: int = WARMUP_TICKS
) -> TickCosts:
    now, cpu = time.perf_counter_ns, time.thread_time_ns
    with simulated_walk(kind) as (rig, stack):
        period_s = rig.config.period_s
        advance_world = rig.advance
        advance_ns: list[int] = []
        advance_cpu_ns: list[int] = []
        keep_advance, keep_advance_cpu = advance_ns.append, advance_cpu_ns.append

        def timed_advance(dt_s: float) -> None:
            cpu_start = cpu()
            start = now()
            advance_world(dt_s)
            end = now()
            keep_advance_cpu(cpu() - cpu_start)
            keep_advance(end - start)

        # One tick more than measured: the clock advances the world before every tick
        # but the first, so the last `measured_ticks` of both lists are in steady state.
        ticks = warmup_ticks + measured_ticks + 1
        clock = SimulatedClock(period_s, ticks * period_s, timed_advance)
        step_ns: list[int] = []
        step_cpu_ns: list[int] = []
        keep_step, keep_step_cpu, step = step_ns.append, step_cpu_ns.append, stack.step
        collections_before = 0
        for tick in clock:
            if tick.seq == warmup_ticks:
                collections_before = _gc_collections()
            cpu_start = cpu()
            start = now()
            sample = step(tick)
            end = now()
            keep_step_cpu(cpu() - cpu_start)
            keep_step(end - start)
            del sample  # freed outside the timed span, as after publishing it
        collections = _gc_collections() - collections_before
    n = measured_ticks
    return TickCosts(
        kind=kind,
        step=CallTimes.of_ns(step_ns[-n:], step_cpu_ns[-n:]),
        advance=CallTimes.of_ns(advance_ns[-n:], advance_cpu_ns[-n:]),
        gc_collections=collections,
    )


def timer_overhead(calls: int = MEASURED_TICKS) -> Percentiles:
    """Two back-to-back `perf_counter_ns` calls: the floor under every number above."""
    now = time.perf_counter_ns
    durations_ns = [0] * calls
    for i in range(calls):
        start = now()
        durations_ns[i] = now() - start
    return Percentiles.of_ns(durations_ns, PERIOD_NS)
