"""BENCHMARKS.md §11: what one tick of the hip test robot's live loop body costs.

`python -m bench.testrobot_loop` drives `server.testrobot.robot_loop.RobotLoop` on its
simulated backend tick by tick on a simulated clock, no processes, as the loop process
would at 1 kHz: it homes the robot, then times every tick (the read, the checks, the
references, the sliding-mode law, the write and the plant's 1 ms step, which the
simulated backend runs inside the tick) while homing, walking in the air, and walking
landed to a 450 N force peak. Beside it, the machine's own floor (bench/machine_floor.py):
how late a 1 kHz loop that does nothing wakes on this machine, which a tick's cost adds
to. The section replaces its previous one in BENCHMARKS.md.
Dataflow position: outside the rig, around the robot's loop body.
"""

from __future__ import annotations

import os
import sys
import time
from dataclasses import dataclass

from bench.can_cycle import ROOT
from bench.machine_floor import FloorReport
from bench.machine_floor import measure as measure_floor
from bench.sections import write_section
from bench.stats import Percentiles
from contract.states import RigState
from server.clock import SimulatedClock
from server.rig_spec import RigSpec
from server.testrobot.robot_loop import RobotLoop
from server.testrobot.robot_params import RobotParams, prepare_robot_change

HEADING = "## 11. Hip test robot: the live loop's tick"
WALK_S = 20.0
LANDED_S = 30.0
FLOOR_S = 5.0


@dataclass(frozen=True, slots=True)
class Run:
    ticks: Percentiles
    realtime_factor: float
    """Simulated time over the wall time of its ticks."""


@dataclass(frozen=True, slots=True)
class LoopBench:
    homing: Run
    in_air: Run
    landed: Run
    floor: FloorReport | None
    load_before: str
    load_after: str


def _load() -> str:
    return " / ".join(f"{x:.2f}" for x in os.getloadavg())


class _Timed:
    def __init__(self, params: RobotParams) -> None:
        self.loop = RobotLoop(RigSpec(rig_type="testrobot", params=params), lambda event: None)
        self._clock = iter(SimulatedClock(0.001, 10_000.0))

    def run(self, seconds: float | None = None, until_idle: bool = False) -> Run:
        durations_ns: list[int] = []
        loop, clock = self.loop, self._clock
        ticks = round((seconds or 600.0) * 1000)
        for _ in range(ticks):
            tick = next(clock)
            start = time.perf_counter_ns()
            loop.tick(tick, 0.0)
            durations_ns.append(time.perf_counter_ns() - start)
            if until_idle and loop.state is not RigState.HOMING:
                break
        return Run(Percentiles.of_ns(durations_ns), len(durations_ns) * 1e6 / sum(durations_ns))


def measure(with_floor: bool = True) -> LoopBench:
    before = _load()
    air = _Timed(RobotParams())
    air.loop.command("home", "bench")
    homing = air.run(until_idle=True)
    air.loop.command("start", "bench")
    in_air = air.run(WALK_S)
    landed_params = RobotParams(vertical_bias_m=0.06, force_peak_N=450.0)
    landed = _Timed(landed_params)
    landed.loop.command("home", "bench")
    landed.run(until_idle=True)
    landed.loop.change_params(prepare_robot_change(RobotParams(), landed_params, "bench"))
    landed.loop.command("start", "bench")
    landed_run = landed.run(LANDED_S)
    floor = measure_floor(FLOOR_S, idle_poll=True).report if with_floor else None
    return LoopBench(homing, in_air, landed_run, floor, before, _load())


def _row(name: str, r: Run) -> str:
    t = r.ticks
    return (
        f"| {name} | {t.count} | {t.p50_us:.0f} | {t.p99_us:.0f} | {t.max_us:.0f} | "
        f"{t.over_limit} | {r.realtime_factor:.1f} |"
    )


def loop_lines(r: LoopBench) -> list[str]:
    lines = [
        HEADING,
        "",
        "`python -m bench.testrobot_loop`. `RobotLoop.tick` on the simulated robot, timed tick "
        "by tick on a simulated clock (no processes); each tick includes the plant's 1 ms "
        f"step. Homing from power-up, {WALK_S:g} s walking in the air at 1.0 m/s, and "
        f"{LANDED_S:g} s landing to a 450 N force peak (60 mm of operator bias first):",
        "",
        "| run | ticks | p50 us | p99 us | max us | over 1 ms | real-time factor |",
        "| --- | ---: | ---: | ---: | ---: | ---: | ---: |",
        _row("homing", r.homing),
        _row("walking, in the air", r.in_air),
        _row("walking, landed", r.landed),
        "",
    ]
    if r.floor is not None:
        f = r.floor
        lines.append(
            f"The machine's floor (bench/machine_floor.py, {FLOOR_S:g} s of a 1 kHz loop doing "
            f"nothing, idle CPUs polling): wake-ups late by {f.lateness_p50_us:.0f} us (p50), "
            f"{f.lateness_p99_us:.0f} us (p99), {f.lateness_max_us:.0f} us at most, "
            f"{f.overruns} overruns; a tick's cost comes on top of it in the loop process."
        )
    lines.append(
        f"Load average (1, 5, 15 min) {r.load_before} at the start, {r.load_after} at the end."
    )
    return lines


def main() -> int:
    write_section(ROOT / "BENCHMARKS.md", loop_lines(measure()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
