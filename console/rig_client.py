"""The console's side of the bus: one Zenoh session, the rig's streams and requests.

Keeps the newest telemetry (and a rolling window for the plots), the newest status,
the recent events and whether the server is alive (its liveliness token), and sends
parameter sets, commands and replay controls as queries named with the console's id. A
heartbeat on biartic/<rig>/heartbeat/<console-id> tells the server's deadman that an
operator is here; a client from a lab file whose role is "observer" (its Zenoh metadata,
contract/bus_files.py `role_of_file`) sends none: no operator is there, and the router
would drop each one and report it as a refusal. `estop()` asks the server's own
biartic/<rig>/estop, which the lab's access control opens to observers too. Zenoh
reconnects by itself when the server restarts; the token says when. `switch(rig)`
re-targets the same session at another rig: the old declarations go, everything known
about the old rig is forgotten, the new rig's are declared. Each declaration's callbacks
carry the generation they were declared in, so a sample of the old rig that was already
under way when the switch came is dropped.
Each time the rig's liveliness token appears (a server starts, or the console turns to
a rig), the client asks biartic/<rig>/description once, off Zenoh's callback threads;
`description` is the answer, or None for a rig that gives none (a replay, an older
server), which a console draws as the contract's nominal rig.
When `seq` goes backwards or jumps forward by more than the plot window (a replay's
seek, a server's restart), the rolling window is cleared and the events after the new
position are dropped, so the plots and the events show only the new position's.
`publish_security` puts the console's own security events (wrong PINs, unlocks: console/
unlock.py) on biartic/<rig>/security, for the server's log and the recorder.
Every sample and event also goes to `capture` (console/experiment_capture.py), which
keeps an identification experiment's, from its begin to its end, for the fit.
The telemetry's shape is the rig type's (contract/rig_types.py): the client decodes it
with the sample type of the type its status or description names, the bypass rig's until
one does. When the type changes (another rig, or a server of another type on the same
name) the newest sample, the rolling window (then with the new type's fields) and the
capture start over; a sample of a type the contract does not know counts as a bad message.
Dataflow position: the console, between the bus and the page.
"""

from __future__ import annotations

import collections
import json
import threading
import time
from dataclasses import dataclass
from functools import partial
from pathlib import Path

import msgspec
import zenoh

from console.experiment_capture import ExperimentCapture
from console.plot_buffer import RollingColumns
from contract.access import SecurityEvent
from contract.bus import RigKeys, zenoh_config
from contract.bus_files import role_of_file
from contract.description import RIG_TYPE as BYPASS
from contract.description import RigDescription
from contract.messages import (
    Event,
    RecorderStatus,
    Reply,
    Status,
    TelemetrySample,
    decode_telemetry,
)
from contract.requests import CommandRequest, RecorderRequest, ReplayControl
from contract.rig_types import (
    DEFAULT_RIG_TYPE,
    UnknownRigTypeError,
    decode_samples,
    rig_type_name,
    sample_fields,
)
from contract.testrobot import RIG_TYPE as TESTROBOT
from contract.testrobot import RobotSample

_QUERY_TIMEOUT_S = 2.0
_HEARTBEAT_PERIOD_S = 0.25

Sample = TelemetrySample | RobotSample
"""A telemetry sample of any rig type the console draws."""


@dataclass(frozen=True, slots=True)
class ParamsAnswer:
    ok: bool
    values: dict[str, float]
    """The server's parameter values after the request (unchanged when refused)."""
    error: str = ""


def is_discontinuity(last_seq: int, last_t_s: float, first: Sample, window_s: float) -> bool:
    """Whether `first` does not continue the stream that ended at (last_seq, last_t_s).

    A seek of a replay or a restarted server: `seq` goes backwards (or repeats), or the
    time jumps forward by more than the plot window.
    """
    return first.seq <= last_seq or first.t_s - last_t_s > window_s


def events_up_to(events: list[Event], seq: int) -> list[Event]:
    """The events (newest first) that are not after tick `seq`, each once.

    After a seek the replay publishes the events from the new position again, some of
    them ahead of the first samples; the ones from after the position go, repeats too.
    """
    seen: set[tuple[int, str, str, float]] = set()
    kept = []
    for event in events:
        key = (event.seq, event.kind, event.detail, event.t_s)
        if event.seq <= seq and key not in seen:
            seen.add(key)
            kept.append(event)
    return kept


class RigClient:
    def __init__(
        self,
        rig: str,
        connect: tuple[str, ...],
        console_id: str,
        window_s: float = 5.0,
        zenoh_config_file: Path | None = None,
    ) -> None:
        self.keys = RigKeys(rig)
        self.console_id = console_id
        self.window_s = window_s
        self.observer = (
            zenoh_config_file is not None and role_of_file(zenoh_config_file) == "observer"
        )
        """The lab file holds an observer's certificate: watch and E-STOP, nothing else
        (no heartbeat: the deadman counts operators only)."""
        config = (
            zenoh_config(config_file=zenoh_config_file)
            if zenoh_config_file is not None
            else zenoh_config(connect=list(connect))
        )
        self._through_router = json.loads(config.get_json("mode")) == "client"
        """A client of a lab's router: no router link is this console's network gone."""
        self._session = zenoh.open(config)
        self._lock = threading.Lock()
        self._switch_lock = threading.Lock()
        self.window = RollingColumns()
        self.capture = ExperimentCapture()
        """The running experiment's every sample and event (the window keeps 5 s)."""
        self.bad_messages = 0
        self.latest: Sample | None = None
        self.latest_received_s = 0.0
        """time.monotonic() when the newest telemetry arrived; 0 before the first."""
        self.status: Status | None = None
        self.recorder: RecorderStatus | None = None
        self.recorder_received_s = 0.0
        self.events: collections.deque[Event] = collections.deque(maxlen=12)
        self.server_alive = False
        self.description: RigDescription | None = None
        """What the rig says it is; None until it answered (or when it has no answer)."""
        self.rig_type = DEFAULT_RIG_TYPE
        """The rig's type as its status or description names it (today's name); the
        bypass rig until one does."""
        self._describe = threading.Event()
        """Set when a rig's token appeared: its description is to be asked for."""
        self._generation = 0
        self._declared: list[zenoh.Subscriber[None]] = []
        self._heartbeat: zenoh.Publisher | None = None
        self._declare(self.keys, self._generation)
        self._stop = threading.Event()
        self._beat: threading.Thread | None = None
        if not self.observer:
            self._beat = threading.Thread(target=self._beat_loop, daemon=True)
            self._beat.start()
        self._describer = threading.Thread(target=self._describe_loop, daemon=True)
        self._describer.start()

    @property
    def rig(self) -> str:
        """The rig this client follows now."""
        return self.keys.rig

    @property
    def session(self) -> zenoh.Session:
        """The console's one Zenoh session, for other listeners (the list of live rigs)."""
        return self._session

    def _forget(self) -> None:
        """Everything known about the rig; with self._lock held."""
        self.latest = None
        self.latest_received_s = 0.0
        self.status = None
        self.recorder = None
        self.recorder_received_s = 0.0
        self.events.clear()
        self.server_alive = False
        self.description = None
        self.rig_type = DEFAULT_RIG_TYPE
        self.window.set_fields(sample_fields(DEFAULT_RIG_TYPE))
        self.window.clear()
        self.capture.clear()

    def _follow_type(self, rig_type: str) -> None:
        """Decode the telemetry as `rig_type`'s from now on; with self._lock held."""
        try:
            name = rig_type_name(rig_type)
        except UnknownRigTypeError:
            name = rig_type
        if name == self.rig_type:
            return
        self.rig_type = name
        self.latest = None
        self.latest_received_s = 0.0
        if name in (BYPASS, TESTROBOT):
            self.window.set_fields(sample_fields(name))
        self.window.clear()
        self.capture.clear()

    def _declare(self, keys: RigKeys, generation: int) -> None:
        s, g = self._session, generation
        self._declared = [
            s.declare_subscriber(keys.telemetry_batch, partial(self._on_telemetry, g)),
            s.declare_subscriber(keys.status, partial(self._on_status, g)),
            s.declare_subscriber(keys.events, partial(self._on_event, g)),
            s.declare_subscriber(keys.recorder_status, partial(self._on_recorder, g)),
            s.liveliness().declare_subscriber(keys.alive, partial(self._on_alive, g), history=True),
        ]
        if self.observer:
            return
        publisher = s.declare_publisher(keys.heartbeat(self.console_id))
        with self._lock:
            self._heartbeat = publisher

    def _undeclare(self) -> None:
        for entity in self._declared:
            entity.undeclare()  # type: ignore[no-untyped-call]
        self._declared = []
        with self._lock:
            heartbeat, self._heartbeat = self._heartbeat, None
        if heartbeat is not None:
            heartbeat.undeclare()  # type: ignore[no-untyped-call]

    def switch(self, rig: str) -> None:
        """Follow `rig` from now on, on the same session; nothing of the old rig stays."""
        keys = RigKeys(rig)
        with self._switch_lock:
            self._undeclare()
            with self._lock:
                self._generation += 1
                generation = self._generation
                self.keys = keys
                self._forget()
            self._declare(keys, generation)

    # streams ----------------------------------------------------------------------------

    # Each handler gets the generation it was declared in and does nothing once a switch
    # has moved on: the check is made under the lock that the switch takes.

    def _on_telemetry(self, generation: int, sample: zenoh.Sample) -> None:
        with self._lock:
            rig_type = self.rig_type
        try:
            samples = _decoded(sample.payload.to_bytes(), rig_type)
        except (msgspec.DecodeError, msgspec.ValidationError, UnknownRigTypeError):
            self.bad_messages += 1
            return
        if not samples:
            return
        first = samples[0]
        with self._lock:
            if generation != self._generation or rig_type != self.rig_type:
                return  # another rig's, or the type changed while it was decoded
            last = self.latest
            if last is not None and is_discontinuity(last.seq, last.t_s, first, self.window_s):
                self.window.clear()
                kept = events_up_to(list(self.events), samples[-1].seq)
                self.events.clear()
                self.events.extend(kept)
            self.window.extend(samples)
            bypass = [s for s in samples if isinstance(s, TelemetrySample)]
            if bypass:  # experiments are the bypass rig's
                self.capture.add_samples(bypass)
            self.latest = samples[-1]
            self.latest_received_s = time.monotonic()

    def _on_status(self, generation: int, sample: zenoh.Sample) -> None:
        try:
            status = msgspec.json.decode(sample.payload.to_bytes(), type=Status)
        except (msgspec.DecodeError, msgspec.ValidationError):
            self.bad_messages += 1
            return
        with self._lock:
            if generation == self._generation:
                self.status = status
                self._follow_type(status.rig_type)

    def _on_recorder(self, generation: int, sample: zenoh.Sample) -> None:
        try:
            recorder = msgspec.json.decode(sample.payload.to_bytes(), type=RecorderStatus)
        except (msgspec.DecodeError, msgspec.ValidationError):
            self.bad_messages += 1
            return
        with self._lock:
            if generation != self._generation:
                return
            self.recorder = recorder
            self.recorder_received_s = time.monotonic()

    def recorder_age_s(self) -> float:
        with self._lock:
            return time.monotonic() - self.recorder_received_s

    def recorder_command(self, request: dict[str, object]) -> str:
        """Send one recorder command; the problem, or empty when the recorder took it."""
        payload = _encoded(request, RecorderRequest)
        if isinstance(payload, str):
            return payload
        answer = self._query(self.keys.recorder, payload)
        if answer is None:
            return "no recorder answered (start one with `biartic up --record`)"
        ok, body = answer
        if ok:
            return ""
        try:
            return str(json.loads(body).get("error", body))
        except (ValueError, AttributeError):
            return body.decode(errors="replace")

    def _on_event(self, generation: int, sample: zenoh.Sample) -> None:
        try:
            event = msgspec.json.decode(sample.payload.to_bytes(), type=Event)
        except (msgspec.DecodeError, msgspec.ValidationError):
            self.bad_messages += 1
            return
        with self._lock:
            if generation == self._generation:
                self.events.appendleft(event)
                self.capture.add_event(event)

    def _on_alive(self, generation: int, sample: zenoh.Sample) -> None:
        alive = sample.kind == zenoh.SampleKind.PUT
        with self._lock:
            if generation != self._generation:
                return
            self.server_alive = alive
            if not alive:
                self.status = None
        if alive:  # a get from Zenoh's own callback thread could wait on itself
            self._describe.set()

    def _beat_loop(self) -> None:
        while not self._stop.wait(_HEARTBEAT_PERIOD_S):
            with self._lock:  # a switch swaps the publisher under the same lock
                if self._heartbeat is None:
                    continue
                try:
                    self._heartbeat.put(b"{}")
                except zenoh.ZError:
                    return

    def _describe_loop(self) -> None:
        """Ask each rig that came up what it is, once; a rig that does not say keeps None."""
        while True:
            self._describe.wait()
            if self._stop.is_set():
                return
            self._describe.clear()
            with self._lock:
                generation, key = self._generation, self.keys.description
            try:
                answer = self._query(key, None)
            except zenoh.ZError:
                return  # the session is closing
            description = None
            if answer is not None and answer[0]:
                try:
                    description = msgspec.json.decode(answer[1], type=RigDescription)
                except (msgspec.DecodeError, msgspec.ValidationError):
                    self.bad_messages += 1
            with self._lock:
                if generation == self._generation:
                    self.description = description
                    if description is not None:
                        self._follow_type(description.kind)

    def telemetry_age_s(self) -> float:
        """Seconds since the newest telemetry arrived (infinite before the first)."""
        with self._lock:
            received = self.latest_received_s
        return float("inf") if received == 0.0 else time.monotonic() - received

    # requests ---------------------------------------------------------------------------

    def _query(self, key: str, payload: bytes | None) -> tuple[bool, bytes] | None:
        replies = self._session.get(
            key,
            payload=payload,
            attachment=self.console_id.encode(),
            timeout=_QUERY_TIMEOUT_S,
        )
        for reply in replies:
            if reply.ok is not None:
                return True, reply.ok.payload.to_bytes()
            if reply.err is not None:
                return False, reply.err.payload.to_bytes()
        return None

    def publish_security(self, event: SecurityEvent) -> None:
        """One security event on the followed rig's biartic/<rig>/security; a closing
        session loses it (the console is going, and its browsers with it)."""
        with self._lock:
            key = self.keys.security
        try:
            self._session.put(key, msgspec.json.encode(event))
        except zenoh.ZError:
            return

    def params(self, update: dict[str, float] | None = None) -> ParamsAnswer:
        """Read (update None) or set parameters; the values are the server's afterwards."""
        answer = self._query(
            self.keys.params, None if update is None else msgspec.json.encode(update)
        )
        if answer is None:
            return ParamsAnswer(False, {}, self.no_answer())
        ok, body = answer
        decoded = json.loads(body)
        if not ok:
            current = self.params() if update is not None else ParamsAnswer(False, {})
            return ParamsAnswer(False, current.values, str(decoded.get("error", body)))
        return ParamsAnswer(True, {k: float(v["value"]) for k, v in decoded.items()})

    def linked(self) -> bool:
        """False while a router's client has no link to its router (its network is gone
        and Zenoh reconnects). A peer of the server on one machine cannot tell its link
        from the server, so it always says True and the server's token speaks."""
        if not self._through_router:
            return True
        try:
            return any(True for _ in self._session.info.routers_zid())
        except zenoh.ZError:  # the session is closing
            return False

    def no_answer(self) -> str:
        """Why a request got no reply: the server is gone, or (when it is alive) the
        lab's access control dropped the request: this client may not send it."""
        with self._lock:
            alive = self.server_alive
        if alive:
            return (
                f"refused: {self.keys.rig}'s server is up but the request never reached it; "
                "on a lab network this client's certificate may not command the rig "
                "(an observer's), ask for the operator's configuration"
            )
        return "the server did not answer"

    def replay_control(self, request: dict[str, object]) -> str:
        """Send one control to the rig's replay; the problem, or empty when it was done."""
        payload = _encoded(request, ReplayControl)
        if isinstance(payload, str):
            return payload
        answer = self._query(self.keys.replay, payload)
        if answer is None:
            return "the replay did not answer"
        try:
            reply = json.loads(answer[1])
        except ValueError:
            return answer[1].decode(errors="replace")
        if not isinstance(reply, dict):
            return "the replay's reply is not a JSON object"
        return "" if reply.get("ok") is True else str(reply.get("error", reply))

    def command(self, name: str, /, **fields: object) -> Reply | None:
        """Send one command (ValueError for one the contract does not declare); `name`
        is positional only, so a field may be called `name` too (an experiment's)."""
        payload = _encoded({"command": name, **fields}, CommandRequest)
        if isinstance(payload, str):
            raise ValueError(payload)
        answer = self._query(self.keys.command, payload)
        if answer is None:
            return None
        try:
            return msgspec.json.decode(answer[1], type=Reply)
        except (msgspec.DecodeError, msgspec.ValidationError):
            return None

    def estop(self) -> Reply | None:
        """E-STOP on the server's own biartic/<rig>/estop (the payload does not matter),
        open to every authenticated client: an observer's certificate may send it, where
        `command("estop")` would be refused. None when no reply came (or not a `Reply`):
        the server is gone, restarting, or the rig is a replay, which answers no estop."""
        with self._lock:
            key = self.keys.estop
        answer = self._query(key, None)
        if answer is None:
            return None
        try:
            return msgspec.json.decode(answer[1], type=Reply)
        except (msgspec.DecodeError, msgspec.ValidationError):
            return None

    def close(self) -> None:
        self._stop.set()
        self._describe.set()
        if self._beat is not None:
            self._beat.join(1.0)
        self._describer.join(1.0)
        with self._switch_lock:
            self._undeclare()
        self._session.close()  # type: ignore[no-untyped-call]


def _decoded(payload: bytes, rig_type: str) -> list[TelemetrySample] | list[RobotSample]:
    """One telemetry message as the rig type's samples."""
    if rig_type == BYPASS:
        return decode_telemetry(payload)
    if rig_type == TESTROBOT:
        robot: list[RobotSample] = decode_samples(payload, TESTROBOT)
        return robot
    raise UnknownRigTypeError(rig_type)


def _encoded(request: dict[str, object], declared: object) -> bytes | str:
    """A request as its declaration (contract.requests) encodes it, or why it is not one:
    a request the server would refuse is not sent."""
    try:
        return msgspec.json.encode(msgspec.convert(request, declared))
    except msgspec.ValidationError as error:
        return f"not a request: {error}"
