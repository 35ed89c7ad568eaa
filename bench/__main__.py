"""`make bench`: run every measurement in turn and overwrite BENCHMARKS.md at the repo root."""

from __future__ import annotations

import sys
import time
from datetime import datetime
from pathlib import Path

from bench import allocation, control_tick, design, simulation
from bench.report import Results, machine, markdown
from server.stack import ControllerKind

ROOT = Path(__file__).resolve().parents[1]
OUTPUT = ROOT / "BENCHMARKS.md"
KINDS = (ControllerKind.FF_PISF, ControllerKind.PID)


def _say(message: str) -> None:
    print(f"bench: {message}", file=sys.stderr, flush=True)


def main() -> int:
    started = datetime.now().astimezone()
    start_s = time.perf_counter()
    host = machine(ROOT)
    _say("controller design, uncached")
    design_times = design.measure()
    _say("timer overhead")
    timer = control_tick.timer_overhead()
    ticks = []
    for kind in KINDS:
        _say(f"per-tick cost, {kind.value}")
        ticks.append(control_tick.measure(kind))
    _say("tracemalloc, instrument alone")
    instrument = allocation.instrument_alone()
    allocations = []
    for kind in KINDS:
        _say(f"tracemalloc, {kind.value}")
        allocations.append(allocation.measure(kind))
    simulations = []
    for kind in KINDS:
        _say(f"real-time factor, {kind.value}")
        simulations.append(simulation.measure(kind))
    results = Results(
        started=started,
        elapsed_s=time.perf_counter() - start_s,
        machine=host,
        timer=timer,
        ticks=ticks,
        allocation_instrument=instrument,
        allocations=allocations,
        design=design_times,
        simulations=simulations,
    )
    OUTPUT.write_text(markdown(results), encoding="utf-8")
    _say(f"wrote {OUTPUT.relative_to(ROOT)} in {results.elapsed_s:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
