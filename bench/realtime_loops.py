"""The real-time runs, one after another: the biartic server, the SDK's loop twice, then
the machine's own floor twice (bench/machine_floor.py: the same clock with no work).

Never two at once: the machine has two CPUs and each loop wants one of them to itself.
What else the machine did meanwhile is read around each run (bench/background.py).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from functools import partial
from typing import TypeVar

from bench import machine_floor, server_loop, soft_realtime_loop
from bench.background import Background, BackgroundWatch
from bench.machine_floor import FloorResult
from bench.server_loop import ServerLoopResult
from bench.soft_realtime_loop import SoftRealtimeLoopResult

DURATION_S = 300.0
QUICK_DURATION_S = 20.0
"""`python -m bench --quick` or BENCH_QUICK=1: long enough to try, too short for the targets."""

_T = TypeVar("_T")


@dataclass(frozen=True, slots=True)
class RealtimeLoops:
    duration_s: float
    """Of each run."""
    server: ServerLoopResult
    server_background: Background
    soft_realtime_loops: list[tuple[SoftRealtimeLoopResult, Background]]
    machine_floors: list[tuple[FloorResult, Background]] = field(default_factory=list)
    """The bare clock, idle CPUs polling and then halting."""


def _watched(run: Callable[[], _T]) -> tuple[_T, Background]:
    with BackgroundWatch() as watch:
        result = run()
    assert watch.result is not None
    return result, watch.result


def measure(duration_s: float = DURATION_S, say: Callable[[str], None] = print) -> RealtimeLoops:
    say(f"biartic server loop and telemetry latency, {duration_s:g} s")
    server, server_background = _watched(partial(server_loop.measure, duration_s))
    runs = []
    for fifo in (False, True):
        say(f"opensourceleg SoftRealtimeLoop, {'SCHED_FIFO' if fifo else 'as shipped'}")
        runs.append(_watched(partial(soft_realtime_loop.measure, duration_s, fifo=fifo)))
    floors = []
    for idle_poll in (True, False):
        say(f"the machine's floor, idle CPUs {'polling' if idle_poll else 'halting'}")
        floors.append(_watched(partial(machine_floor.measure, duration_s, idle_poll)))
    return RealtimeLoops(
        duration_s=duration_s,
        server=server,
        server_background=server_background,
        soft_realtime_loops=runs,
        machine_floors=floors,
    )
