"""The control server: the loop process, and its face on the bus.

`ControlServer.run()` starts the loop process (server/loop_process.py), opens one Zenoh
session with biartic's explicit configuration, and serves the bus contract of
docs/bus.md under biartic/<rig>/: telemetry (every tick, and batched:
server/telemetry_pump.py), status (twice a second), events, the params, command,
design and description queryables, the liveliness token, and the consoles' heartbeats
for the deadman. Everything here runs off the loop's critical path: the
loop only writes shared memory and answers its inbox between ticks.
SIGINT and SIGTERM stop the rig (zero current), close the session and return.
Dataflow position: the server process around the loop.
"""

from __future__ import annotations

import itertools
import multiprocessing
import os
import signal
import sys
import threading
import time
from dataclasses import dataclass, field
from multiprocessing.connection import Connection
from pathlib import Path
from types import FrameType

import msgspec
import zenoh

from contract.access import SecurityEvent
from contract.bus import DEFAULT_ENDPOINT, SERVER_VERSION, RigKeys, zenoh_config
from contract.design import ControllerDesign
from contract.messages import ErrorReply, Event, ParamsError, Reply, Status
from contract.queries import answer
from contract.requests import (
    CommandRequest,
    EstopCommand,
    ExperimentCommand,
    InjectCommand,
    MarkerCommand,
    RequestError,
    command_name,
    decode_command,
)
from contract.states import RigState
from drivers.backends import load_device_params
from server.loop_body import ReadyReport
from server.loop_process import run_loop_process
from server.loop_stats import LoopStats
from server.params import (
    ParamUpdateError,
    apply_update,
    check_params,
    decode_update,
    describe,
)
from server.rig_spec import RigSpec
from server.rig_type import applied_names
from server.rig_types import rig_type
from server.telemetry_pump import TelemetryPump
from server.telemetry_ring import (
    DEADMAN_REQUESTS,
    ESTOP_REQUESTS,
    SAMPLE_AGE_NS,
    RowLayout,
    TelemetryRing,
)

_CALIBRATED = {True: "yes", False: "no", None: "not needed"}
_REPLY_TIMEOUT_S = 2.0
_STATUS_PERIOD_S = 0.5
_ESTOP = b'{"command": "estop"}'
_CONSOLE_CURRENT_S = 2.0
"""Without a deadman, a console counts as present for this long after its heartbeat."""


@dataclass(frozen=True, slots=True)
class ServerOptions:
    spec: RigSpec = field(default_factory=RigSpec)
    listen: tuple[str, ...] = (DEFAULT_ENDPOINT,)
    connect: tuple[str, ...] = ()
    zenoh_config_file: Path | None = None
    """The lab's Zenoh configuration (contract/bus_files.py) instead of the endpoints."""


class LoopProcessError(RuntimeError):
    """The loop process did not start or stopped answering."""


class _Pending:
    """Replies of the loop process, matched to their requests by id."""

    def __init__(self) -> None:
        self._ids = itertools.count(1)
        self._lock = threading.Lock()
        self._waiting: dict[int, tuple[threading.Event, list[tuple[object, ...]]]] = {}

    def new(self) -> int:
        request_id = next(self._ids)
        with self._lock:
            self._waiting[request_id] = (threading.Event(), [])
        return request_id

    def resolve(self, request_id: int, reply: tuple[object, ...]) -> None:
        with self._lock:
            entry = self._waiting.get(request_id)
        if entry is not None:
            entry[1].append(reply)
            entry[0].set()

    def wait(self, request_id: int) -> tuple[object, ...] | None:
        with self._lock:
            done, box = self._waiting[request_id]
        done.wait(_REPLY_TIMEOUT_S)
        with self._lock:
            del self._waiting[request_id]
        return box[0] if box else None


class ControlServer:
    def __init__(self, options: ServerOptions) -> None:
        self.options = options
        self.spec = options.spec
        self.keys = RigKeys(self.spec.rig)
        self.rig_type = rig_type(self.spec.rig_type)
        """What kind of rig this is (server/rig_types.py): its loop, telemetry, parameters."""
        self.params = self.spec.params
        self.param_table = self.spec.param_table
        narrower = self.param_table.narrowing_problems(self.rig_type.table(self.spec.rig_settings))
        if narrower:
            raise ParamUpdateError(narrower)
        check_params(self.params, self.param_table)
        self.rig_type.check_spec(self.spec)  # a bad file fails before the loop process starts
        self.device_params = load_device_params(self.spec.device_params_file)
        """The lab's own device parameters the loop runs with (none: the nominal ones)."""
        self.description = self.rig_type.describe(self.spec, None)
        """What the rig is (biartic/<rig>/description): the nominal rig (with the device
        parameters' file) until the loop reports its backend's devices and segments."""
        self.drivers_status: dict[str, str] = {}
        """The rig type's own entries of `Status.drivers` (the test robot's `homed`)."""
        self.state = RigState.IDLE
        self.experiment = ""
        """The running experiment's latest event (`Status.experiment`)."""
        self.faults: list[str] = []
        self._pump: TelemetryPump | None = None
        self._alive: zenoh.LivelinessToken | None = None
        self.realtime: dict[str, str] = {}
        self.design: ControllerDesign | None = None
        """The loop's controller design, as it reported it when ready."""
        self.drivers = self.spec.drivers
        """The backend's kind, as the loop reported it when ready."""
        self.fault_drills: tuple[str, ...] | None = None
        """The backend's fault drills (`inject`); None: it has none (hardware)."""
        self.calibration: tuple[bool | None, str] = (None, "nothing to zero")
        """(calibrated, where from) as the loop last reported; None: nothing to zero."""
        self.consoles: dict[str, float] = {}
        self._deadman_armed = False
        self._stop = threading.Event()
        self._pending = _Pending()
        self._params_lock = threading.Lock()
        self._send_lock = threading.Lock()
        self._started_s = time.monotonic()
        self.stats = LoopStats(self.spec.period_s, self.spec.limits.overrun_threshold_s)
        self._ring = TelemetryRing(
            layout=RowLayout.of(self.rig_type.sample_type),
            applied_names=applied_names(self.param_table),
        )
        self._process: multiprocessing.process.BaseProcess | None = None
        self._inbox: Connection | None = None
        self._outbox: Connection | None = None
        self._notify: Connection | None = None
        self._session: zenoh.Session | None = None
        self._threads: list[threading.Thread] = []
        self._loop_died = False
        self._consoles_lock = threading.Lock()

    # lifecycle --------------------------------------------------------------------------

    def run(self) -> int:
        """Serve until SIGINT/SIGTERM or `stop()`; returns the exit status."""
        previous = {
            sig: signal.signal(sig, self._on_signal) for sig in (signal.SIGINT, signal.SIGTERM)
        }
        try:
            # the session first: a busy endpoint fails in a second, not after the loop is up
            self._session = zenoh.open(
                zenoh_config(
                    list(self.options.listen),
                    list(self.options.connect),
                    self.options.zenoh_config_file,
                )
            )
            self._start_loop()
            self._serve()
        finally:
            self._shutdown()
            for sig, handler in previous.items():
                signal.signal(sig, handler)
        return 1 if self._loop_died else 0

    def stop(self) -> None:
        self._stop.set()

    def _on_signal(self, signum: int, frame: FrameType | None) -> None:
        self._stop.set()

    def _start_loop(self) -> None:
        context = multiprocessing.get_context("spawn")
        parent_in, child_out = context.Pipe(duplex=False)
        child_in, parent_out = context.Pipe(duplex=False)
        notify_in, notify_out = context.Pipe(duplex=False)
        os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
        process = context.Process(
            target=run_loop_process,
            args=(self.spec, self._ring.name, child_in, child_out, notify_out),
            name=f"biartic-loop-{self.spec.rig}",
            daemon=True,
        )
        process.start()
        child_in.close()
        child_out.close()
        notify_out.close()
        self._process, self._inbox, self._outbox = process, parent_out, parent_in
        self._notify = notify_in
        while not parent_in.poll(0.1):
            if not process.is_alive():
                raise LoopProcessError(f"the loop process exited with {process.exitcode}")
            if self._stop.is_set():
                return
        try:
            message = parent_in.recv()
        except EOFError:
            raise LoopProcessError("the loop process ended while starting") from None
        if isinstance(message, tuple) and message[0] == "failed":
            raise LoopProcessError(f"the rig did not come up: {message[1]}")
        if not (isinstance(message, tuple) and message[0] == "ready"):
            raise LoopProcessError(f"the loop process said {message!r} instead of ready")
        self.realtime = dict(message[1])
        report = message[2]
        if not isinstance(report, ReadyReport):
            raise LoopProcessError(f"the loop process reported {report!r} when ready")
        self.design = report.design
        self.drivers = report.drivers
        calibrated, summary = report.calibration
        self.calibration = (None if calibrated is None else bool(calibrated), str(summary))
        self.fault_drills = report.faults
        self.drivers_status = dict(report.drivers_status)
        self.description = self.rig_type.describe(self.spec, report)

    def _serve(self) -> None:
        session = self._session
        if self._stop.is_set() or session is None:
            return
        keys = self.keys
        block = zenoh.CongestionControl.BLOCK
        assert self._notify is not None
        pump = TelemetryPump(
            self._ring,
            self._notify.fileno(),
            self.stats,
            # express: out now, not held back to share a batch with later puts
            session.declare_publisher(keys.telemetry, congestion_control=block, express=True),
            session.declare_publisher(keys.telemetry_batch, congestion_control=block),
        )
        self._pump = pump
        status = session.declare_publisher(keys.status)
        events = session.declare_publisher(
            keys.events, congestion_control=zenoh.CongestionControl.BLOCK
        )
        params = session.declare_queryable(keys.params, self._on_params_query)
        command = session.declare_queryable(keys.command, self._on_command_query)
        estop = session.declare_queryable(keys.estop, self._on_estop_query)
        security = session.declare_subscriber(keys.security, self._on_security)
        design = session.declare_queryable(keys.design, self._on_design_query)
        description = session.declare_queryable(keys.description, self._on_description_query)
        heartbeats = session.declare_subscriber(keys.heartbeats, self._on_heartbeat)
        alive = session.liveliness().declare_token(keys.alive)
        self._threads = [
            threading.Thread(target=pump.run, daemon=True),
            threading.Thread(target=self._pump_events, args=(events,), daemon=True),
        ]
        for thread in self._threads:
            thread.start()
        print(
            f"biartic server: rig {keys.rig!r} on {', '.join(self.options.listen) or 'no listener'}"
            f"; loop {self.realtime.get('scheduler', '?')}, cpu {self.realtime.get('cpu', '?')}",
            file=sys.stderr,
            flush=True,
        )
        next_status = time.monotonic()
        while not self._stop.wait(0.05):
            process = self._process
            if process is not None and not process.is_alive():
                print("biartic server: the loop process died; stopping", file=sys.stderr)
                self._loop_died = True
                break
            self._check_deadman()
            if time.monotonic() >= next_status:
                status.put(msgspec.json.encode(self.status()))
                next_status += _STATUS_PERIOD_S
        self._alive = alive  # withdrawn last, after the final telemetry (`_shutdown`)
        params.undeclare()  # type: ignore[no-untyped-call]
        command.undeclare()  # type: ignore[no-untyped-call]
        estop.undeclare()  # type: ignore[no-untyped-call]
        security.undeclare()  # type: ignore[no-untyped-call]
        design.undeclare()  # type: ignore[no-untyped-call]
        description.undeclare()  # type: ignore[no-untyped-call]
        heartbeats.undeclare()  # type: ignore[no-untyped-call]

    def _shutdown(self) -> None:
        process = self._process
        if process is not None:
            try:
                with self._send_lock:
                    if self._inbox is not None:
                        self._inbox.send(("exit",))
            except (BrokenPipeError, OSError):
                pass
            process.join(0.8)
            if process.is_alive():
                process.terminate()
                process.join(0.5)
        self._stop.set()
        for thread in self._threads:  # the telemetry pump ends when the loop's pipe closes
            thread.join(0.5)
        if self._alive is not None:  # no telemetry follows: clients may call the rig gone
            self._alive.undeclare()  # type: ignore[no-untyped-call]
            self._alive = None
        if self._session is not None:
            self._session.close()  # type: ignore[no-untyped-call]
        self._ring.close()

    # status -----------------------------------------------------------------------------

    def status(self) -> Status:
        age_ms = self._ring.requests(SAMPLE_AGE_NS) * 1e-6
        health = "ok" if not any("driver" in f or "stale" in f for f in self.faults) else "fault"
        now = time.monotonic()
        timeout = self.spec.limits.deadman_timeout_s
        with self._consoles_lock:
            seen_s = list(self.consoles.values())
        live = sum(1 for seen in seen_s if now - seen < (timeout or _CONSOLE_CURRENT_S))
        return Status(
            rig=self.keys.rig,
            server_version=SERVER_VERSION,
            state=self.state,
            faults=list(self.faults),
            params=describe(self.params, self._ring.read_applied() or None, self.param_table),
            seq=self._pump.seq if self._pump is not None else 0,
            uptime_s=now - self._started_s,
            loop_last_second=self.stats.last_second(),
            loop_since_start=self.stats.since_start(),
            realtime=self.realtime,
            drivers={
                "kind": "simulated" if self.drivers == "sim" else self.drivers,
                "health": health,
                "newest_sample_age_ms": f"{age_ms:.1f}",
                "calibrated": _CALIBRATED[self.calibration[0]],
                "calibration": self.calibration[1],
                "device_params": self.device_params.describe(),
                **self._ring.bus_counts(),
                **self.drivers_status,
            },
            telemetry_dropped=self._ring.dropped,
            consoles=live,
            experiment=self.experiment,
            deadman_timeout_s=timeout,
            rig_type=self.rig_type.name,
        )

    # the pumps --------------------------------------------------------------------------

    def _pump_events(self, publisher: zenoh.Publisher) -> None:
        outbox = self._outbox
        assert outbox is not None
        while not self._stop.is_set():
            try:
                if not outbox.poll(0.1):
                    continue
                message = outbox.recv()
            except (EOFError, OSError):
                return
            if not isinstance(message, tuple):
                continue
            if message[0] == "event":
                event: Event = message[1]
                self._track(event)
                try:
                    publisher.put(msgspec.json.encode(event))
                except zenoh.ZError:
                    return
            elif message[0] == "reply":
                self._pending.resolve(int(message[1]), message)
            elif message[0] == "calibration":
                calibrated = None if message[1] is None else bool(message[1])
                self.calibration = (calibrated, str(message[2]))
            elif message[0] == "drivers":  # a rig type's own status entry changed
                self.drivers_status[str(message[1])] = str(message[2])

    def _track(self, event: Event) -> None:
        self.state = event.state or self.state
        if event.kind == "fault" and event.detail not in self.faults:
            self.faults.append(event.detail)
        if event.kind == "state" and event.state == "idle":
            self.faults = []
        if event.kind == "experiment":
            self.experiment = event.detail
        if event.state is not RigState.EXPERIMENT:
            self.experiment = ""

    # queries ----------------------------------------------------------------------------

    def _ask_loop(self, message: tuple[object, ...]) -> tuple[object, ...] | None:
        request_id = self._pending.new()
        with self._send_lock:
            assert self._inbox is not None
            self._inbox.send((message[0], request_id, *message[1:]))
        return self._pending.wait(request_id)

    def _on_command_query(self, query: zenoh.Query) -> None:
        answer(query, self._answer_command, self._command_failed, "biartic server")

    def _answer_command(self, query: zenoh.Query) -> None:
        reply = self._command(_payload(query), _who(query), str(query.key_expr))
        query.reply(self.keys.command, msgspec.json.encode(reply))

    def _on_estop_query(self, query: zenoh.Query) -> None:
        """E-STOP on its own key (any payload): open to observers too on a lab network."""
        answer(query, self._answer_estop, self._estop_failed, "biartic server")

    def _answer_estop(self, query: zenoh.Query) -> None:
        reply = self._command(_ESTOP, _who(query), self.keys.command)
        query.reply(self.keys.estop, msgspec.json.encode(reply))

    def _estop_failed(self, query: zenoh.Query, why: str) -> None:
        self._ring.request(ESTOP_REQUESTS)  # whatever went wrong, the loop stops
        reply = Reply(ok=False, state=self.state, error=why)
        query.reply(self.keys.estop, msgspec.json.encode(reply))

    def _on_security(self, sample: zenoh.Sample) -> None:
        """Who was refused, at the router or at a console: into this server's log."""
        try:
            event = msgspec.json.decode(sample.payload.to_bytes(), type=SecurityEvent)
        except (msgspec.DecodeError, msgspec.ValidationError):
            return
        print(
            f"biartic server: security: {event.kind} ({event.source}): {event.detail}",
            file=sys.stderr,
            flush=True,
        )

    def _command_failed(self, query: zenoh.Query, why: str) -> None:
        reply = Reply(ok=False, state=self.state, error=why)
        query.reply(self.keys.command, msgspec.json.encode(reply))

    def _command(self, payload: bytes | None, who: str, key: str) -> Reply:
        try:
            request = decode_command(payload)
        except RequestError as error:
            return Reply(ok=False, state=self.state, error=str(error))
        refusal = self._refusal(request, key)
        if refusal:
            return Reply(ok=False, state=self.state, error=refusal)
        if isinstance(request, EstopCommand):  # first through shared memory: the next tick
            self._ring.request(ESTOP_REQUESTS)
        if isinstance(request, InjectCommand):
            return self._inject(request, who)
        if isinstance(request, ExperimentCommand):
            message = ("experiment", request.name, request.amplitude, who)
            return self._loop_reply(self._ask_loop(message))
        text = request.text if isinstance(request, MarkerCommand) else ""
        return self._loop_reply(self._ask_loop(("command", command_name(request), who, text)))

    def _loop_reply(self, answer: tuple[object, ...] | None) -> Reply:
        if answer is None:
            return Reply(ok=False, state=self.state, error="the loop did not answer within 2 s")
        _, _, ok, problem, state, seq = answer  # the state mirror follows the events only
        return Reply(ok=bool(ok), state=RigState(str(state)), error=str(problem), seq=int(str(seq)))

    def _refusal(self, request: CommandRequest, key: str) -> str:
        """Why a command is refused before it reaches the loop; empty if it is not."""
        name = command_name(request)
        commands = self.rig_type.commands
        known = (*commands, "inject") if self.fault_drills is not None else commands
        if name not in known:
            return f"unknown command {name!r} ({', '.join(known)})"
        if key != self.keys.command and name != "estop":
            return f"{name} must name one rig ({self.keys.command}); only estop may address many"
        return ""

    def _inject(self, request: InjectCommand, who: str) -> Reply:
        drills = self.fault_drills or ()
        if request.fault not in drills:
            choices = ", ".join(drills)
            return Reply(ok=False, state=self.state, error=f"fault must be one of {choices}")
        return self._loop_reply(self._ask_loop(("inject", request.fault, who)))

    def _on_design_query(self, query: zenoh.Query) -> None:
        answer(query, self._answer_design, _error_reply, "biartic server")

    def _answer_design(self, query: zenoh.Query) -> None:
        if self.design is None:  # before the loop reported it, or a rig type without one
            _error_reply(query, f"the {self.rig_type.name} rig has no controller design to show")
            return
        query.reply(self.keys.design, msgspec.json.encode(self.design))

    def _on_description_query(self, query: zenoh.Query) -> None:
        answer(query, self._answer_description, _error_reply, "biartic server")

    def _answer_description(self, query: zenoh.Query) -> None:
        query.reply(self.keys.description, msgspec.json.encode(self.description))

    def _on_params_query(self, query: zenoh.Query) -> None:
        answer(query, self._answer_params, _params_failed, "biartic server")

    def _answer_params(self, query: zenoh.Query) -> None:
        payload = _payload(query)
        if payload and str(query.key_expr) != self.keys.params:
            problem = f"a set must name one rig: {self.keys.params}, not {query.key_expr}"
            _params_failed(query, problem)
            return
        with self._params_lock:
            if payload:
                try:
                    new = apply_update(self.params, decode_update(payload), self.param_table)
                except ParamUpdateError as error:
                    refusal = ParamsError(error=str(error), fields=error.problems)
                    query.reply_err(msgspec.json.encode(refusal))
                    return
                change = self.rig_type.prepare_change(self.params, new, _who(query))
                if self._ask_loop(("params", change)) is None:
                    _params_failed(query, "the loop did not answer within 2 s")
                    return
                self.params = new
            body = describe(self.params, self._ring.read_applied() or None, self.param_table)
        query.reply(self.keys.params, msgspec.json.encode(body))

    # deadman ----------------------------------------------------------------------------

    def _on_heartbeat(self, sample: zenoh.Sample) -> None:
        console = str(sample.key_expr).rsplit("/", 1)[-1]
        with self._consoles_lock:
            self.consoles[console] = time.monotonic()
        self._deadman_armed = True

    def _check_deadman(self) -> None:
        timeout = self.spec.limits.deadman_timeout_s
        if timeout is None or not self._deadman_armed:
            return
        now = time.monotonic()
        with self._consoles_lock:
            seen_s = list(self.consoles.values())
        if all(now - seen > timeout for seen in seen_s):
            self._ring.request(DEADMAN_REQUESTS)
            self._deadman_armed = False  # re-armed by the next heartbeat


def _params_failed(query: zenoh.Query, why: str) -> None:
    query.reply_err(msgspec.json.encode(ParamsError(error=why)))


def _error_reply(query: zenoh.Query, why: str) -> None:
    query.reply_err(msgspec.json.encode(ErrorReply(error=why)))


def _payload(query: zenoh.Query) -> bytes | None:
    payload = query.payload
    return None if payload is None else payload.to_bytes()


def _who(query: zenoh.Query) -> str:
    attachment = query.attachment
    if attachment is None:
        return "unknown"
    return attachment.to_bytes().decode("utf-8", "replace")[:64] or "unknown"
