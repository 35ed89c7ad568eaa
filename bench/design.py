"""One-off cost of the LQR controller design for both actuators, uncached.

`design_sea_controller` is cached per model; its `__wrapped__` is the design itself, so
each repetition redoes the weight search, the LQR solutions and the bandwidth checks.
This runs once when a stack is built, before the loop starts.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

from bench.stats import Spread
from drivers.sim.rig import SimRigConfig
from server.control.design import DesignTargets, design_sea_controller
from server.control.sea_model import SeaModel

REPETITIONS = 3


@dataclass(frozen=True, slots=True)
class DesignTimes:
    ankle_s: Spread
    bowden_s: Spread
    both_s: Spread
    """Ankle plus Bowden design of the same repetition."""


def measure(repetitions: int = REPETITIONS) -> DesignTimes:
    rig = SimRigConfig()
    targets = DesignTargets()
    design = design_sea_controller.__wrapped__
    ankle, bowden = SeaModel.ankle(rig.ankle), SeaModel.bowden(rig.bowden)
    ankle_s: list[float] = []
    bowden_s: list[float] = []
    for _ in range(repetitions):
        start = time.perf_counter()
        design(ankle, targets)
        middle = time.perf_counter()
        design(bowden, targets)
        end = time.perf_counter()
        ankle_s.append(middle - start)
        bowden_s.append(end - middle)
    return DesignTimes(
        ankle_s=Spread.of(ankle_s),
        bowden_s=Spread.of(bowden_s),
        both_s=Spread.of([a + b for a, b in zip(ankle_s, bowden_s, strict=True)]),
    )
