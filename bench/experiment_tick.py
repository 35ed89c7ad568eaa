"""BENCHMARKS.md §9: the identification experiments' tick and their fits.

`python -m bench.experiment_tick` runs the server's loop body (`RigLoop.tick`: the
simulated world's step, read, check, compute, limit, write) on the simulated rig with
its plant 20 % off nominal: idle, walking, and through each experiment, every tick timed
with `perf_counter_ns` (wall) and `thread_time_ns` (CPU) around it. In the experiment
state a generator computes the currents in place of the control stack. Then each
experiment's telemetry is fitted as `biartic identify` fits it, and the fit is timed.
The section replaces its previous one in BENCHMARKS.md.
Dataflow position: outside the rig, like the loop process around its body.
"""

from __future__ import annotations

import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from bench.can_cycle import ROOT
from bench.sections import write_section
from bench.stats import Percentiles
from contract.experiments import ExperimentName
from contract.messages import Event, TelemetrySample
from contract.states import RigState
from identification.identify import identify_session
from recordings.session_reader import Session
from server.clock import Tick
from server.rig_loop import RigLoop
from server.rig_spec import RigSpec

HEADING = "## 9. Identification experiments"
PERIOD_S = 0.001
WALK_TICKS = 20_000
SEED, MISMATCH = 1, 0.2


@dataclass(frozen=True, slots=True)
class Phase:
    label: str
    wall: Percentiles
    cpu: Percentiles


@dataclass(frozen=True, slots=True)
class ExperimentResult:
    phases: list[Phase]
    fits_s: dict[str, float]
    """Wall time of fitting each experiment's telemetry alone."""
    load_before: str
    load_after: str


class _Timed:
    def __init__(self) -> None:
        self.events: list[Event] = []
        self.samples: list[TelemetrySample] = []
        self.loop = RigLoop(
            RigSpec(realtime=False, mismatch=MISMATCH, seed=SEED), self.events.append
        )
        self.seq = 0

    def ticks(self, label: str, count: int | None) -> Phase:
        """`count` ticks, or (None) until the rig leaves the experiment state."""
        wall: list[int] = []
        cpu: list[int] = []
        loop, samples = self.loop, self.samples
        while (count is None and loop.state is RigState.EXPERIMENT) or (
            count is not None and len(wall) < count
        ):
            tick = Tick(self.seq, self.seq * PERIOD_S)
            c0 = time.thread_time_ns()
            w0 = time.perf_counter_ns()
            sample = loop.tick(tick, 0.0)
            w1 = time.perf_counter_ns()
            c1 = time.thread_time_ns()
            samples.append(sample)
            wall.append(w1 - w0)
            cpu.append(c1 - c0)
            self.seq += 1
        return Phase(label, Percentiles.of_ns(wall), Percentiles.of_ns(cpu))


def _load() -> str:
    return " / ".join(f"{x:.2f}" for x in os.getloadavg())


def measure() -> ExperimentResult:
    load_before = _load()
    timed = _Timed()
    phases = [timed.ticks("idle", 2_000)]
    assert timed.loop.command("start", "bench").ok
    phases.append(timed.ticks("walking (ff-pisf)", WALK_TICKS))
    timed.loop.command("stop", "bench")
    timed.ticks("stopping", 1_000)
    fits: dict[str, float] = {}
    for name in ExperimentName:
        first_event, first_sample = len(timed.events), len(timed.samples)
        assert timed.loop.experiment(name, None, "bench").ok
        phases.append(timed.ticks(str(name), None))
        session = Session(
            path=Path(name),
            samples=timed.samples[first_sample:],
            events=timed.events[first_event:],
        )
        start = time.perf_counter()
        identify_session(session)
        fits[str(name)] = time.perf_counter() - start
        timed.ticks("idle", 200)
    timed.loop.close()
    return ExperimentResult(phases, fits, load_before, _load())


def _row(phase: Phase, p: Percentiles) -> str:
    return (
        f"| {phase.label} | {p.count} | {p.p50_us:.1f} | {p.p99_us:.1f} | {p.p999_us:.1f} | "
        f"{p.max_us:.1f} | {p.mean_us:.1f} | {p.over_limit} |"
    )


def experiment_lines(r: ExperimentResult) -> list[str]:
    header = [
        "| state | ticks | p50 | p99 | p99.9 | max | mean | over 1 ms |",
        "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    fits = ", ".join(f"{name} {seconds:.2f} s" for name, seconds in r.fits_s.items())
    return [
        HEADING,
        "",
        "`python -m bench.experiment_tick`. The server's loop body (`RigLoop.tick`: the "
        "simulated world's step, read, check, compute, limit, write; as the loop process "
        f"calls it, without the clock) on the simulated rig, mismatch {MISMATCH:g}, seed "
        f"{SEED}, idle, walking, then through each experiment, every tick timed. In the "
        "experiment state a generator computes the currents instead of the control stack.",
        "",
        "Wall time, microseconds per tick:",
        "",
        *header,
        *(_row(phase, phase.wall) for phase in r.phases),
        "",
        "Thread CPU time of the same ticks, microseconds:",
        "",
        *header,
        *(_row(phase, phase.cpu) for phase in r.phases),
        "",
        f"Fitting each experiment's telemetry (`identify_session`, one experiment each): {fits}. "
        f"Load average (1, 5, 15 min) {r.load_before} at the start, {r.load_after} at the end.",
    ]


def main() -> int:
    write_section(ROOT / "BENCHMARKS.md", experiment_lines(measure()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
