"""The opensourceleg SDK's `SoftRealtimeLoop` at 1 kHz, timed against its ideal schedule.

Runs in its own virtualenv (.venv-osl, built by `make bench`): opensourceleg 3.5.0 pins
numpy<2, which the project's environment cannot hold. So this file uses the standard
library and opensourceleg only, and `bench.soft_realtime_loop` starts it as a subprocess:

    .venv-osl/bin/python bench/osl_loop.py --ticks 300000 [--fifo 80 --cpu 1]

The loop is iterated as the SDK's examples do (`for t in loop:`) with
`maintain_original_phase=True`, which aims every wake-up at `loop_start_time + n * dt`
(time.monotonic). Each iteration reads `time.monotonic_ns()` first and stores its lateness
against that ideal schedule; the body does nothing else, so the numbers are the loop's own.
`--fifo`/`--cpu` set SCHED_FIFO and a pinned CPU before the loop starts, which the SDK
leaves to the user. One JSON object on stdout is the result.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import sys
import time
from array import array
from collections.abc import Sequence
from importlib import metadata

PERIOD_S = 0.001


def percentile(sorted_values: Sequence[int], percent: float) -> int:
    """The observed value at `percent` (inverted CDF, as numpy's method="inverted_cdf").

    The smallest value whose share of values at or below it reaches `percent`; never an
    interpolation between two values.
    """
    if not sorted_values:
        raise ValueError("no values to summarise")
    rank = math.ceil(len(sorted_values) * (percent / 100.0))  # in numpy's order
    return sorted_values[min(max(rank, 1), len(sorted_values)) - 1]


def summarise(lateness_ns: Sequence[int], overrun_threshold_ns: int) -> dict[str, float | int]:
    """Tick count, lateness percentiles in microseconds, and ticks later than the threshold."""
    ordered = sorted(lateness_ns)
    return {
        "ticks": len(ordered),
        "lateness_p50_us": percentile(ordered, 50.0) / 1e3,
        "lateness_p99_us": percentile(ordered, 99.0) / 1e3,
        "lateness_max_us": ordered[-1] / 1e3,
        "lateness_min_us": ordered[0] / 1e3,
        "overruns": sum(1 for value in ordered if value > overrun_threshold_ns),
    }


def _realtime(fifo_priority: int | None, cpu: int | None) -> dict[str, str]:
    """Ask for what was asked; raise OSError if the OS refuses, since the run would lie."""
    if cpu is not None:
        os.sched_setaffinity(0, {cpu})
    if fifo_priority is not None:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(fifo_priority))
    policy = os.sched_getscheduler(0)
    priority = os.sched_getparam(0).sched_priority
    scheduler = f"SCHED_FIFO {priority}" if policy == os.SCHED_FIFO else "normal"
    return {"scheduler": scheduler, "cpu": ",".join(map(str, sorted(os.sched_getaffinity(0))))}


def run_loop(ticks: int) -> array[int]:
    """Lateness in ns of `ticks` consecutive wake-ups of the SDK's loop."""
    # Imported here, not at the top, so that the statistics above can be imported (and
    # tested) in the project's environment, which does not have opensourceleg.
    from opensourceleg.utilities.softrealtimeloop import SoftRealtimeLoop  # noqa: PLC0415

    period_ns = round(PERIOD_S * 1e9)
    lateness_ns = array("q", bytes(8 * ticks))  # preallocated: the body allocates nothing
    now_ns = time.monotonic_ns
    loop = SoftRealtimeLoop(dt=PERIOD_S, report=False, maintain_original_phase=True)
    start_ns = 0
    for n, _t in enumerate(loop):
        woke_ns = now_ns()
        if n == 0:  # `for` calls loop.reset(), which sets loop_start_time
            start_ns = round(loop.loop_start_time * 1e9)
        lateness_ns[n] = woke_ns - (start_ns + n * period_ns)
        if n + 1 == ticks:
            loop.stop()  # the next iteration raises StopIteration
    return lateness_ns


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ticks", type=int, required=True, help="wake-ups to time")
    parser.add_argument("--overrun-us", type=float, default=500.0, help="overrun threshold")
    parser.add_argument("--fifo", type=int, metavar="PRIORITY", help="run under SCHED_FIFO")
    parser.add_argument("--cpu", type=int, help="pin to this CPU")
    args = parser.parse_args(argv)
    if args.ticks < 1:
        parser.error("--ticks must be at least 1")
    try:
        setup = _realtime(args.fifo, args.cpu)
    except OSError as error:
        print(f"osl_loop: real-time set-up refused: {error}", file=sys.stderr)
        return 3
    lateness_ns = run_loop(args.ticks)
    result: dict[str, object] = {
        **summarise(lateness_ns, round(args.overrun_us * 1e3)),
        **setup,
        "period_s": PERIOD_S,
        "opensourceleg": metadata.version("opensourceleg"),
        "python": f"{platform.python_implementation()} {platform.python_version()}",
    }
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
