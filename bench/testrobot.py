"""BENCHMARKS.md §10: how much faster than real time the hip test robot simulates.

`python -m bench.testrobot` runs `server.testrobot.simulate.run_testrobot` (the plant of
drivers/sim/testrobot/ at 1 kHz under the sliding-mode control, as `biartic simulate
--rig-type testrobot` runs it) in the air and landed, several times each, and reports
the real-time factor (simulated / wall time) with its spread; beside it, the plant's
step alone, timed call by call, which bounds what the whole loop can reach. The section
replaces its previous one in BENCHMARKS.md.
Dataflow position: outside the rig, around the robot's offline loop.
"""

from __future__ import annotations

import os
import sys
import time
from dataclasses import dataclass

from bench.can_cycle import ROOT
from bench.sections import write_section
from bench.stats import Spread
from drivers.backends import RobotState, TestRobotModel, TestRobotParams
from server.testrobot.simulate import TestRobotConfig, run_testrobot

HEADING = "## 10. Hip test robot"
REPETITIONS = 3
DURATION_S = 20.0
PLANT_STEPS = 5_000
HOLD_VOLTAGE_V = 0.655
"""-g (m1 + m2 + m3) / k1 of eq. 11 with Table 1's values: the carriage held still."""


@dataclass(frozen=True, slots=True)
class TestRobotBench:
    __test__ = False

    in_air: Spread
    landed: Spread
    plant_step_us: Spread
    """The plant's 1 ms step alone (RK4, two substeps), microseconds per call."""
    load_before: str
    load_after: str


def _load() -> str:
    return " / ".join(f"{x:.2f}" for x in os.getloadavg())


def _plant_step_us() -> float:
    """A swinging leg, the carriage held by the eq. 11 voltage, in runs of 1 s from rest."""
    model = TestRobotModel(TestRobotParams())
    start_state = RobotState(q1_m=0.02, q2_rad=1.9, q3_rad=0.3)
    hold_V = (-HOLD_VOLTAGE_V, 0.0)
    elapsed_ns = 0
    for _ in range(PLANT_STEPS // 1000):
        state = start_state
        start = time.perf_counter_ns()
        for _ in range(1000):
            state = model.step(state, hold_V, 0.001)
        elapsed_ns += time.perf_counter_ns() - start
    return elapsed_ns / PLANT_STEPS / 1e3


def measure() -> TestRobotBench:
    before = _load()
    air = [
        run_testrobot(TestRobotConfig(duration_s=DURATION_S, force_peak_N=0.0)).metrics
        for _ in range(REPETITIONS)
    ]
    landed = [
        run_testrobot(TestRobotConfig(duration_s=DURATION_S)).metrics for _ in range(REPETITIONS)
    ]
    steps = [_plant_step_us() for _ in range(REPETITIONS)]
    return TestRobotBench(
        Spread.of([m.realtime_factor for m in air]),
        Spread.of([m.realtime_factor for m in landed]),
        Spread.of(steps),
        before,
        _load(),
    )


def _spread(s: Spread, unit: str = "") -> str:
    return f"{s.median:.1f}{unit} ({s.low:.1f}-{s.high:.1f})"


def testrobot_lines(r: TestRobotBench) -> list[str]:
    return [
        HEADING,
        "",
        "`python -m bench.testrobot`. `run_testrobot` at 1.0 m/s for "
        f"{DURATION_S:g} s of simulated time, {REPETITIONS} runs each, median (lowest-highest):",
        "",
        "| run | real-time factor |",
        "| --- | ---: |",
        f"| in the air | {_spread(r.in_air)} |",
        f"| landed, 450 N force peak | {_spread(r.landed)} |",
        "",
        f"The plant's 1 ms step alone (RK4, two substeps) takes {_spread(r.plant_step_us, ' us')}, "
        f"a ceiling of about {1000.0 / r.plant_step_us.median:.0f} times real time for the "
        "whole loop; the rest is the sliding-mode controller, the references and the metrics. "
        f"Load average (1, 5, 15 min) {r.load_before} at the start, {r.load_after} at the end.",
    ]


def main() -> int:
    write_section(ROOT / "BENCHMARKS.md", testrobot_lines(measure()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
