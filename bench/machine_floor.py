"""The machine's own floor: the biartic loop's clock and real-time set-up with no work.

A subprocess (`python -m bench.machine_floor --seconds S [--halt]`) calls
`configure_realtime` as the loop process does and waits on a `DeadlineClock` at 1 kHz
for S seconds, doing nothing else, so what it measures is what the OS, and under a
virtual machine its host, does to any 1 kHz loop on this machine. It runs twice: with the
loop's PM QoS request (idle CPUs poll) and without it (`--halt`: idle CPUs may halt), to
show what that request is worth. Lateness counts as in the server: an overrun is a
wake-up later than `SafetyLimits.overrun_threshold_s`.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from dataclasses import dataclass

import msgspec
import numpy as np

from server.realtime import DeadlineClock, configure_realtime
from server.safety import SafetyLimits

PERIOD_S = 0.001
OVERRUN_THRESHOLD_NS = round(SafetyLimits().overrun_threshold_s * 1e9)


class FloorReport(msgspec.Struct, frozen=True, kw_only=True):
    """What the subprocess prints, one JSON object."""

    ticks: int
    lateness_p50_us: float
    lateness_p99_us: float
    lateness_max_us: float
    overruns: int
    realtime: dict[str, str]


@dataclass(frozen=True, slots=True)
class FloorResult:
    idle_poll: bool
    report: FloorReport


def measure(duration_s: float, idle_poll: bool) -> FloorResult:
    argv = [sys.executable, "-m", "bench.machine_floor", f"--seconds={duration_s:g}"]
    if not idle_poll:
        argv.append("--halt")
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1")
    done = subprocess.run(
        argv, env=env, capture_output=True, timeout=duration_s + 60.0, check=False
    )
    if done.returncode != 0:
        raise RuntimeError(f"machine floor run failed: {done.stderr.decode(errors='replace')}")
    return FloorResult(idle_poll, msgspec.json.decode(done.stdout, type=FloorReport))


def _run(duration_s: float, idle_poll: bool) -> FloorReport:
    setup = configure_realtime(idle_poll=idle_poll)
    ticks = round(duration_s / PERIOD_S)
    lateness_ns = np.zeros(ticks, dtype=np.int64)  # allocated before the first tick
    clock = DeadlineClock(PERIOD_S)
    for tick in range(ticks):
        lateness_ns[tick] = clock.wait()
    p50, p99 = np.percentile(lateness_ns, [50.0, 99.0], method="inverted_cdf")
    return FloorReport(
        ticks=ticks,
        lateness_p50_us=float(p50) / 1e3,
        lateness_p99_us=float(p99) / 1e3,
        lateness_max_us=float(lateness_ns.max()) / 1e3,
        overruns=int(np.count_nonzero(lateness_ns > OVERRUN_THRESHOLD_NS)),
        realtime=setup.as_dict(),
    )


def main() -> None:
    parser = argparse.ArgumentParser(prog="python -m bench.machine_floor")
    parser.add_argument("--seconds", type=float, required=True)
    parser.add_argument("--halt", action="store_true", help="no PM QoS request: CPUs may halt")
    args = parser.parse_args()
    time.sleep(0.1)  # let the parent settle into its wait
    report = _run(args.seconds, idle_poll=not args.halt)
    sys.stdout.buffer.write(msgspec.json.encode(report) + b"\n")


if __name__ == "__main__":
    main()
