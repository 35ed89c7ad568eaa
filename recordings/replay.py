"""A session file played back onto the bus, under biartic/<rig>/ as if a rig ran.

`Replay` opens one Zenoh session (biartic's explicit configuration), refuses a rig name
whose liveliness token is held already, and then publishes what the file holds, paced
by the samples' `t_s` through the deadline clock of recordings/replay_clock.py:
`telemetry` (a message per tick, of the recording's rig type's sample),
`telemetry_batch` (`TELEMETRY_BATCH_TICKS` consecutive ticks to a message), the recorded
`events` at their tick, and a `status` twice a second (recordings/replay_recording.py
says which) that carries `Status.replay` and the file's rig type. Samples and events go
out exactly as recorded, `seq` and `t_s` included; after a seek `seq` jumps.
The `replay` queryable plays, pauses, changes the speed and seeks; the `command`
queryable only says that this rig is a replay. One thread owns the playback: the
queryables hand their requests to it and wait for its answer.
Dataflow position: the bus side of `biartic replay`, after recordings/session_reader.py.
"""

from __future__ import annotations

import math
import queue
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from types import TracebackType

import msgspec
import zenoh

from contract.bus import TELEMETRY_BATCH_TICKS, RigKeys, zenoh_config
from contract.messages import ReplayInfo, ReplayReply, Reply
from contract.queries import answer
from contract.requests import (
    PauseControl,
    PlayControl,
    PositionControl,
    ReplayControl,
    SeekControl,
    SpeedControl,
)
from contract.states import RigState
from recordings.format import TickSample
from recordings.replay_clock import ReplayClock, parse_control
from recordings.replay_recording import Recording

DEFAULT_REPLAY_RIG = "replay"
STATUS_PERIOD_S = 0.5
_WAIT_MAX_S = 0.05
"""The longest the playback sleeps at once: how soon it sees `stop()`."""
_BURST_TICKS = 1000
"""Samples published before the playback looks at its inbox again, when it is behind."""
_ANSWER_TIMEOUT_S = 2.0
_PROBE_TIMEOUT_S = 1.0


class RigTakenError(RuntimeError):
    """Another process holds the rig's liveliness token: a live server or another replay."""


@dataclass(frozen=True, slots=True)
class ReplayOptions:
    rig: str = DEFAULT_REPLAY_RIG
    speed: float = 1.0
    listen: tuple[str, ...] = ()
    connect: tuple[str, ...] = ()
    paused: bool = False
    """Start paused at the first sample (a `play` control starts it)."""
    exit_at_end: bool = False
    """Return from `run()` at the end of the file instead of pausing there."""


class _Answer:
    """A control request's reply, handed from the playback thread to the queryable's."""

    def __init__(self, payload: bytes | None, key: str) -> None:
        self.payload = payload
        self.key = key
        self._done = threading.Event()
        self._reply: ReplayReply | None = None

    def give(self, reply: ReplayReply) -> None:
        self._reply = reply
        self._done.set()

    def wait(self, timeout_s: float) -> ReplayReply | None:
        self._done.wait(timeout_s)
        return self._reply


class Replay:
    """One recording on the bus; a context manager around its Zenoh session."""

    def __init__(
        self,
        recording: Recording,
        options: ReplayOptions,
        *,
        monotonic: Callable[[], float] = time.monotonic,
        log: Callable[[str], None] | None = None,
    ) -> None:
        self.recording = recording
        self.options = options
        self.keys = RigKeys(options.rig)
        self._now = monotonic
        self._log = log or (lambda line: None)
        self._clock = ReplayClock([s.t_s for s in recording.samples], options.speed)
        self._inbox: queue.SimpleQueue[_Answer] = queue.SimpleQueue()
        self._stopping = False
        self._encode = msgspec.json.Encoder().encode
        self._batch: list[TickSample] = []
        self._next_event = 0
        self._state = RigState.IDLE
        self._session: zenoh.Session | None = None
        self._publishers: dict[str, zenoh.Publisher] = {}
        self._declared: list[zenoh.Queryable[None] | zenoh.LivelinessToken] = []

    # lifecycle --------------------------------------------------------------------------

    def __enter__(self) -> Replay:
        """Open the session, check that the rig is free, declare everything."""
        self._session = zenoh.open(
            zenoh_config(list(self.options.listen), list(self.options.connect))
        )
        try:
            self._check_rig_free(self._session)
            self._declare(self._session)
        except BaseException:
            self._close()
            raise
        return self

    def __exit__(
        self,
        kind: type[BaseException] | None,
        error: BaseException | None,
        trace: TracebackType | None,
    ) -> None:
        self._close()

    def stop(self) -> None:
        """End `run()` within `_WAIT_MAX_S`; a plain assignment, safe in a signal handler."""
        self._stopping = True

    def _check_rig_free(self, session: zenoh.Session) -> None:
        keys = self.keys
        alive = session.liveliness().get(keys.alive, timeout=_PROBE_TIMEOUT_S)
        if not any(reply.ok is not None for reply in alive):
            return
        if any(r.ok is not None for r in session.get(keys.replay, timeout=_PROBE_TIMEOUT_S)):
            raise RigTakenError(
                f"rig {keys.rig!r} is being replayed already (by another biartic replay); "
                "choose another --rig"
            )
        raise RigTakenError(
            f"rig {keys.rig!r} is live: a control server holds {keys.alive}; a replay never "
            f"takes a live rig's name, choose another --rig (default {DEFAULT_REPLAY_RIG})"
        )

    def _declare(self, session: zenoh.Session) -> None:
        keys, block = self.keys, zenoh.CongestionControl.BLOCK
        self._publishers = {
            # express: out now, as the server's every-tick stream
            "telemetry": session.declare_publisher(
                keys.telemetry, congestion_control=block, express=True
            ),
            "telemetry_batch": session.declare_publisher(
                keys.telemetry_batch, congestion_control=block
            ),
            "events": session.declare_publisher(keys.events, congestion_control=block),
            "status": session.declare_publisher(keys.status),
        }
        self._declared = [
            session.declare_queryable(keys.replay, self._on_replay_query),
            session.declare_queryable(keys.command, self._on_command_query),
            session.liveliness().declare_token(keys.alive),  # last: consoles may come now
        ]

    def _close(self) -> None:
        for declared in reversed(self._declared):
            declared.undeclare()  # type: ignore[no-untyped-call]
        self._declared = []
        if self._session is not None:
            self._session.close()  # type: ignore[no-untyped-call]
            self._session = None

    # the playback -----------------------------------------------------------------------

    def run(self) -> None:
        """Play until `stop()` (or, with `exit_at_end`, until the end of the file)."""
        clock, now = self._clock, self._now()
        if not self.options.paused:
            clock.play(now)
        self._publish_status(now)
        next_status_s = now + STATUS_PERIOD_S
        while not self._stopping:
            now = self._now()
            self._publish(clock.take_due(now, _BURST_TICKS))
            if clock.finished:
                self._pause_at_end(now)
                if self.options.exit_at_end:
                    break
            if now >= next_status_s:
                self._publish_status(now)
                next_status_s = max(next_status_s + STATUS_PERIOD_S, now)
            wake_s = clock.wake_at(now)
            timeout_s = min(math.inf if wake_s is None else wake_s, next_status_s) - now
            try:
                request = self._inbox.get(timeout=min(max(timeout_s, 0.0), _WAIT_MAX_S))
            except queue.Empty:
                continue
            request.give(self._control(request))
        self._flush_batch()
        self._publish_status(self._now())

    def _publish(self, indices: range) -> None:
        samples, put = self.recording.samples, self._publishers["telemetry"].put
        for index in indices:
            sample = samples[index]
            if self._batch and sample.seq != self._batch[-1].seq + 1:
                self._flush_batch()  # a batch holds consecutive ticks only
            put(self._encode([sample]))
            self._batch.append(sample)
            if len(self._batch) >= TELEMETRY_BATCH_TICKS:
                self._flush_batch()
            self._publish_events(sample.seq)

    def _publish_events(self, up_to_seq: int) -> None:
        events = self.recording.events
        while self._next_event < len(events) and events[self._next_event].seq <= up_to_seq:
            self._publishers["events"].put(self._encode(events[self._next_event]))
            self._next_event += 1

    def _flush_batch(self) -> None:
        if self._batch:
            self._publishers["telemetry_batch"].put(self._encode(self._batch))
            self._batch = []

    def _pause_at_end(self, now_s: float) -> None:
        self._publish_events(self.recording.events[-1].seq if self.recording.events else 0)
        self._flush_batch()
        self._clock.pause(now_s)
        self._publish_status(now_s)
        then = "exiting" if self.options.exit_at_end else "paused (play starts it again)"
        self._log(f"end of the file at t {self._clock.end_t_s:.3f} s: {then}")

    def _publish_status(self, now_s: float) -> None:
        clock = self._clock
        position_s = clock.playhead_s(now_s)
        info = ReplayInfo(
            file=self.recording.name,
            position_s=position_s,
            start_t_s=clock.start_t_s,
            end_t_s=clock.end_t_s,
            duration_s=clock.end_t_s - clock.start_t_s,
            speed=clock.speed,
            playing=clock.playing,
            markers=self.recording.markers,
        )
        status = self.recording.status_at(clock.index_at(position_s), self.keys.rig, info)
        self._state = status.state
        self._publishers["status"].put(self._encode(status))

    # the controls -----------------------------------------------------------------------

    def _control(self, request: _Answer) -> ReplayReply:
        """Carry out one control request, in the playback thread."""
        clock, now = self._clock, self._now()
        control = parse_control(request.payload, clock)
        if not isinstance(control, str | PositionControl):
            if request.key != self.keys.replay:
                name = control.__struct_config__.tag
                control = f"{name} must name one rig ({self.keys.replay})"
            else:
                self._apply(control, now)
                self._publish_status(now)
        position_s = clock.playhead_s(now)
        return ReplayReply(
            ok=not isinstance(control, str),
            error=control if isinstance(control, str) else "",
            position_s=position_s,
            seq=self.recording.samples[clock.index_at(position_s)].seq,
            playing=clock.playing,
            speed=clock.speed,
        )

    def _apply(self, control: ReplayControl, now_s: float) -> None:
        clock = self._clock
        if isinstance(control, PlayControl):
            restart = clock.next_index >= len(self.recording.samples)
            clock.play(now_s)
            if restart:
                self._next_event = 0
        elif isinstance(control, PauseControl):
            self._publish(clock.take_due(now_s))  # everything up to the playhead is out
            clock.pause(now_s)
            self._flush_batch()
        elif isinstance(control, SpeedControl):
            clock.set_speed(control.speed, now_s)
        elif isinstance(control, SeekControl):
            self._flush_batch()
            index = clock.seek(control.t_s, now_s)
            self._next_event = self.recording.first_event_from(index)

    def _on_replay_query(self, query: zenoh.Query) -> None:
        answer(query, self._answer_replay, self._replay_failed, "biartic replay")

    def _answer_replay(self, query: zenoh.Query) -> None:
        payload = query.payload
        request = _Answer(None if payload is None else payload.to_bytes(), str(query.key_expr))
        self._inbox.put(request)
        reply = request.wait(_ANSWER_TIMEOUT_S)
        if reply is None:
            self._replay_failed(query, "the replay did not answer within 2 s")
        else:
            query.reply(self.keys.replay, self._encode(reply))

    def _replay_failed(self, query: zenoh.Query, why: str) -> None:
        query.reply(self.keys.replay, self._encode({"ok": False, "error": why}))

    def _on_command_query(self, query: zenoh.Query) -> None:
        answer(query, self._answer_command, self._command_failed, "biartic replay")

    def _command_failed(self, query: zenoh.Query, why: str) -> None:
        reply = Reply(ok=False, state=self._state, error=why)
        query.reply(self.keys.command, self._encode(reply))

    def _answer_command(self, query: zenoh.Query) -> None:
        problem = (
            f"rig {self.keys.rig!r} is a replay of {self.recording.name}, not a live rig: "
            f"it takes no commands (the playback is controlled on {self.keys.replay})"
        )
        reply = Reply(ok=False, state=self._state, error=problem)
        query.reply(self.keys.command, self._encode(reply))
