"""The real control server at 1 kHz: its loop's wake-up lateness and its telemetry latency.

`biartic server --sim` runs as a subprocess, as in the lab, with its own loop process
(SCHED_FIFO, pinned, memory locked where the OS allows). This process is a plain bus
client on loopback: it subscribes to telemetry and status, sends `start` so that the
controllers run, and watches for `duration_s`. The loop's lateness comes from the
server's own statistics (the newest status's `loop_since_start`, a histogram of 1 us
bins since the loop's first tick); the latency and the seq gaps are what this subscriber
saw (bench/telemetry_watch.py).
"""

from __future__ import annotations

import json
import os
import re
import signal
import socket
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import zenoh

from bench.stats import Percentiles
from bench.telemetry_watch import StatusWatch, TelemetryWatch
from contract.bus import RigKeys, zenoh_config
from contract.messages import LoopTiming, Status

RIG = "bench"
DURATION_S = 300.0
START_TIMEOUT_S = 60.0
"""The server designs its controllers and spawns its loop before the first status."""
LATENCY_SKIP_S = 2.0
"""Latencies of the first seconds after `start` are left out: the controllers settle."""
STOP_TIMEOUT_S = 10.0
LATENCY_LIMIT_NS = 1_000_000


@dataclass(frozen=True, slots=True)
class ServerLoopResult:
    duration_s: float
    """How long the controllers ran after `start` while this client watched."""
    exited: str | None
    """How the server ended if it exited during the window, None if it ran to the end."""
    startup_s: float
    """From the server's launch to its first status."""
    since_start: LoopTiming
    """The last status's `loop_since_start`: every tick since the loop's first."""
    window_overruns: int
    """Overruns between the `start` command and the end of the window."""
    worst_second: LoopTiming
    """The status's `loop_last_second` with the latest wake-up, over the whole run."""
    worst_second_after_start_s: float
    """When that status arrived, from the `start` command (negative: before it)."""
    fault_after_start_s: float | None
    """When the first status saying `fault` arrived, from `start`; None if none did."""
    realtime: dict[str, str]
    state: str
    """The rig's state at the end (running, unless a fault stopped it)."""
    faults: tuple[str, ...]
    telemetry_dropped: int
    """Samples the server's publisher could not keep up with."""
    samples: int
    """Telemetry samples this subscriber received, from the first to the end."""
    payloads: int
    largest_payload: int
    seq_gaps: int
    missing_ticks: int
    out_of_order: int
    latency_every: Percentiles
    """Tick wake-up to this subscriber, every sample in the window."""
    latency_newest: Percentiles
    """The same for the newest sample of each payload only."""


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return int(probe.getsockname()[1])


def server_argv(port: int) -> list[str]:
    return [
        sys.executable, "-m", "biartic", "server", "--sim", "--rig", RIG,
        "--listen", f"tcp/127.0.0.1:{port}",
    ]  # fmt: skip


def _command(session: zenoh.Session, keys: RigKeys, name: str) -> dict[str, object]:
    payload = json.dumps({"command": name}).encode()
    for reply in session.get(keys.command, payload=payload, timeout=5.0):
        if reply.ok is None:
            raise RuntimeError(f"command {name!r} failed: {reply.err!r}")
        answer = json.loads(reply.ok.payload.to_bytes())
        if not (isinstance(answer, dict) and answer.get("ok") is True):
            raise RuntimeError(f"command {name!r} refused: {answer!r}")
        return answer
    raise RuntimeError(f"no reply to command {name!r}")


def stop_process(process: subprocess.Popen[bytes], timeout_s: float = STOP_TIMEOUT_S) -> None:
    """SIGTERM (every biartic command stops cleanly on it: the server stops its rig and
    exits within about a second), then wait, and kill if it must."""
    if process.poll() is not None:
        return
    process.send_signal(signal.SIGTERM)
    try:
        process.wait(timeout_s)
    except subprocess.TimeoutExpired:
        process.kill()
        process.wait()


def _tail(log: Path, lines: int = 20) -> str:
    return "\n".join(log.read_text(encoding="utf-8", errors="replace").splitlines()[-lines:])


@dataclass(frozen=True, slots=True)
class _Watched:
    start_ns: int
    """When `start` was sent (time.monotonic_ns)."""
    at_start: Status
    """The first status after `start`."""
    last: Status
    """The first status after the window, or the last one before the server exited."""
    measured_s: float
    exit_code: int | None
    """The server's, if it exited during the window."""


_ERROR_LINE = re.compile(r"^[A-Za-z_][\w.]*(Error|Exception)\b")


def _exit_reason(exit_code: int, log: Path) -> str:
    """The exit status and the last exception line the server printed, if any."""
    how = f"killed by signal {-exit_code}" if exit_code < 0 else f"exit status {exit_code}"
    lines = log.read_text(encoding="utf-8", errors="replace").splitlines()
    error = next((line for line in reversed(lines) if _ERROR_LINE.match(line)), None)
    return how if error is None else f"{how}, `{error.strip()}`"


def _watch(
    session: zenoh.Session,
    process: subprocess.Popen[bytes],
    telemetry: TelemetryWatch,
    statuses: StatusWatch,
    before: Status,
    duration_s: float,
) -> _Watched:
    """Start the controllers and watch for `duration_s`, or until the server exits."""
    start_ns = time.monotonic_ns()
    _command(session, RigKeys(RIG), "start")
    telemetry.open_window(start_ns + round(LATENCY_SKIP_S * 1e9))
    at_start = statuses.wait_after(statuses.received, 5.0) or before
    end_ns = start_ns + round(duration_s * 1e9)
    while (left_ns := end_ns - time.monotonic_ns()) > 0 and process.poll() is None:
        time.sleep(min(1.0, left_ns * 1e-9))
    telemetry.close_window()
    measured_s = (min(time.monotonic_ns(), end_ns) - start_ns) * 1e-9
    if process.poll() is not None:
        return _Watched(start_ns, at_start, statuses.latest(), measured_s, process.returncode)
    last = statuses.wait_after(statuses.received, 5.0)
    if last is None:
        raise RuntimeError("no status from the server after the measured window")
    return _Watched(start_ns, at_start, last, measured_s, None)


def measure(duration_s: float = DURATION_S) -> ServerLoopResult:
    port = free_port()
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1")
    telemetry, statuses = TelemetryWatch(), StatusWatch()
    with tempfile.TemporaryDirectory(prefix="bench-server-") as folder:
        log = Path(folder) / "server.log"
        with log.open("wb") as output:
            launched_s = time.monotonic()
            process = subprocess.Popen(server_argv(port), env=env, stdout=output, stderr=output)
        try:
            session = zenoh.open(zenoh_config(connect=[f"tcp/127.0.0.1:{port}"]))
            try:
                keys = RigKeys(RIG)
                status_sub = session.declare_subscriber(keys.status, statuses.on_sample)
                telemetry_sub = session.declare_subscriber(keys.telemetry, telemetry.on_sample)
                try:
                    first = statuses.wait_after(0, START_TIMEOUT_S)
                    startup_s = time.monotonic() - launched_s
                    if first is None:
                        raise RuntimeError(f"no status within {START_TIMEOUT_S:.0f} s")
                    watched = _watch(session, process, telemetry, statuses, first, duration_s)
                finally:
                    telemetry_sub.undeclare()  # type: ignore[no-untyped-call]
                    status_sub.undeclare()  # type: ignore[no-untyped-call]
            finally:
                session.close()  # type: ignore[no-untyped-call]
        except RuntimeError as error:
            stop_process(process)
            raise RuntimeError(f"{error}; the server's output ends:\n{_tail(log)}") from None
        finally:
            stop_process(process)
        exited = None
        if watched.exit_code is not None:
            exited = _exit_reason(watched.exit_code, log)
    start_ns, last = watched.start_ns, watched.last
    worst = statuses.worst_second()
    assert worst is not None  # there was a last status
    fault_ns = statuses.first_in_state("fault", start_ns)
    return ServerLoopResult(
        duration_s=watched.measured_s,
        exited=exited,
        startup_s=startup_s,
        since_start=last.loop_since_start,
        window_overruns=last.loop_since_start.overruns - watched.at_start.loop_since_start.overruns,
        worst_second=worst[1],
        worst_second_after_start_s=(worst[0] - start_ns) * 1e-9,
        fault_after_start_s=None if fault_ns is None else (fault_ns - start_ns) * 1e-9,
        realtime=dict(last.realtime),
        state=last.state,
        faults=tuple(last.faults),
        telemetry_dropped=last.telemetry_dropped,
        samples=telemetry.samples,
        payloads=telemetry.payloads,
        largest_payload=telemetry.largest_payload,
        seq_gaps=telemetry.seq.gaps,
        missing_ticks=telemetry.seq.missing,
        out_of_order=telemetry.seq.out_of_order,
        latency_every=Percentiles.of_ns(telemetry.every_ns, LATENCY_LIMIT_NS),
        latency_newest=Percentiles.of_ns(telemetry.newest_ns, LATENCY_LIMIT_NS),
    )
