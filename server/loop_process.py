"""The loop process: the rig, its controllers and safety at 1 kHz against the wall clock.

Started by the control server (server/app.py) with the spawn method, so it shares no
threads or sockets with the bus process, and it talks to nothing but its parent:
- telemetry and the loop timing go out through shared memory (server/telemetry_ring.py),
  one row per tick, and a byte on `notify_fd` wakes the publisher;
- commands, parameter sets and fault drills come in on `inbox` and are handled
  between ticks; their replies, every event and each change of the calibration go out
  on `outbox`;
- E-STOP and the deadman are counters in the shared header, read at the top of every
  tick, so no queue can delay them.
The backend is built and brought up here, in the process that owns the hardware. Each
tick's `t_s` is the time of the deadline it serves (`DeadlineClock.deadline_index`
times the period), so deadlines skipped after a stall count in it and the gait phase
keeps the wall clock's time; `seq` stays consecutive.
Dataflow position: the real-time loop itself.
"""

from __future__ import annotations

import os
import signal
import sys
import time
from multiprocessing.connection import Connection
from types import FrameType

from drivers.interfaces import BusCounts
from server.clock import deadline_ticks
from server.loop_body import LoopBody
from server.realtime import DeadlineClock, RealtimeSetup, configure_realtime
from server.rig_spec import RigSpec
from server.rig_type import applied_names
from server.rig_types import rig_type
from server.telemetry_ring import (
    DEADMAN_REQUESTS,
    ESTOP_REQUESTS,
    SAMPLE_AGE_NS,
    RowLayout,
    TelemetryRing,
)

LOOP_SWITCH_INTERVAL_S = 0.0005
"""The loop process's GIL switch interval (sys.setswitchinterval)."""


def run_loop_process(
    spec: RigSpec, ring_name: str, inbox: Connection, outbox: Connection, notify: Connection
) -> None:
    """Entry point of the loop process; returns when the parent says exit or goes away."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent decides when the loop ends
    # a SIGTERM to the whole group (a service manager) ends the loop through its `finally`
    signal.signal(signal.SIGTERM, _raise_exit)
    setup = (
        configure_realtime()
        if spec.realtime
        else RealtimeSetup(warnings=["real-time set-up disabled"])
    )
    for warning in setup.warnings:
        print(f"biartic server: warning: {warning}", file=sys.stderr, flush=True)
    # A thread of this process (the calibration file's writer) holding the GIL when the
    # loop wakes keeps it waiting up to the switch interval: 5 ms by default, a stale
    # reading by the next tick; 0.5 ms keeps that inside a period.
    sys.setswitchinterval(LOOP_SWITCH_INTERVAL_S)
    kind = rig_type(spec.rig_type)
    ring = TelemetryRing(
        name=ring_name,
        layout=RowLayout.of(kind.sample_type),
        applied_names=applied_names(spec.param_table),
    )
    notify_fd = notify.fileno()  # raw bytes on the pipe: a full pipe must never block a tick
    os.set_blocking(notify_fd, False)
    loop = _bring_up(spec, setup, outbox)
    if loop is None:
        ring.close()
        return
    period = spec.period_s
    clock = DeadlineClock(period)
    estops = ring.requests(ESTOP_REQUESTS)
    deadmen = ring.requests(DEADMAN_REQUESTS)
    ticks = deadline_ticks(clock, period)
    counts = loop.counts()  # one object, updated in place by the backend
    running = True
    try:
        while running:
            tick, lateness_s = next(ticks)
            if ring.requests(ESTOP_REQUESTS) != estops:
                estops = ring.requests(ESTOP_REQUESTS)
                loop.command("estop", "requested on the bus")
            if ring.requests(DEADMAN_REQUESTS) != deadmen:
                deadmen = ring.requests(DEADMAN_REQUESTS)
                loop.deadman()
            while inbox.poll():
                running = _handle(loop, inbox.recv(), outbox)
            sample = loop.tick(tick, lateness_s)
            _share_counts(ring, loop, counts)
            if loop.applied_changed:
                ring.write_applied(loop.applied)
                loop.applied_changed = False
            changed = loop.status_changed()
            if changed is not None:
                outbox.send(changed)
            ring.write(sample, round(lateness_s * 1e9), time.monotonic_ns() - tick.monotonic_ns)
            try:  # noqa: SIM105 (a bare try costs nothing per tick; suppress() is an object)
                os.write(notify_fd, b"\x01")
            except BlockingIOError:
                pass  # the publisher is behind; it reads every new row when it wakes
    except (EOFError, BrokenPipeError, ConnectionResetError):
        pass  # the parent is gone: stop safely
    finally:
        loop.close()
        ring.close()


def _share_counts(ring: TelemetryRing, loop: LoopBody, counts: BusCounts) -> None:
    """What the status reads of this tick: the oldest sample's age, the bus's counts."""
    ring.set_slot(SAMPLE_AGE_NS, int(loop.oldest_sample_age_s * 1e9))
    ring.share_bus_counts(counts.late_frames, counts.short_cycles, counts.bad_frames)


def _bring_up(spec: RigSpec, setup: RealtimeSetup, outbox: Connection) -> LoopBody | None:
    """The rig's loop body with its backend up, announced as ready with what it reports;
    None, after saying why, when the backend did not come up."""
    try:
        loop = rig_type(spec.rig_type).make_loop(spec, lambda event: outbox.send(("event", event)))
    except Exception as error:  # bring-up failed: say why; no drive was enabled
        outbox.send(("failed", f"{type(error).__name__}: {error}"))
        return None
    report = loop.ready()
    calibrated, summary = report.calibration
    if calibrated is False:
        print(f"biartic server: warning: not calibrated: {summary}", file=sys.stderr, flush=True)
    outbox.send(("ready", setup.as_dict(), report))
    return loop


def _raise_exit(signum: int, frame: FrameType | None) -> None:
    raise SystemExit(0)


def _handle(loop: LoopBody, message: object, outbox: Connection) -> bool:
    """One message from the parent; False when it says exit."""
    if not isinstance(message, tuple) or not message:
        return True
    kind = message[0]
    if kind == "exit":
        return False  # the loop's `finally` commands zero current
    request_id = message[1]
    if kind == "command":
        _, _, name, who, text = message
        result = loop.command(name, who, text)
        outbox.send(("reply", request_id, result.ok, result.error, str(loop.state), loop.seq))
    elif kind == "experiment":
        _, _, name, amplitude, who = message
        result = loop.experiment(str(name), None if amplitude is None else float(amplitude), who)
        outbox.send(("reply", request_id, result.ok, result.error, str(loop.state), loop.seq))
    elif kind == "params":
        change = message[2]  # the rig type's prepare_change built it
        loop.change_params(change)
        outbox.send(("reply", request_id, True, "", str(loop.state), loop.seq))
    elif kind == "inject":
        try:
            loop.inject(str(message[2]), str(message[3]))
        except ValueError as error:
            outbox.send(("reply", request_id, False, str(error), str(loop.state), loop.seq))
        else:
            outbox.send(("reply", request_id, True, "", str(loop.state), loop.seq))
    return True
