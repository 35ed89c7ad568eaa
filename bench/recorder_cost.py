"""The recorder's cost over one long session at 1 kHz: its CPU, the file's bytes, drops.

`biartic server --sim` and `biartic record` run as subprocesses, as `biartic up --record`
starts them; this process is a bus client that sends `start`, waits for the session's
length in tick time and sends `stop`. CPU is the recorder process's utime + stime
(/proc/<pid>/stat, all its threads) over the session, per second of it. The file is then
read back: its size per minute of session, its samples against the ticks between the
first and last, and the recorder's own count of ticks missing.
Dataflow position: outside the rig; `recorder_lines` renders it.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import zenoh

from bench.server_loop import free_port, stop_process
from contract.bus import RigKeys, zenoh_config
from recordings.session_reader import read_session

RIG = "benchrec"
DURATION_S = 600.0
QUICK_DURATION_S = 30.0
START_TIMEOUT_S = 90.0
_CLOCK_TICKS_S = os.sysconf("SC_CLK_TCK")


@dataclass(frozen=True, slots=True)
class RecorderCost:
    session_s: float
    """Tick time from the session's first sample to its last."""
    cpu_percent: float
    """Of one core, over the session's wall time."""
    file_bytes: int
    bytes_per_minute: float
    samples: int
    expected_samples: int
    """last seq - first seq + 1."""
    missing_ticks: int
    """The recorder's count, from its `biartic.result`."""
    complete: bool


def _cpu_s(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / _CLOCK_TICKS_S


def _command(session: zenoh.Session, keys: RigKeys, name: str) -> dict[str, object]:
    for reply in session.get(keys.command, payload=json.dumps({"command": name}).encode()):
        if reply.ok is not None:
            answer: dict[str, object] = json.loads(reply.ok.payload.to_bytes())
            return answer
    raise RuntimeError(f"no reply to {name}")


def _answers(session: zenoh.Session, keys: RigKeys) -> bool:
    """The server is up and idle (it answers after its controllers are designed)."""
    try:
        return _command(session, keys, "marker")["state"] == "idle"
    except RuntimeError:
        return False


def _wait(predicate: Callable[[], bool], timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            raise RuntimeError(f"{what} not within {timeout_s:g} s")
        time.sleep(0.1)


def _run(out: Path, endpoint: str, duration_s: float) -> tuple[float, float]:
    """(recorder CPU s, wall s) over one session of `duration_s` in tick time."""
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1")
    python = [sys.executable, "-m", "biartic"]
    server = subprocess.Popen(
        [*python, "server", "--sim", "--rig", RIG, "--listen", endpoint],
        env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )  # fmt: skip
    recorder = subprocess.Popen(
        [*python, "record", "--rig", RIG, "--out", str(out), "--connect", endpoint],
        env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )  # fmt: skip
    keys = RigKeys(RIG)
    session = zenoh.open(zenoh_config(connect=[endpoint]))
    statuses: list[dict[str, object]] = []
    watch = session.declare_subscriber(
        keys.recorder_status, lambda s: statuses.append(json.loads(s.payload.to_bytes()))
    )
    try:
        _wait(lambda: bool(statuses), START_TIMEOUT_S, "the recorder's first status")
        _wait(lambda: _answers(session, keys), START_TIMEOUT_S, "the server's first reply")
        before_cpu, before_wall = _cpu_s(recorder.pid), time.monotonic()
        start_seq = int(str(_command(session, keys, "start")["seq"]))
        end_seq = start_seq + round(duration_s * 1000)
        _wait(
            lambda: int(str(_command(session, keys, "marker")["seq"])) >= end_seq,
            duration_s * 3 + 60.0, "the session's length",
        )  # fmt: skip
        _command(session, keys, "stop")
        _wait(lambda: statuses[-1].get("state") == "waiting", 30.0, "the file closed")
        cpu_s, wall_s = _cpu_s(recorder.pid) - before_cpu, time.monotonic() - before_wall
    finally:
        watch.undeclare()  # type: ignore[no-untyped-call]
        session.close()  # type: ignore[no-untyped-call]
        stop_process(recorder)
        stop_process(server)
    return cpu_s, wall_s


def measure(quick: bool = False, say: Callable[[str], None] = print) -> RecorderCost:
    duration_s = QUICK_DURATION_S if quick else DURATION_S
    say(f"recorder, one session of {duration_s:g} s")
    with tempfile.TemporaryDirectory(prefix="bench-recorder-") as folder:
        out = Path(folder)
        cpu_s, wall_s = _run(out, f"tcp/127.0.0.1:{free_port()}", duration_s)
        (path,) = out.glob("*.mcap")
        recorded = read_session(path)
        size = path.stat().st_size
    samples = recorded.samples
    session_s = samples[-1].t_s - samples[0].t_s if samples else 0.0
    result = recorded.metadata.get("biartic.result", {})
    return RecorderCost(
        session_s=session_s,
        cpu_percent=100.0 * cpu_s / wall_s,
        file_bytes=size,
        bytes_per_minute=size / (session_s / 60.0) if session_s else 0.0,
        samples=len(samples),
        expected_samples=samples[-1].seq - samples[0].seq + 1 if samples else 0,
        missing_ticks=int(result.get("missing_ticks", "-1")),
        complete=recorded.complete,
    )


def recorder_lines(cost: RecorderCost) -> list[str]:
    """Section 5 of BENCHMARKS.md."""
    lost = cost.expected_samples - cost.samples
    return [
        "## 5. Recorder",
        "",
        f"`biartic server --sim` and `biartic record` as subprocesses (bench/recorder_cost.py); "
        f"one session from `start` to `stop` of {cost.session_s:.1f} s in tick time, "
        "the rig walking at 1 kHz.",
        "",
        "| recorder CPU, % of one core | file, MB | MB per minute | samples | ticks missing "
        "| file complete |",
        "| ---: | ---: | ---: | ---: | ---: | --- |",
        f"| {cost.cpu_percent:.1f} | {cost.file_bytes / 1e6:.1f} | "
        f"{cost.bytes_per_minute / 1e6:.2f} | {cost.samples:,} | {cost.missing_ticks} "
        f"| {'yes' if cost.complete else 'no'} |",
        "",
        f"Samples in the file against the ticks from its first to its last: {lost} short. "
        "Target: zero ticks missing in a 10-minute session at 1 kHz: "
        + (
            "**met**."
            if lost == 0 and cost.missing_ticks == 0 and cost.session_s >= 600.0
            else "**not tested** (a quick run)."
            if lost == 0 and cost.missing_ticks == 0
            else "**not met**."
        ),
    ]
