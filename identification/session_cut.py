"""The experiments of a recording and their windows: what each fit reads from a `Session`.

Experiments are announced by events of kind "experiment" whose detail starts with a
phase and the experiment's name (`parse_mark`, the one place that reads those strings):
`begin NAME: ...`, `pose NAME P of N: ...` (the operator is asked for a pose), `part
NAME P of N: <pose>`, `step NAME K of N: ...`, `rest NAME K of N: ...` and `end NAME:
done | stopped by X | aborted: why` (contract/experiments.py). A step's input is commanded
from the tick of its event on; its window ends at the next event of the experiment or
after its `duration_s`, whichever comes first. A part lasts until the next part or the
end. The telemetry is turned into arrays once (`columns`), and windows into index ranges
of those arrays.
Dataflow position: between read_session and the fits.
"""

from __future__ import annotations

import itertools
import re
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from contract.messages import Event, TelemetrySample
from identification.errors import IdentificationError

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

EXPERIMENT_KIND = "experiment"
ANKLE_STEPS = "ankle-steps"
BOWDEN_STEPS = "bowden-steps"
CABLE_SPRING = "cable-spring"
EXPERIMENTS = (ANKLE_STEPS, BOWDEN_STEPS, CABLE_SPRING)
"""The experiments identified here, in the order they are reported."""

_MARK = re.compile(
    r"^(?P<phase>begin|pose|part|step|rest|end) (?P<name>[A-Za-z][\w-]*)"
    r"(?: (?P<index>\d+) of (?P<count>\d+))?: ?(?P<text>.*)$",
    re.DOTALL,
)


@dataclass(frozen=True, slots=True)
class Mark:
    """One experiment event's detail, read."""

    phase: str
    name: str
    index: int | None
    """K of a step or rest, P of a part."""
    count: int | None
    text: str


def parse_mark(detail: str) -> Mark:
    """The phase, name, K of N and text of an experiment event (until contract/experiments.py
    declares them, the strings are read here and nowhere else)."""
    match = _MARK.match(detail)
    if match is None:
        raise IdentificationError(f"an experiment event is not understood: {detail!r}")
    index, count = match["index"], match["count"]
    return Mark(
        match["phase"],
        match["name"],
        None if index is None else int(index),
        None if count is None else int(count),
        match["text"],
    )


@dataclass(frozen=True, slots=True)
class Window:
    """A step (or a part) of an experiment, as ticks: seq in [start_seq, stop_seq)."""

    index: int
    """K of the step (P of a part)."""
    part: int
    amplitude: float
    """The step's height (A, or N for the cable spring's reference); 0 for a part."""
    start_seq: int
    stop_seq: int
    label: str
    """The text of its event: the pose of a part."""


@dataclass(frozen=True, slots=True)
class ExperimentRun:
    name: str
    begin_t_s: float
    end_t_s: float
    outcome: str
    """What its end said: done, stopped by X, aborted: why."""
    steps: tuple[Window, ...]
    parts: tuple[Window, ...]

    @property
    def completed(self) -> bool:
        return self.outcome == "done"


def _number(event: Event, key: str) -> float | None:
    value = None if event.new is None else event.new.get(key)
    return None if value is None else float(value)


def find_experiments(events: Sequence[Event], period_s: float) -> list[ExperimentRun]:
    """Every experiment run in the events, in order; a run without its end is an error."""
    marked = [(e, parse_mark(e.detail)) for e in events if e.kind == EXPERIMENT_KIND]
    runs: list[ExperimentRun] = []
    begin: int | None = None
    for i, (event, mark) in enumerate(marked):
        if mark.phase == "begin":
            if begin is not None:
                open_name = marked[begin][1].name
                raise IdentificationError(
                    f"{mark.name}: begins at t {event.t_s:.3f} s while {open_name} has not ended"
                )
            begin = i
        elif begin is None or marked[begin][1].name != mark.name:
            raise IdentificationError(
                f"{mark.name}: {mark.phase} at t {event.t_s:.3f} s without its begin "
                "(the recording starts inside the experiment)"
            )
        elif mark.phase == "end":
            runs.append(_run(marked[begin : i + 1], period_s))
            begin = None
    if begin is not None:
        event, mark = marked[begin]
        raise IdentificationError(
            f"{mark.name}: begun at t {event.t_s:.3f} s but never ended "
            "(the recording stops inside the experiment)"
        )
    return runs


def _run(marked: list[tuple[Event, Mark]], period_s: float) -> ExperimentRun:
    (first, mark), (last, end) = marked[0], marked[-1]
    steps: list[Window] = []
    parts: list[Window] = []
    part = 1
    for (event, m), (following, _) in itertools.pairwise(marked):
        if m.phase == "part":
            part = m.index or part
            stop = next(
                (e.seq for e, n in marked if e.seq > event.seq and n.phase in {"part", "end"})
            )
            parts.append(Window(part, part, 0.0, event.seq, stop, m.text))
        elif m.phase == "step":
            index = int(_number(event, "step") or m.index or len(steps) + 1)
            duration_s = _number(event, "duration_s")
            stop = following.seq
            if duration_s is not None:
                stop = min(stop, event.seq + round(duration_s / period_s))
            step_part = int(_number(event, "part") or part)
            amplitude = _number(event, "amplitude") or 0.0
            steps.append(Window(index, step_part, amplitude, event.seq, stop, m.text))
    return ExperimentRun(mark.name, first.t_s, last.t_s, end.text, tuple(steps), tuple(parts))


class Columns:
    """The telemetry signals the fits read, as arrays (one entry per sample, seq order)."""

    __slots__ = (
        "alpha_rad",
        "bowden_angle_rad",
        "bowden_current_A",
        "bowden_force_N",
        "bowden_force_des_N",
        "bowden_velocity_rad_s",
        "knee_rad",
        "prosthesis_angle_rad",
        "prosthesis_current_A",
        "prosthesis_torque_Nm",
        "prosthesis_velocity_rad_s",
        "seq",
        "t_s",
    )

    def __init__(self, samples: Sequence[TelemetrySample]) -> None:
        def column(name: str) -> FloatArray:
            return np.fromiter((getattr(s, name) for s in samples), np.float64, len(samples))

        self.seq: IntArray = np.fromiter((s.seq for s in samples), np.int64, len(samples))
        self.t_s = column("t_s")
        self.prosthesis_current_A = column("prosthesis_current_A")
        self.prosthesis_velocity_rad_s = column("prosthesis_motor_velocity_rad_s")
        self.prosthesis_angle_rad = column("prosthesis_motor_angle_rad")
        self.prosthesis_torque_Nm = column("prosthesis_torque_Nm")
        self.alpha_rad = column("ankle_angle_rad")
        self.bowden_current_A = column("bowden_current_A")
        self.bowden_velocity_rad_s = column("bowden_motor_velocity_rad_s")
        self.bowden_angle_rad = column("bowden_motor_angle_rad")
        self.bowden_force_N = column("bowden_force_N")
        self.bowden_force_des_N = column("bowden_force_des_N")
        self.knee_rad = column("knee_angle_rad")

    def period_s(self) -> float:
        """The tick period: the median time per seq."""
        if len(self.seq) < 2:
            return 0.001
        return float(np.median(np.diff(self.t_s) / np.maximum(np.diff(self.seq), 1)))

    def indices(self, window: Window, experiment: str, what: str) -> slice:
        """The samples of a window, which must have every tick."""
        lo = int(np.searchsorted(self.seq, window.start_seq))
        hi = int(np.searchsorted(self.seq, window.stop_seq))
        ticks = window.stop_seq - window.start_seq
        if hi - lo != ticks or ticks <= 0:
            raise IdentificationError(
                f"{experiment}: {what} {window.index} lacks telemetry "
                f"({hi - lo} of {ticks} ticks recorded)"
            )
        return slice(lo, hi)
