"""The walk every per-tick measurement runs: the simulated rig and a started control stack.

The same set-up as `server.simulate.run_simulation` (it is `simulated_walk`), handed back
so that a measurement can drive `for tick in clock:` and time its parts.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator
from contextlib import contextmanager

from drivers.sim.backend import SimulatedBackend
from drivers.sim.rig import SimulatedRig
from server import simulate
from server.simulate import SimulationConfig
from server.stack import ControllerKind, ControlStack

WALK = SimulationConfig(speed_m_s=1.0, kappa=0.3, mass_kg=85.0)
"""1.0 m/s, kappa 0.3, an 85 kg user; the other fields are `biartic simulate`'s defaults."""


def walk_config(kind: ControllerKind) -> SimulationConfig:
    return dataclasses.replace(WALK, controller=kind)


@contextmanager
def simulated_walk(kind: ControllerKind) -> Iterator[tuple[SimulatedRig, ControlStack]]:
    """The simulated world and its control stack, started; the rig commands zero current
    on exit. The benchmarks step the world themselves, to time it apart from the stack."""
    with simulate.simulated_walk(walk_config(kind)) as walk:
        backend = walk.backend
        if not isinstance(backend, SimulatedBackend):
            raise TypeError(f"the walk runs on {backend.kind}, not the simulator")
        yield backend.rig, walk.stack
