"""The recorder: a bus client of one rig that writes its sessions to MCAP files.

Zenoh callbacks only queue what arrives (telemetry_batch, status, events, security); one
writer thread takes it from the queue, decides where sessions begin and end, and writes
them (recordings/session_writer.py), so no callback ever waits for the disk. A session
starts at the tick of the `running` (or `experiment`, or the test robot's `homing`) state
event and ends at the tick of the next `idle`, `estop` or `fault` one (the stop's
ramp-down is in it); the ticks that arrive before the event that opens the session are
kept from a two-second pre-roll. With `continuous` one file spans the recorder's whole
run instead.

The rig's type (contract/rig_types.py) decides how its telemetry decodes and what the
session's telemetry channel holds; the recorder learns it from the rig's status (or,
when a session is to open before any status came, from its description). Telemetry
that arrives before is kept undecoded for the pre-roll; a rig whose type changes (another
server under the same name) ends the open session. When the server goes (its liveliness
token is withdrawn, or its link lost: a server killed mid-session) the open session ends
at once with `ended = "server lost"`, every tick that reached the recorder in it, and
what the recorder knew of that server is forgotten.

The recorder answers biartic/<rig>/recorder (record on or off, the operator's notes)
and publishes `RecorderStatus` on biartic/<rig>/recorder/status twice a second. A write
that fails (disk full, a directory that cannot be written) ends the session with the
file kept as far as it got, and the status says why; the next session tries again, and
the rig, another process, never notices.
Dataflow position: beside the rig on the bus, between its streams and the disk.
"""

from __future__ import annotations

import collections
import contextlib
import json
import queue
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import msgspec
import zenoh

from contract.access import SecurityEvent
from contract.bus import (
    ANY_LOOPBACK_PORT,
    SERVER_VERSION,
    TELEMETRY_BATCH_TICKS,
    RigKeys,
    zenoh_config,
)
from contract.description import RigDescription
from contract.messages import (
    ErrorReply,
    Event,
    ParamInfo,
    RecorderStatus,
    Status,
)
from contract.queries import answer
from contract.requests import RecordRequest, RequestError, decode_recorder_request
from contract.rig_types import UnknownRigTypeError, decode_samples, rig_type_name
from recordings.format import ParamSet, TickSample
from recordings.session_writer import SessionWriter, new_session_path, why_not_written

PREROLL_TICKS = 2000
SERVER_LOST = "server lost"
"""How a session ends whose server went (its liveliness token withdrawn or lost)."""
STATUS_PERIOD_S = 0.5
QUERY_TIMEOUT_S = 2.0
_ENDS = ("idle", "estop", "fault")
_STARTS = ("running", "experiment", "homing")
"""A session begins when the rig starts to move: walking, an identification experiment, or
the test robot's homing (a session of its own, so that a failed homing is on file)."""
_MOVING = ("running", "stopping", "experiment", "homing")


@dataclass(frozen=True, slots=True)
class RecorderOptions:
    rig: str
    directory: Path
    connect: tuple[str, ...]
    continuous: bool = False
    armed: bool = True
    zenoh_config_file: Path | None = None
    """A lab's Zenoh configuration (a recorder elsewhere) instead of `connect`."""


@dataclass(slots=True)
class _Open:
    writer: SessionWriter
    start_seq: int
    end_seq: int | None = None
    """Set when the session's end event arrived; the ticks up to it are still written."""
    ended: str = ""
    """How it ended, as the end event said."""
    then_start: int | None = None
    """The next session's start tick, when its start came before this one's last tick
    (a homing's idle and the start right after it)."""


@dataclass(slots=True)
class _Controls:
    """What the recorder's queryable changes, read by the writer thread."""

    armed: bool
    notes: str = ""
    notes_changed: bool = False
    open_now: bool = False
    close_now: bool = False
    lock: threading.Lock = field(default_factory=threading.Lock)


class Recorder:
    """`run()` until `stop()`; then `close()`."""

    def __init__(self, options: RecorderOptions) -> None:
        self.options = options
        self.keys = RigKeys(options.rig)
        self._queue: queue.SimpleQueue[tuple[str, bytes]] = queue.SimpleQueue()
        self._controls = _Controls(armed=options.armed)
        self._stop = threading.Event()
        self._preroll: collections.deque[TickSample] = collections.deque(maxlen=PREROLL_TICKS)
        self._undecoded: collections.deque[bytes] = collections.deque(
            maxlen=PREROLL_TICKS // TELEMETRY_BATCH_TICKS
        )
        """Telemetry messages that came before the rig said its type."""
        self._rig_type: str | None = None
        """The rig's type as its status (or description) said; None until one did."""
        self._deferred: tuple[int, str] | None = None
        """A session's (start seq, mode) that waits for the rig's type."""
        self._open: _Open | None = None
        self._state = "idle"
        """The rig's state as the events and statuses said."""
        self._last_seq = -1
        self._server_version = ""
        self._device_params = ""
        """The status's `drivers.device_params`: the device-parameter file the rig runs
        with, for each session's metadata; empty until a status came."""
        self._error = ""
        self._failed_this_run = False
        """A session of this run failed: wait for the next start (or Record) to try again."""
        self._newest: SessionWriter | None = None
        """The open session's writer, or the last one's (its counts stay after closing)."""
        # a listener of its own lets the consoles reach it (contract.bus.ANY_LOOPBACK_PORT)
        self._session = zenoh.open(
            zenoh_config(config_file=options.zenoh_config_file)
            if options.zenoh_config_file is not None
            else zenoh_config(listen=[ANY_LOOPBACK_PORT], connect=list(options.connect))
        )
        keys, s = self.keys, self._session
        self._subscribers = [
            s.declare_subscriber(keys.telemetry_batch, self._queued("telemetry")),
            s.declare_subscriber(keys.status, self._queued("status")),
            s.declare_subscriber(keys.events, self._queued("event")),
            s.declare_subscriber(keys.security, self._queued("security")),
        ]
        self._subscribers.append(s.liveliness().declare_subscriber(keys.alive, self._on_alive))
        self._queryable = s.declare_queryable(keys.recorder, self._on_query)
        self._status = s.declare_publisher(keys.recorder_status)

    def _queued(self, kind: str) -> Callable[[zenoh.Sample], None]:
        put = self._queue.put

        def on_sample(sample: zenoh.Sample) -> None:
            put((kind, sample.payload.to_bytes()))

        return on_sample

    def _on_alive(self, sample: zenoh.Sample) -> None:
        if sample.kind == zenoh.SampleKind.DELETE:  # after every sample it sent before
            self._queue.put(("gone", b""))

    # the writer thread ------------------------------------------------------------------

    def run(self) -> None:
        next_status = 0.0
        while not self._stop.is_set():
            try:
                kind, payload = self._queue.get(timeout=0.1)
                self._take(kind, payload)
            except queue.Empty:
                pass
            self._apply_controls()
            now = time.monotonic()
            if now >= next_status:
                next_status = now + STATUS_PERIOD_S
                self._publish_status()
        self._close("recorder stopped")
        self._publish_status()

    def stop(self) -> None:
        self._stop.set()

    def close(self) -> None:
        for subscriber in self._subscribers:
            subscriber.undeclare()  # type: ignore[no-untyped-call]
        self._queryable.undeclare()  # type: ignore[no-untyped-call]
        self._status.undeclare()  # type: ignore[no-untyped-call]
        self._session.close()  # type: ignore[no-untyped-call]

    def _take(self, kind: str, payload: bytes) -> None:
        try:
            if kind == "telemetry":
                self._on_telemetry(payload)
            elif kind == "status":
                self._on_status(msgspec.json.decode(payload, type=Status))
            elif kind == "gone":
                self._on_server_gone()
            elif kind == "security":
                self._on_security(msgspec.json.decode(payload, type=SecurityEvent))
            else:
                self._on_event(msgspec.json.decode(payload, type=Event))
        except (msgspec.DecodeError, msgspec.ValidationError):
            return  # not ours to record: the bus contract was broken upstream
        except OSError as error:
            self._fail(error)

    def _on_telemetry(self, payload: bytes) -> None:
        if self._rig_type is None:
            self._undecoded.append(payload)
            return
        samples: list[TickSample] = decode_samples(payload, self._rig_type)
        if not samples:
            return
        self._preroll.extend(samples)
        self._last_seq = samples[-1].seq
        if self._open is None and self._controls.armed and self.options.continuous:
            self._start(samples[0].seq, "continuous")
        session = self._open
        if session is None:
            return
        end = session.end_seq
        wanted = [
            s for s in samples if s.seq >= session.start_seq and (end is None or s.seq <= end)
        ]
        if wanted:
            session.writer.add_samples(wanted)
        if end is not None and samples[-1].seq >= end:
            self._close(session.ended)
            if session.then_start is not None:
                self._start(session.then_start, "auto")  # the pre-roll has its first ticks

    def _on_status(self, status: Status) -> None:
        self._server_version = status.server_version
        self._device_params = status.drivers.get("device_params", "")
        self._state = status.state
        if not self._learn_rig_type(status.rig_type):
            return
        if self._open is not None:
            self._open.writer.add_status(status)
        elif (
            status.state in _STARTS
            and self._controls.armed
            and not self.options.continuous
            and not self._failed_this_run
        ):
            self._start(self._last_seq + 1, "auto")  # the recorder came up mid-run

    def _on_event(self, event: Event) -> None:
        if event.kind == "state" and event.state is not None:
            self._state = event.state
            if event.state in _STARTS:
                self._failed_this_run = False  # a new start: try again
            if event.state in _ENDS and self._deferred is not None:
                self._deferred = None
                self._error = "a session ended before the rig said its rig type: not recorded"
        session = self._open
        opens = (
            event.kind == "state"
            and event.state in _STARTS
            and self._controls.armed
            and not self.options.continuous
        )
        if session is not None and session.end_seq is not None and opens:
            session.then_start = event.seq  # once this session has had its last tick
        elif session is not None:
            session.writer.add_event(event)
            if event.kind == "param":
                self._record_params(session.writer, event.seq)
            if event.kind == "state" and event.state in _ENDS and not self.options.continuous:
                session.end_seq = event.seq
                session.ended = event.state if event.state != "idle" else "stopped"
                if self._last_seq >= event.seq:
                    self._close(session.ended)
        elif opens:
            self._start(event.seq, "auto")

    def _on_security(self, event: SecurityEvent) -> None:
        """Into the open session; between sessions the server's log has it."""
        if self._open is not None:
            self._open.writer.add_security(event)

    def _on_server_gone(self) -> None:
        """The server's token went: end the session, and forget that server's ticks (a
        new one counts from 0 again) and its type."""
        self._close(SERVER_LOST)
        self._deferred = None
        self._preroll.clear()
        self._undecoded.clear()
        self._last_seq = -1
        self._state = "idle"
        self._rig_type = None

    # the rig type -----------------------------------------------------------------------

    def _learn_rig_type(self, said: str) -> bool:
        """Take the rig type a status or description said; False if no rig type has it."""
        try:
            rig_type = rig_type_name(said)
        except UnknownRigTypeError as error:
            self._error = f"cannot record this rig: {error}"
            return False
        if rig_type == self._rig_type:
            return True
        if self._rig_type is not None:  # another server under the rig's name
            self._close(f"the rig type changed from {self._rig_type!r} to {rig_type!r}")
            self._preroll.clear()
        self._rig_type = rig_type
        undecoded = list(self._undecoded)
        self._undecoded.clear()
        for payload in undecoded:
            with contextlib.suppress(msgspec.DecodeError, msgspec.ValidationError):
                self._on_telemetry(payload)
        deferred, self._deferred = self._deferred, None
        if deferred is not None and self._open is None:
            self._start(*deferred)
        return True

    def _described_rig_type(self) -> bool:
        """Ask the rig's description for its type; False without an answer."""
        reply = self._query_json(self.keys.description)
        if reply is None:
            return False
        try:
            described = msgspec.convert(reply, RigDescription)
        except msgspec.ValidationError:
            return False
        return self._learn_rig_type(described.rig_type)

    # sessions ---------------------------------------------------------------------------

    def _start(self, start_seq: int, mode: str) -> None:
        if self._rig_type is None and not self._described_rig_type():
            self._deferred = (start_seq, mode)  # the next status says it
            return
        rig_type = self._rig_type
        if rig_type is None or self._open is not None:
            return  # learning the rig type from the description opened a session already
        params = self._params()
        design = self._query_json(self.keys.design)
        directory = self.options.directory
        try:
            directory.mkdir(parents=True, exist_ok=True)
            path = new_session_path(directory, self.options.rig)
            values = {name: info.value for name, info in params.items()}
            toe_off = design.get("toe_off_phase") if design else None
            writer = SessionWriter(
                path,
                self.options.rig,
                software_version=SERVER_VERSION,
                server_version=self._server_version,
                mode=mode,
                start_params=values,
                user_mass_kg=values.get("user_mass_kg", float("nan")),
                design=design,
                toe_off_phase=float(toe_off) if isinstance(toe_off, int | float) else None,
                device_params=self._device_params,
                rig_type=rig_type,
            )
        except OSError as error:
            self._error = f"cannot write a session in {directory}: {why_not_written(error)}"
            self._failed_this_run = True
            return
        self._error = ""
        self._open = _Open(writer, start_seq)
        self._newest = writer
        if params:
            writer.add_params(ParamSet(seq=start_seq, params=params))
        with self._controls.lock:
            notes = self._controls.notes
        if notes:
            writer.set_notes(notes)
        earlier = [s for s in self._preroll if s.seq >= start_seq]
        if earlier:
            writer.add_samples(earlier)

    def _close(self, ended: str) -> None:
        session = self._open
        if session is None:
            return
        self._open = None
        writer = session.writer
        try:
            with self._controls.lock:
                notes = self._controls.notes
            writer.close(ended, notes)
        except OSError as error:
            writer.abandon()
            self._error = f"{writer.path}: {why_not_written(error)}; kept up to its last second"

    def _fail(self, error: OSError) -> None:
        session = self._open
        if session is None:
            self._error = why_not_written(error)
            return
        self._open = None
        self._failed_this_run = True
        session.writer.abandon()
        self._error = (
            f"{session.writer.path}: {why_not_written(error)}; the session ends here and the "
            "file keeps what was written up to its last second (biartic recover)"
        )

    def _record_params(self, writer: SessionWriter, seq: int) -> None:
        params = self._params()
        if params:
            writer.add_params(ParamSet(seq=seq, params=params))

    def _apply_controls(self) -> None:
        c = self._controls
        with c.lock:
            open_now, close_now, notes_changed = c.open_now, c.close_now, c.notes_changed
            c.open_now = c.close_now = c.notes_changed = False
            notes = c.notes
        try:
            if close_now:
                self._close("recording switched off")
            if open_now and self._open is None:
                mode = "continuous" if self.options.continuous else "manual"
                self._start(self._last_seq + 1, mode)
            if notes_changed and self._open is not None:
                self._open.writer.set_notes(notes)
        except OSError as error:
            self._fail(error)

    # the bus ----------------------------------------------------------------------------

    def _params(self) -> dict[str, ParamInfo]:
        reply = self._query_json(self.keys.params)
        if reply is None:
            return {}
        try:
            return msgspec.convert(reply, dict[str, ParamInfo])
        except msgspec.ValidationError:
            return {}

    def _query_json(self, key: str) -> dict[str, object] | None:
        try:
            for reply in self._session.get(key, timeout=QUERY_TIMEOUT_S):
                if reply.ok is None:
                    return None
                value = json.loads(reply.ok.payload.to_bytes())
                return value if isinstance(value, dict) else None
        except (zenoh.ZError, ValueError):
            return None
        return None

    def _on_query(self, query: zenoh.Query) -> None:
        answer(query, self._answer_query, _error_reply, "biartic record")

    def _answer_query(self, query: zenoh.Query) -> None:
        payload = query.payload.to_bytes() if query.payload is not None else b""
        problem = self._command(payload, str(query.key_expr)) if payload else ""
        if problem:
            _error_reply(query, problem)
        else:
            query.reply(self.keys.recorder, msgspec.json.encode(self.status()))

    def _command(self, payload: bytes, key: str) -> str:
        """Apply one recorder command; the problem with it, or empty if it was taken."""
        try:
            request = decode_recorder_request(payload)
        except RequestError as error:
            return str(error)
        if key != self.keys.recorder:
            name = request.__struct_config__.tag
            return f"{name} must name one rig ({self.keys.recorder})"
        if isinstance(request, RecordRequest):
            return self._record_command(request.on)
        return self._notes_command(request.text)

    def _record_command(self, on: bool) -> str:
        c = self._controls
        self._failed_this_run = False
        with c.lock:
            c.armed = on
            if on and (self.options.continuous or self._state in _MOVING):
                c.open_now = True
            c.close_now = not on
        return ""

    def _notes_command(self, text: str) -> str:
        c = self._controls
        with c.lock:
            c.notes, c.notes_changed = text, True
        return ""

    def status(self) -> RecorderStatus:
        shown = self._newest
        armed = self._controls.armed
        recording = self._open is not None
        state = (
            "recording" if recording else "error" if self._error else "waiting" if armed else "off"
        )
        with self._controls.lock:
            notes = self._controls.notes
        return RecorderStatus(
            rig=self.options.rig,
            state=state,
            armed=armed,
            mode="continuous" if self.options.continuous else "auto",
            directory=str(self.options.directory),
            file=str(shown.path) if shown else "",
            duration_s=shown.duration_s if shown else 0.0,
            size_bytes=shown.bytes_written if shown else 0,
            samples=shown.samples if shown else 0,
            dropped=shown.missing if shown else 0,
            error=self._error,
            notes=notes,
        )

    def _publish_status(self) -> None:
        with contextlib.suppress(zenoh.ZError):
            self._status.put(msgspec.json.encode(self.status()))


def _error_reply(query: zenoh.Query, why: str) -> None:
    query.reply_err(msgspec.json.encode(ErrorReply(error=why)))
