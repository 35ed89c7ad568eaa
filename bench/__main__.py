"""`make bench`: run every measurement in turn and overwrite BENCHMARKS.md at the repo root.

    python -m bench [--quick] [--loop-duration SECONDS]

The real-time runs (bench/realtime_loops.py) take 5 minutes each, three of them, then the
operator console's cost (bench/console_cost.py), about two minutes, then a 10-minute
recorded session (bench/recorder_cost.py), then the start-up times (bench/startup.py),
about two minutes, then the CAN codecs and the local hub (bench/can_cycle.py), seconds,
then the CAN rig (bench/can_rig.py: bus load, the backend's cycle against `biartic
emulate`, the server's loop on the emulated rig beside the simulated one), about four
minutes, then the server's loop with many viewers (bench/viewers.py: 10 browsers on one
console and 3 more consoles), about ten minutes, then telemetry and the console's plots
across a Zenoh router against direct links (bench/router_latency.py), about three
minutes, then a server killed mid-session to its session file's end (bench/server_lost.py),
about a minute; `--quick` or BENCH_QUICK=1 shortens each real-time run to 20 s, the console's
window to 10 s, the session to 30 s, the CAN rig's runs to seconds and the viewers' and
the router's windows to 10 s for a developer trying the bench.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from datetime import datetime
from pathlib import Path

from bench import (
    allocation,
    can_cycle,
    can_rig,
    console_cost,
    control_tick,
    design,
    realtime_loops,
    recorder_cost,
    router_latency,
    server_lost,
    simulation,
    startup,
    viewers,
)
from bench.recorder_cost import recorder_lines
from bench.report import Results, machine, markdown
from bench.report_can_rig import can_rig_lines
from bench.report_console import console_lines
from bench.report_startup import startup_lines
from bench.report_viewers import viewers_lines
from server.stack import ControllerKind

ROOT = Path(__file__).resolve().parents[1]
OUTPUT = ROOT / "BENCHMARKS.md"
KINDS = (ControllerKind.FF_PISF, ControllerKind.PID)


def _say(message: str) -> None:
    print(f"bench: {message}", file=sys.stderr, flush=True)


def _arguments(argv: list[str] | None) -> tuple[float, bool]:
    """(length of each real-time run, whether quick)."""
    parser = argparse.ArgumentParser(prog="python -m bench", description=__doc__.splitlines()[0])
    parser.add_argument(
        "--quick",
        action="store_true",
        help=f"real-time runs of {realtime_loops.QUICK_DURATION_S:g} s, a console window of "
        f"{console_cost.QUICK_DURATION_S:g} s (also BENCH_QUICK=1)",
    )
    parser.add_argument(
        "--loop-duration",
        type=float,
        metavar="SECONDS",
        help=f"length of each real-time run (default {realtime_loops.DURATION_S:g})",
    )
    args = parser.parse_args(argv)
    quick = args.quick or os.environ.get("BENCH_QUICK", "") not in ("", "0")
    if args.loop_duration is not None:
        if not args.loop_duration > 0.0:
            parser.error("--loop-duration must be positive")
        return float(args.loop_duration), quick
    if quick:
        return realtime_loops.QUICK_DURATION_S, quick
    return realtime_loops.DURATION_S, quick


def main(argv: list[str] | None = None) -> int:
    loop_duration_s, quick = _arguments(argv)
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
    loops = realtime_loops.measure(loop_duration_s, say=_say)
    console = console_cost.measure(quick, say=_say)
    recorder = recorder_cost.measure(quick, say=_say)
    starts = startup.measure(say=_say)
    cans = can_cycle.measure(say=_say)
    can_rig_result = can_rig.measure(quick, say=_say)
    many = viewers.measure(viewers.QUICK_WINDOW_S if quick else viewers.WINDOW_S, say=_say)
    routed_s = router_latency.QUICK_WINDOW_S if quick else router_latency.WINDOW_S
    routed = router_latency.measure(routed_s, say=_say)
    _say("a server killed mid-session: how soon its session file ends")
    lost = server_lost.measure()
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
        realtime_loops=loops,
    )
    # section 4 follows report.markdown's sections, rendered apart (bench/report_console.py)
    sections = [*console_lines(console), "", *recorder_lines(recorder), "", *startup_lines(starts)]
    sections += ["", *can_cycle.can_lines(cans), "", *can_rig_lines(can_rig_result)]
    sections += ["", *viewers_lines(many), "", *router_latency.router_lines(routed)]
    sections += ["", *server_lost.server_lost_lines(*lost)]
    text = markdown(results) + "\n" + "\n".join(sections) + "\n"
    OUTPUT.write_text(text, encoding="utf-8")
    _say(f"wrote {OUTPUT.relative_to(ROOT)} in {results.elapsed_s:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
