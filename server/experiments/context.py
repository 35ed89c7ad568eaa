"""What an experiment's program sees and does, tick by tick.

A program is a generator: each `yield` hands the loop this tick's (prosthesis, Bowden)
motor currents, and on the next tick `ExperimentContext.frame` holds that tick's
readings. It announces its steps and rests through the context (events of kind
`experiment`), raises `ExperimentAbortError` when the rig does not do what it should, and
never waits: a program that has nothing to do yields zeros.
Dataflow position: `step controllers`, in the experiment state.
"""

from __future__ import annotations

from collections.abc import Callable, Generator

from contract.experiments import ExperimentName, ExperimentPhase, experiment_detail
from drivers.interfaces import AnkleProsthesisParams, BowdenActuatorParams
from server.sensing import SensorFrame
from server.stack import TorqueController

Currents = tuple[float, float]
Program = Generator[Currents, None, None]
"""A part of an experiment: yields (prosthesis, Bowden) current per tick."""
Emit = Callable[[str, dict[str, float] | None], None]
"""An experiment event: its detail and its numbers."""


class ExperimentAbortError(Exception):
    """The rig did not do what the experiment needs (it did not come to rest, the cable
    did not tighten); the experiment ends, the rig goes idle at zero current."""


class ExperimentContext:
    """The readings of this tick, the devices' nominal parameters and the events."""

    def __init__(
        self,
        name: ExperimentName,
        frame: SensorFrame,
        period_s: float,
        ankle: AnkleProsthesisParams,
        bowden: BowdenActuatorParams,
        ankle_torque_controller: TorqueController,
        emit: Emit,
    ) -> None:
        self.name = name
        self.frame = frame
        """Refilled by the loop before every tick of the program."""
        self.period_s = period_s
        self.ankle = ankle
        self.bowden = bowden
        self.ankle_torque_controller = ankle_torque_controller
        """The prosthesis's own torque controller, for holding zero torque."""
        self._emit = emit
        self.part = 1
        self.prosthesis_torque_des_Nm = 0.0
        """What the telemetry reports as the desired prosthesis torque."""
        self.bowden_force_des_N = 0.0
        """What the telemetry reports as the desired cable force (the force reference)."""

    def ticks(self, duration_s: float) -> int:
        return max(1, round(duration_s / self.period_s))

    def step(self, k: int, n: int, amplitude: float, duration_s: float, text: str) -> None:
        """Step k of n starts at this tick: its input is commanded from this tick on."""
        numbers = {
            "step": float(k),
            "steps": float(n),
            "part": float(self.part),
            "amplitude": amplitude,
            "duration_s": duration_s,
        }
        self._emit(self._detail(ExperimentPhase.STEP, f" {k} of {n}: {text}"), numbers)

    def rest(self, k: int, n: int, text: str) -> None:
        self._emit(self._detail(ExperimentPhase.REST, f" {k} of {n}: {text}"), None)

    def _detail(self, phase: ExperimentPhase, text: str) -> str:
        return experiment_detail(phase, self.name, text)
