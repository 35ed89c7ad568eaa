"""`biartic identify --rig NAME --experiment NAME|all`: run experiments on a live server,
record them and fit them in one go.

A recorder of its own (recordings/recorder.py, one continuous file in `--record-dir`)
records the rig while this client asks the server for each experiment in turn and
follows its events. When an experiment asks for a pose (hardware: the server waits for
the operator), the instruction is printed and Enter confirms it; Ctrl-C stops the
experiment and ends the run. After the last experiment the file is closed and fitted as
`biartic identify FILE` fits it. Dataflow position: an operator's client of the bus.
"""

from __future__ import annotations

import queue
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path

import msgspec
import zenoh

from contract.bus import RigKeys, zenoh_config
from contract.experiments import ExperimentName, ExperimentPhase, parse_experiment_detail
from contract.messages import Event, Reply
from contract.requests import CommandRequest
from recordings.recorder import Recorder, RecorderOptions

ALL = "all"
RECORDER_READY_TIMEOUT_S = 10.0
"""The recorder must have opened its file this soon (the server publishes telemetry)."""
QUIET_TIMEOUT_S = 120.0
"""An experiment that sends no event for this long (outside a pose) has been lost."""


class LiveRunError(RuntimeError):
    """The run could not go on: the server refused, went quiet, or an experiment ended
    otherwise than done."""


def experiments_of(choice: str) -> list[ExperimentName]:
    """`all` or one name; ValueError naming the choices for anything else."""
    if choice == ALL:
        return list(ExperimentName)
    try:
        return [ExperimentName(choice)]
    except ValueError:
        names = ", ".join([ALL, *ExperimentName])
        raise ValueError(f"--experiment must be one of {names}, not {choice!r}") from None


class LiveIdentification:
    """One run: a recorder, a command client and the events of the rig."""

    def __init__(
        self,
        rig: str,
        connect: tuple[str, ...],
        record_dir: Path,
        confirm: Callable[[str], bool],
        say: Callable[[str], None],
    ) -> None:
        self.keys = RigKeys(rig)
        self._confirm = confirm
        self._say = say
        self._recorder = Recorder(RecorderOptions(rig, record_dir, connect, continuous=True))
        self._recording = threading.Thread(target=self._recorder.run, daemon=True)
        self._session = zenoh.open(zenoh_config(connect=list(connect)))
        self._events: queue.SimpleQueue[Event] = queue.SimpleQueue()
        self._subscriber = self._session.declare_subscriber(self.keys.events, self._on_event)

    def _on_event(self, sample: zenoh.Sample) -> None:
        try:
            self._events.put(msgspec.json.decode(sample.payload.to_bytes(), type=Event))
        except (msgspec.DecodeError, msgspec.ValidationError):
            return

    def run(self, names: list[ExperimentName], amplitude: float | None) -> Path:
        """Every experiment in turn; the recording's path."""
        self._recording.start()
        deadline = time.monotonic() + RECORDER_READY_TIMEOUT_S
        while not self._recorder.status().file:
            if time.monotonic() > deadline:
                raise LiveRunError(
                    f"no telemetry from rig {self.keys.rig!r} within "
                    f"{RECORDER_READY_TIMEOUT_S:g} s: is its server running?"
                )
            time.sleep(0.05)
        for name in names:
            self._run_one(name, amplitude)
        time.sleep(0.3)  # the last ticks reach the recorder
        self._recorder.stop()
        self._recording.join()
        return Path(self._recorder.status().file)

    def _run_one(self, name: ExperimentName, amplitude: float | None) -> None:
        fields: dict[str, object] = {"name": str(name)}
        if amplitude is not None:
            fields["amplitude"] = amplitude
        reply = self._command("experiment", fields)
        if not reply.ok:
            raise LiveRunError(f"{name}: {reply.error}")
        self._say(f"{name}: running")
        try:
            self._follow(name)
        except KeyboardInterrupt:
            self._command("stop", {})
            raise LiveRunError(f"{name}: stopped from the keyboard") from None

    def _follow(self, name: ExperimentName) -> None:
        while True:
            try:
                event = self._events.get(timeout=QUIET_TIMEOUT_S)
            except queue.Empty:
                raise LiveRunError(f"{name}: no event for {QUIET_TIMEOUT_S:g} s") from None
            parsed = parse_experiment_detail(event.detail) if event.kind == "experiment" else None
            if parsed is None or parsed[1] is not name:
                if event.kind == "fault":
                    self._say(f"fault: {event.detail}")
                continue
            phase = parsed[0]
            self._say(f"  {event.detail}")
            if phase is ExperimentPhase.POSE and event.detail.endswith("confirm when ready"):
                if not self._confirm(event.detail):
                    self._command("stop", {})
                    raise LiveRunError(f"{name}: the pose was not confirmed")
                reply = self._command("confirm", {})
                if not reply.ok:
                    raise LiveRunError(f"{name}: {reply.error}")
            if phase is ExperimentPhase.END:
                if event.detail != f"end {name}: done":
                    raise LiveRunError(event.detail)
                return

    def _command(self, name: str, fields: dict[str, object]) -> Reply:
        payload = msgspec.json.encode(msgspec.convert({"command": name, **fields}, CommandRequest))
        for answer in self._session.get(self.keys.command, payload=payload, timeout=5.0):
            body = answer.ok.payload.to_bytes() if answer.ok is not None else b""
            try:
                return msgspec.json.decode(body, type=Reply)
            except (msgspec.DecodeError, msgspec.ValidationError):
                break
        raise LiveRunError(f"rig {self.keys.rig!r} did not answer {name}")

    def close(self) -> None:
        self._recorder.stop()
        if self._recording.is_alive():
            self._recording.join()
        self._recorder.close()
        self._subscriber.undeclare()  # type: ignore[no-untyped-call]
        self._session.close()  # type: ignore[no-untyped-call]


def confirm_on_terminal(detail: str) -> bool:
    """Print what the operator must do and wait for Enter (False on end of input)."""
    print(f"\n{detail}\nPress Enter when the pose is taken (Ctrl-D to stop).", flush=True)
    return sys.stdin.readline() != ""
