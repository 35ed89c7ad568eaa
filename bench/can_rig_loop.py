"""The control server's loop on the emulated CAN rig beside the simulated rig.

`biartic server --config RIG.toml` (a copy of examples/rig-emulated.toml with channels
and a rig name of its own, bench/emulated_rig.py) against `biartic emulate`, then
`biartic server --sim`, each a subprocess on its own loopback port with the loop's
default real-time set-up, each watched for the same time: `PHASE_S` idle (zero
current; on the CAN rig every tick still sends SYNC, drains and writes both RPDOs),
then `start` and `PHASE_S` running, the controllers commanding the walk. Then the
machine's floor (bench/machine_floor.py) for as long. The loop's numbers are the
server's own statistics, the status's `loop_since_start` (every tick since the loop's
first) at the end of the idle phase and at the end. At the first status the rig is
reset if in fault and `calibrate`d (as an operator would, the emulated wearer being
told to hold the pose); before `start` it is reset again if in fault and calibrated
again if not calibrated, up to START_TRIES times. Every fault the events report is
kept. Dataflow position: outside the server, a bus client.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path

import msgspec
import zenoh

from bench import machine_floor
from bench.background import Background, BackgroundWatch
from bench.emulated_rig import EmulatedRig
from bench.machine_floor import FloorResult
from bench.server_loop import free_port
from bench.telemetry_watch import StatusWatch
from contract.bus import RigKeys, zenoh_config
from contract.messages import Event, LoopTiming, Status

PHASE_S = 30.0
QUICK_PHASE_S = 5.0
START_TIMEOUT_S = 60.0
STOP_TIMEOUT_S = 10.0
SIM_RIG = "bench-sim"
START_TRIES = 5
CALIBRATION_TIMEOUT_S = 10.0
CALIBRATION_ENDS = ("calibration done", "calibration failed", "nothing to zero")
"""How the server's calibration events end (server/calibration.py)."""


@dataclass(frozen=True, slots=True)
class ServerWatch:
    """What a bus client saw of one server run."""

    startup_s: float
    """Launch of the server to its first status."""
    idle: LoopTiming
    """`loop_since_start` at the end of the idle phase."""
    whole: LoopTiming
    """`loop_since_start` at the end, after the running phase."""
    worst_second: LoopTiming
    """The statuses' `loop_last_second` with the latest wake-up."""
    realtime: dict[str, str]
    calibrate: str
    """What the server answered to `calibrate`."""
    started: str
    """What it answered to `start`."""
    state: str
    """At the end."""
    faults: tuple[str, ...]
    """The details of every fault event, in order."""
    sample_age_ms: tuple[float, ...]
    """The statuses' `drivers.newest_sample_age_ms`, one per status."""
    telemetry_dropped: int
    bus_counts: tuple[int, int, int] = (0, 0, 0)
    """The last status's `drivers` late_frames, short_cycles, bad_frames."""


@dataclass(frozen=True, slots=True)
class RigRun:
    rig: str
    """`can` or `sim`."""
    server: ServerWatch
    background: Background
    emulator_summary: str = ""
    """`biartic emulate`'s last line (CAN only)."""


@dataclass(frozen=True, slots=True)
class CanRigLoopResult:
    phase_s: float
    can: RigRun
    sim: RigRun
    floor: FloorResult
    floor_background: Background
    load_before: tuple[float, float, float]
    load_after: tuple[float, float, float]


class _Events:
    """Every fault's detail, and the end of each calibration, as the events report them."""

    def __init__(self) -> None:
        self.faults: list[str] = []
        self.calibrations: list[str] = []
        self._changed = threading.Condition()
        self._decode = msgspec.json.Decoder(Event).decode

    def on_sample(self, sample: zenoh.Sample) -> None:
        event = self._decode(sample.payload.to_bytes())
        with self._changed:
            if event.kind == "fault":
                self.faults.append(event.detail)
            elif event.kind == "calibration" and event.detail.startswith(CALIBRATION_ENDS):
                self.calibrations.append(event.detail)
            self._changed.notify_all()

    def calibration_after(self, seen: int, timeout_s: float) -> str | None:
        """The end of the first calibration after `seen` of them had ended."""
        with self._changed:
            self._changed.wait_for(lambda: len(self.calibrations) > seen, timeout_s)
            return self.calibrations[seen] if len(self.calibrations) > seen else None


def _command(session: zenoh.Session, keys: RigKeys, name: str) -> tuple[bool, str]:
    """(accepted, the reply's error or state), never raising on a refusal."""
    return _commands(session, keys, (name,))[-1]


def _commands(
    session: zenoh.Session, keys: RigKeys, names: tuple[str, ...]
) -> list[tuple[bool, str]]:
    """Each command's (accepted, answer), all sent before any reply is read, so that
    the loop takes them in one tick or in consecutive ones: a rig whose emulator lags
    may latch a fault again between a `reset` and the command after it."""
    pending = [
        session.get(keys.command, payload=json.dumps({"command": n}).encode(), timeout=5.0)
        for n in names
    ]
    return [_reply(replies) for replies in pending]


def _reply(replies: Iterable[zenoh.Reply]) -> tuple[bool, str]:
    for reply in replies:
        if reply.ok is None:
            return False, f"no reply: {reply.err!r}"
        answer = json.loads(reply.ok.payload.to_bytes())
        if not isinstance(answer, dict):
            return False, repr(answer)
        if answer.get("ok") is True:
            return True, f"ok, {answer.get('state', '?')}"
        return False, str(answer.get("error", answer))
    return False, "no reply"


def _calibrate(
    session: zenoh.Session, keys: RigKeys, events: _Events, reset: bool
) -> tuple[bool, str]:
    """`calibrate` (with a `reset` before it if `reset`), then its end as the events
    report it: (calibrated, what was said)."""
    seen = len(events.calibrations)
    names = ("reset", "calibrate") if reset else ("calibrate",)
    accepted, answer = _commands(session, keys, names)[-1]
    if not accepted:
        return False, answer
    end = events.calibration_after(seen, CALIBRATION_TIMEOUT_S)
    if end is None:
        return False, f"{answer}; no end within {CALIBRATION_TIMEOUT_S:g} s"
    return not end.startswith("calibration failed"), end


def _start(session: zenoh.Session, keys: RigKeys, events: _Events, statuses: StatusWatch) -> str:
    """`start`, after a `reset` if the rig is in fault and a `calibrate` if it is not
    calibrated; a rig that faults again meanwhile is tried again, START_TRIES times."""
    answer = ""
    for attempt in range(1, START_TRIES + 1):
        status = statuses.latest()
        fault = status.state == "fault"
        if status.drivers.get("calibrated") == "no":
            calibrated, said = _calibrate(session, keys, events, reset=fault)
            if not calibrated:
                answer = f"not calibrated: {said}"
                statuses.wait_after(statuses.received, 2.0)
                continue
            fault = statuses.latest().state == "fault"
        accepted, answer = _commands(session, keys, ("reset", "start") if fault else ("start",))[-1]
        if accepted:
            return answer if attempt == 1 else f"{answer} (try {attempt})"
        statuses.wait_after(statuses.received, 2.0)  # the state that refused it
    return f"{answer} (after {START_TRIES} tries)"


def _stop(process: subprocess.Popen[bytes]) -> None:
    if process.poll() is not None:
        return
    process.send_signal(signal.SIGTERM)
    try:
        process.wait(STOP_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        process.kill()
        process.wait()


def _age_ms(status: Status) -> float | None:
    try:
        return float(status.drivers.get("newest_sample_age_ms", ""))
    except ValueError:
        return None


def _after(statuses: StatusWatch, seconds: float, process: subprocess.Popen[bytes]) -> Status:
    """The first status after `seconds` more, unless the server ended meanwhile."""
    end_s = time.monotonic() + seconds
    while (left_s := end_s - time.monotonic()) > 0 and process.poll() is None:
        time.sleep(min(0.5, left_s))
    if process.poll() is not None:
        raise RuntimeError(f"the server exited with status {process.returncode}")
    status = statuses.wait_after(statuses.received, 5.0)
    if status is None:
        raise RuntimeError("no status from the server")
    return status


def _watch(argv: list[str], port: int, rig: str, log: Path, phase_s: float) -> ServerWatch:
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1")
    statuses, events = StatusWatch(), _Events()
    keys = RigKeys(rig)
    with log.open("wb") as output:
        launched_s = time.monotonic()
        process = subprocess.Popen(argv, env=env, stdout=output, stderr=output)
    try:
        session = zenoh.open(zenoh_config(connect=[f"tcp/127.0.0.1:{port}"]))
        try:
            subs = [
                session.declare_subscriber(keys.status, statuses.on_sample),
                session.declare_subscriber(keys.events, events.on_sample),
            ]
            first = statuses.wait_after(0, START_TIMEOUT_S)
            if first is None:
                raise RuntimeError(f"no status within {START_TIMEOUT_S:g} s")
            startup_s = time.monotonic() - launched_s
            _, calibrated = _calibrate(session, keys, events, reset=first.state == "fault")
            idle = _after(statuses, phase_s, process)
            started = _start(session, keys, events, statuses)
            last = _after(statuses, phase_s, process)
            for sub in subs:
                sub.undeclare()  # type: ignore[no-untyped-call]
        finally:
            session.close()  # type: ignore[no-untyped-call]
    except RuntimeError as error:
        tail = "\n".join(log.read_text(errors="replace").splitlines()[-15:])
        raise RuntimeError(f"{error}; the server's output ends:\n{tail}") from None
    finally:
        _stop(process)
    worst = statuses.worst_second()
    assert worst is not None
    ages = [a for _, s in statuses.history if (a := _age_ms(s)) is not None]
    return ServerWatch(
        startup_s=startup_s,
        idle=idle.loop_since_start,
        whole=last.loop_since_start,
        worst_second=worst[1],
        realtime=dict(last.realtime),
        calibrate=calibrated,
        started=started,
        state=last.state,
        faults=tuple(events.faults),
        sample_age_ms=tuple(ages),
        telemetry_dropped=last.telemetry_dropped,
        bus_counts=(
            int(last.drivers.get("late_frames", "0")),
            int(last.drivers.get("short_cycles", "0")),
            int(last.drivers.get("bad_frames", "0")),
        ),
    )


def can_run(phase_s: float, folder: Path) -> RigRun:
    with BackgroundWatch() as watch:
        rig = EmulatedRig(folder, "loop")
        with rig:
            port = free_port()
            argv = [
                sys.executable, "-m", "biartic", "server", "--config", str(rig.config_path),
                "--listen", f"tcp/127.0.0.1:{port}",
            ]  # fmt: skip
            seen = _watch(argv, port, rig.rig_name, folder / "server-can.log", phase_s)
    assert watch.result is not None
    return RigRun("can", seen, watch.result, rig.summary)


def sim_run(phase_s: float, folder: Path) -> RigRun:
    with BackgroundWatch() as watch:
        port = free_port()
        argv = [
            sys.executable, "-m", "biartic", "server", "--sim", "--rig", SIM_RIG,
            "--listen", f"tcp/127.0.0.1:{port}",
        ]  # fmt: skip
        seen = _watch(argv, port, SIM_RIG, folder / "server-sim.log", phase_s)
    assert watch.result is not None
    return RigRun("sim", seen, watch.result)


def measure(quick: bool = False, say: Callable[[str], None] = print) -> CanRigLoopResult:
    phase_s = QUICK_PHASE_S if quick else PHASE_S
    load_before = os.getloadavg()
    with tempfile.TemporaryDirectory(prefix="bench-can-rig-") as tmp:
        folder = Path(tmp)
        say(f"server loop on the emulated CAN rig, {phase_s:g} s idle + {phase_s:g} s running")
        can = can_run(phase_s, folder)
        say(f"server loop on the simulated rig, {phase_s:g} s idle + {phase_s:g} s running")
        sim = sim_run(phase_s, folder)
    say(f"the machine's floor, {2 * phase_s:g} s")
    with BackgroundWatch() as watch:
        floor = machine_floor.measure(2 * phase_s, idle_poll=True)
    assert watch.result is not None
    return CanRigLoopResult(
        phase_s=phase_s,
        can=can,
        sim=sim,
        floor=floor,
        floor_background=watch.result,
        load_before=load_before,
        load_after=os.getloadavg(),
    )
