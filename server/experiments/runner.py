"""One running experiment: its parts in order, each after its pose, announced by events.

`ExperimentRunner.compute(frame)` is called by the loop in the `experiment` state, in
place of the control stack, and returns this tick's currents; the safety gate limits
them as always. Before each part the wearer takes the part's pose: a simulated rig is
told to (`SimulationControls.take_pose`), on hardware the runner holds zero current
and waits for the operator's `confirm`. It ends by itself (`done`), by `stop`, or when
the rig leaves the experiment state (E-STOP, a fault), and says so in its last event.
Dataflow position: `step controllers`, in the experiment state.
"""

from __future__ import annotations

from collections.abc import Callable

from contract.experiments import (
    POSE_INSTRUCTIONS,
    ExperimentInfo,
    ExperimentName,
    ExperimentPhase,
    Pose,
    experiment_detail,
)
from drivers.interfaces import SimulationControls
from server.experiments.context import Currents, ExperimentAbortError, ExperimentContext, Program
from server.experiments.motions import hold_zero
from server.experiments.programs import ankle_steps, bowden_steps, cable_spring
from server.sensing import SensorFrame

POSE_SETTLE_S = 0.3
"""Zero current after a pose is taken, before the part begins."""

_PROGRAMS: dict[ExperimentName, Callable[[ExperimentContext, float], Program]] = {
    ExperimentName.ANKLE_STEPS: ankle_steps,
    ExperimentName.BOWDEN_STEPS: bowden_steps,
    ExperimentName.CABLE_SPRING: cable_spring,
}


class ExperimentRunner:
    """The parts of one experiment, driven tick by tick."""

    def __init__(
        self,
        info: ExperimentInfo,
        amplitude: float,
        ctx: ExperimentContext,
        simulation: SimulationControls | None,
        emit: Callable[[str, dict[str, float] | None], None],
    ) -> None:
        self.info = info
        self.amplitude = amplitude
        self.ctx = ctx
        self._simulation = simulation
        self._emit = emit
        self.waiting_for_pose: Pose | None = None
        """The pose the operator is asked to take (hardware), until `confirm`."""
        self.finished = False
        self._ticks = self._run()
        unit = info.amplitude_unit
        self._event(
            ExperimentPhase.BEGIN,
            f": {amplitude:g} {unit}: {info.summary}",
            {"amplitude": amplitude},
        )

    def compute(self, frame: SensorFrame) -> tuple[Currents, str | None]:
        """This tick's currents, and why the experiment ended if it did at this tick
        (the currents are zero then)."""
        self.ctx.frame = frame
        try:
            return next(self._ticks), None
        except StopIteration:
            return self.end("done"), "done"
        except ExperimentAbortError as error:
            why = f"aborted: {error}"
            return self.end(why), why

    def confirm(self, who: str) -> str:
        """The operator has taken the pose asked for; why not, if nothing was asked."""
        if self.waiting_for_pose is None:
            return f"confirm refused: {self.info.name} is not waiting for a pose"
        pose, self.waiting_for_pose = self.waiting_for_pose, None
        self._event(ExperimentPhase.POSE, f": {pose} taken ({who})", None)
        return ""

    def end(self, why: str) -> Currents:
        """The last event; zero current from here. Idempotent."""
        if not self.finished:
            self.finished = True
            self._ticks.close()
            self._event(ExperimentPhase.END, f": {why}", None)
            if self._simulation is not None:
                self._simulation.take_pose(Pose.WALKING)
        return 0.0, 0.0

    def _run(self) -> Program:
        poses = self.info.poses
        program = _PROGRAMS[self.info.name]
        for index, pose in enumerate(poses, 1):
            self.ctx.part = index
            yield from self._take_pose(pose, index, len(poses))
            self._event(
                ExperimentPhase.PART,
                f" {index} of {len(poses)}: {pose}",
                {"part": float(index), "parts": float(len(poses))},
            )
            yield from program(self.ctx, self.amplitude)

    def _take_pose(self, pose: Pose, index: int, parts: int) -> Program:
        if self._simulation is not None:
            self._simulation.take_pose(pose)
        else:
            self.waiting_for_pose = pose
            self._event(
                ExperimentPhase.POSE,
                f" {index} of {parts}: {pose}: {POSE_INSTRUCTIONS[pose]}; confirm when ready",
                {"part": float(index), "parts": float(parts)},
            )
            while self.waiting_for_pose is not None:  # until `confirm`
                yield 0.0, 0.0
        yield from hold_zero(self.ctx, POSE_SETTLE_S)

    def _event(self, phase: ExperimentPhase, text: str, numbers: dict[str, float] | None) -> None:
        self._emit(experiment_detail(phase, self.info.name, text), numbers)
