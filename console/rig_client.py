"""The console's side of the bus: one Zenoh session, the rig's streams and requests.

Keeps the newest telemetry (and a rolling window for the plots), the newest status,
the recent events and whether the server is alive (its liveliness token), and sends
parameter sets and commands as queries named with the console's id. A heartbeat on
biartic/<rig>/heartbeat/<console-id> tells the server's deadman that an operator is
here. Zenoh reconnects by itself when the server restarts; the token says when.
Dataflow position: the console, between the bus and the page.
"""

from __future__ import annotations

import collections
import json
import threading
import time
from dataclasses import dataclass

import msgspec
import zenoh

from biartic.bus import RigKeys, zenoh_config
from biartic.messages import (
    Event,
    RecorderStatus,
    Reply,
    Status,
    TelemetrySample,
    decode_telemetry,
)
from console.plot_buffer import RollingColumns

_QUERY_TIMEOUT_S = 2.0
_HEARTBEAT_PERIOD_S = 0.25


@dataclass(frozen=True, slots=True)
class ParamsAnswer:
    ok: bool
    values: dict[str, float]
    """The server's parameter values after the request (unchanged when refused)."""
    error: str = ""


class RigClient:
    def __init__(self, rig: str, connect: tuple[str, ...], console_id: str) -> None:
        self.keys = RigKeys(rig)
        self.console_id = console_id
        self._session = zenoh.open(zenoh_config(connect=list(connect)))
        self._lock = threading.Lock()
        self.latest: TelemetrySample | None = None
        self.latest_received_s = 0.0
        """time.monotonic() when the newest telemetry arrived; 0 before the first."""
        self.status: Status | None = None
        self.recorder: RecorderStatus | None = None
        self.recorder_received_s = 0.0
        self.events: collections.deque[Event] = collections.deque(maxlen=12)
        self.server_alive = False
        self.window = RollingColumns()
        self.bad_messages = 0
        keys = self.keys
        s = self._session
        self._declared = [
            s.declare_subscriber(keys.telemetry_batch, self._on_telemetry),
            s.declare_subscriber(keys.status, self._on_status),
            s.declare_subscriber(keys.events, self._on_event),
            s.declare_subscriber(keys.recorder_status, self._on_recorder),
            s.liveliness().declare_subscriber(keys.alive, self._on_alive, history=True),
        ]
        self._heartbeat = s.declare_publisher(keys.heartbeat(console_id))
        self._stop = threading.Event()
        self._beat = threading.Thread(target=self._beat_loop, daemon=True)
        self._beat.start()

    # streams ----------------------------------------------------------------------------

    def _on_telemetry(self, sample: zenoh.Sample) -> None:
        try:
            samples = decode_telemetry(sample.payload.to_bytes())
        except (msgspec.DecodeError, msgspec.ValidationError):
            self.bad_messages += 1
            return
        if not samples:
            return
        self.window.extend(samples)
        with self._lock:
            self.latest = samples[-1]
            self.latest_received_s = time.monotonic()
            self.server_alive = True

    def _on_status(self, sample: zenoh.Sample) -> None:
        try:
            status = msgspec.json.decode(sample.payload.to_bytes(), type=Status)
        except (msgspec.DecodeError, msgspec.ValidationError):
            self.bad_messages += 1
            return
        with self._lock:
            self.status = status

    def _on_recorder(self, sample: zenoh.Sample) -> None:
        try:
            recorder = msgspec.json.decode(sample.payload.to_bytes(), type=RecorderStatus)
        except (msgspec.DecodeError, msgspec.ValidationError):
            self.bad_messages += 1
            return
        with self._lock:
            self.recorder = recorder
            self.recorder_received_s = time.monotonic()

    def recorder_age_s(self) -> float:
        with self._lock:
            return time.monotonic() - self.recorder_received_s

    def recorder_command(self, request: dict[str, object]) -> str:
        """Send one recorder command; the problem, or empty when the recorder took it."""
        answer = self._query(self.keys.recorder, json.dumps(request).encode())
        if answer is None:
            return "no recorder answered (start one with `biartic up --record`)"
        ok, body = answer
        if ok:
            return ""
        try:
            return str(json.loads(body).get("error", body))
        except (ValueError, AttributeError):
            return body.decode(errors="replace")

    def _on_event(self, sample: zenoh.Sample) -> None:
        try:
            event = msgspec.json.decode(sample.payload.to_bytes(), type=Event)
        except (msgspec.DecodeError, msgspec.ValidationError):
            self.bad_messages += 1
            return
        with self._lock:
            self.events.appendleft(event)

    def _on_alive(self, sample: zenoh.Sample) -> None:
        alive = sample.kind == zenoh.SampleKind.PUT
        with self._lock:
            self.server_alive = alive
            if not alive:
                self.status = None

    def _beat_loop(self) -> None:
        while not self._stop.wait(_HEARTBEAT_PERIOD_S):
            try:
                self._heartbeat.put(b"{}")
            except zenoh.ZError:
                return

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

    def params(self, update: dict[str, float] | None = None) -> ParamsAnswer:
        """Read (update None) or set parameters; the values are the server's afterwards."""
        answer = self._query(
            self.keys.params, None if update is None else json.dumps(update).encode()
        )
        if answer is None:
            return ParamsAnswer(False, {}, "the server did not answer")
        ok, body = answer
        decoded = json.loads(body)
        if not ok:
            current = self.params() if update is not None else ParamsAnswer(False, {})
            return ParamsAnswer(False, current.values, str(decoded.get("error", body)))
        return ParamsAnswer(True, {k: float(v["value"]) for k, v in decoded.items()})

    def command(self, name: str, **fields: object) -> Reply | None:
        payload = json.dumps({"command": name, **fields}).encode()
        answer = self._query(self.keys.command, payload)
        if answer is None:
            return None
        try:
            return msgspec.json.decode(answer[1], type=Reply)
        except (msgspec.DecodeError, msgspec.ValidationError):
            return None

    def close(self) -> None:
        self._stop.set()
        self._beat.join(1.0)
        for entity in self._declared:
            entity.undeclare()  # type: ignore[no-untyped-call]
        self._heartbeat.undeclare()  # type: ignore[no-untyped-call]
        self._session.close()  # type: ignore[no-untyped-call]
