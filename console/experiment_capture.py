"""An identification experiment as the console follows it: its progress and its recording.

The rig client hands every telemetry sample and every event to `ExperimentCapture`,
from Zenoh's callback threads. From an experiment's `begin` event to its `end` the
capture keeps every sample (the console's telemetry_batch subscription carries each
1 kHz tick, not a decimation) and every event, so that a fit gets what a session file
would have held; a short pre-roll of the newest samples covers a batch that arrived
before the `begin` event did. While the rig waits for the operator to take a pose no
sample is kept: no fit reads them, and a pose may take minutes. After the `end` it waits
for the samples up to the end's tick (at most `TAIL_WAIT_S`); then `take_finished()`
hands the run over, once. The event texts are contract/experiments.py's.
Dataflow position: the console, between the rig client and the identify panel.
"""

from __future__ import annotations

import collections
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from contract.experiments import ExperimentPhase, parse_experiment_detail
from contract.messages import Event, TelemetrySample

PREROLL_TICKS = 200
"""Samples kept before any experiment, so a batch that beat the `begin` event is not lost."""
MAX_SAMPLES = 90_000
"""90 s at 1 kHz (about 90 MB): the longest experiment runs 30 s on the simulated rig."""
TAIL_WAIT_S = 2.0
"""After the `end` event, how long to wait for the telemetry up to its tick."""
_WAITING = "confirm when ready"
"""How a pose event that asks the operator for a pose ends."""


@dataclass(frozen=True, slots=True)
class ExperimentRun:
    """One experiment as the console saw it, from its `begin` (if seen) to its `end`."""

    name: str
    outcome: str
    """`done`, `stopped by WHO` or `aborted: WHY`, as the `end` event says."""
    samples: tuple[TelemetrySample, ...]
    events: tuple[Event, ...]
    seen_begin: bool
    """False for a console that came (or turned to the rig) while it ran: no recording."""
    missing: int
    """Ticks between the first and the last sample kept that did not arrive (pose waits
    excepted)."""
    truncated: bool
    """The run was longer than MAX_SAMPLES: only its start was kept."""

    @property
    def done(self) -> bool:
        return self.outcome == "done"


def _words(detail: str) -> tuple[ExperimentPhase, str, str] | None:
    """(phase, name, the rest after `PHASE NAME`) of an experiment event's detail."""
    parsed = parse_experiment_detail(detail)
    if parsed is None:
        return None
    phase, name = parsed
    rest = detail[len(phase) + 1 + len(name) :]
    return phase, str(name), rest


def progress_line(detail: str) -> str:
    """What a page says of an experiment's latest event: `bowden-steps: step 3 of 6:
    +0.450 A for 1 s`; the detail itself when it is not an experiment's."""
    words = _words(detail)
    if words is None:
        return detail
    phase, name, rest = words
    if phase is ExperimentPhase.BEGIN:
        amplitude = rest.removeprefix(": ").split(": ", 1)[0]
        return f"{name}: started at {amplitude}"
    if phase is ExperimentPhase.END:
        return f"{name}: ended: {rest.removeprefix(': ')}"
    return f"{name}: {phase}{rest}"


def pose_request(detail: str) -> str:
    """The instruction of a `pose NAME P of N: POSE: ...; confirm when ready` event
    (`part 1 of 2: standing-knee-straight: attach the cable...`); empty for any other."""
    words = _words(detail)
    if words is None or words[0] is not ExperimentPhase.POSE or not detail.endswith(_WAITING):
        return ""
    instruction = words[2].strip().removesuffix(_WAITING).rstrip("; ")
    return f"part {instruction}"


def end_outcome(detail: str) -> str | None:
    """`done`, `stopped by WHO` or `aborted: WHY` of an `end` event; None for another."""
    words = _words(detail)
    if words is None or words[0] is not ExperimentPhase.END:
        return None
    return words[2].removeprefix(": ")


class ExperimentCapture:
    """The running experiment's samples and events, and the latest experiment event."""

    def __init__(
        self, clock: Callable[[], float] = time.monotonic, max_samples: int = MAX_SAMPLES
    ) -> None:
        self._clock = clock
        self._max_samples = max_samples
        self._lock = threading.Lock()
        self._preroll: collections.deque[TelemetrySample] = collections.deque(
            maxlen=2 * PREROLL_TICKS
        )
        self.latest_detail = ""
        """The newest experiment event's detail; empty before the first."""
        self.serial = 0
        """Counts the experiments begun and the clears: a view's result is for one serial."""
        self._reset_run()

    def _reset_run(self) -> None:
        self._name = ""
        self._recording = False
        self._samples: list[TelemetrySample] = []
        self._events: list[Event] = []
        self._kept_seq = -1
        self._pose_wait = False
        self._truncated = False
        self._end: Event | None = None
        self._end_s = 0.0
        self._seen_begin = False

    def clear(self) -> None:
        """Another rig (or the same one again): nothing of before stays."""
        with self._lock:
            self._preroll.clear()
            self.latest_detail = ""
            self.serial += 1
            self._reset_run()

    @property
    def running(self) -> str:
        """The name of the experiment between its `begin` and its `end`; empty if none."""
        with self._lock:
            return self._name if self._end is None else ""

    def add_samples(self, samples: Sequence[TelemetrySample]) -> None:
        with self._lock:
            self._preroll.extend(samples)
            if self._recording and not self._pose_wait:
                self._keep(samples)

    def _keep(self, samples: Sequence[TelemetrySample]) -> None:
        for sample in samples:
            if sample.seq <= self._kept_seq:
                continue  # already kept from the pre-roll
            if len(self._samples) >= self._max_samples:
                self._truncated = True
                self._recording = False
                return
            self._samples.append(sample)
            self._kept_seq = sample.seq

    def add_event(self, event: Event) -> None:
        with self._lock:
            if self._recording or self._end is not None:
                self._events.append(event)
            if event.kind != "experiment":
                return
            words = _words(event.detail)
            if words is None:
                return
            phase, name, _ = words
            self.latest_detail = event.detail
            if phase is ExperimentPhase.BEGIN:
                self._reset_run()
                self.serial += 1
                self._name, self._recording, self._seen_begin = name, True, True
                self._events = [event]
                # a batch may have beaten the event here: the pre-roll has its samples
                self._keep([s for s in self._preroll if s.seq >= event.seq - PREROLL_TICKS])
            elif phase is ExperimentPhase.POSE:
                if pose_request(event.detail):
                    self._pose_wait = True
                elif self._pose_wait:
                    self._pose_wait = False
                    self._kept_seq = max(self._kept_seq, event.seq - 1)
            elif phase is ExperimentPhase.END:
                if not self._seen_begin:
                    self._name, self._events = name, [event]
                self._end, self._end_s = event, self._clock()
            else:
                self._name = self._name or name

    def take_finished(self) -> ExperimentRun | None:
        """The experiment that ended, once its samples up to the end's tick are in (or
        TAIL_WAIT_S passed); None while none has."""
        with self._lock:
            end = self._end
            if end is None:
                return None
            tail_in = not self._recording or self._kept_seq >= end.seq
            if not tail_in and self._clock() - self._end_s < TAIL_WAIT_S:
                return None
            samples = tuple(self._samples)
            run = ExperimentRun(
                name=self._name,
                outcome=end_outcome(end.detail) or end.detail,
                samples=samples,
                events=tuple(self._events),
                seen_begin=self._seen_begin,
                missing=_missing(samples, self._events),
                truncated=self._truncated,
            )
            self._reset_run()
            return run


def _missing(samples: Sequence[TelemetrySample], events: Sequence[Event]) -> int:
    """Ticks without a sample between the first and the last, except during pose waits."""
    if len(samples) < 2:
        return 0
    gaps = samples[-1].seq - samples[0].seq + 1 - len(samples)  # kept in seq order, once
    waits = 0
    asked: int | None = None
    for event in events:
        words = _words(event.detail) if event.kind == "experiment" else None
        if words is None or words[0] is not ExperimentPhase.POSE:
            continue
        if pose_request(event.detail):
            asked = event.seq
        elif asked is not None:
            waits += event.seq - asked
            asked = None
    return max(gaps - waits, 0)
