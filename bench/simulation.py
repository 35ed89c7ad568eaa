"""Real-time factor of `biartic simulate --duration 60`: `run_simulation` on its defaults.

The factor is the simulation's own (simulated seconds over the wall time of the tick loop,
which includes the stack, the world and keeping every sample). The whole call, with set-up
and the stride metrics, is timed beside it. The controller designs are cached before the
first repetition, as they would be after one run in the same process.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

from bench.stats import Spread
from drivers.sim.rig import SimRigConfig
from server.control.design import DesignTargets, design_sea_controller
from server.control.sea_model import SeaModel
from server.simulate import SimulationConfig, run_simulation
from server.stack import ControllerKind

REPETITIONS = 3
DURATION_S = 60.0


@dataclass(frozen=True, slots=True)
class RealtimeFactor:
    kind: ControllerKind
    duration_s: float
    realtime_factor: Spread
    """Simulated s per wall s of the tick loop."""
    loop_wall_s: Spread
    call_wall_s: Spread
    """The whole `run_simulation` call."""


def _cache_designs() -> None:
    rig = SimRigConfig()
    design_sea_controller(SeaModel.ankle(rig.ankle), DesignTargets())
    design_sea_controller(SeaModel.bowden(rig.bowden), DesignTargets())


def measure(
    kind: ControllerKind, repetitions: int = REPETITIONS, duration_s: float = DURATION_S
) -> RealtimeFactor:
    config = SimulationConfig(duration_s=duration_s, controller=kind)
    _cache_designs()
    factors: list[float] = []
    loop_s: list[float] = []
    call_s: list[float] = []
    for _ in range(repetitions):
        start = time.perf_counter()
        result = run_simulation(config)
        call_s.append(time.perf_counter() - start)
        factors.append(result.realtime_factor)
        loop_s.append(result.wall_time_s)
        del result
    return RealtimeFactor(
        kind=kind,
        duration_s=duration_s,
        realtime_factor=Spread.of(factors),
        loop_wall_s=Spread.of(loop_s),
        call_wall_s=Spread.of(call_s),
    )
