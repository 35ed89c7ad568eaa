"""The emulated CAN rig across processes, for tests: `biartic emulate` and `biartic server
--config` on one copy of examples/rig-emulated.toml, and a Zenoh client of the server.

Each test gets its own channel names (so it never meets another test's hubs), its own
Zenoh port and its own candump log. Both processes read CLOCK_MONOTONIC: the emulator
stamps its log and its faults' effect times with it (docs/emulator.md), the server
stamps each tick's wake-up (`tick_monotonic_ns` of its telemetry), so the two compare.
Everything is awaited with deadlines, never with sleeps.
"""

from __future__ import annotations

import contextlib
import itertools
import json
import os
import queue
import re
import shutil
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import can
import zenoh

from contract.bus import RigKeys, zenoh_config
from tests.bus_helpers import START_TIMEOUT_S, Collector, ServerClient, free_port, server_argv
from tests.process_helpers import stop_process, wait_until

ROOT = Path(__file__).resolve().parent.parent
EXAMPLE = ROOT / "examples" / "rig-emulated.toml"
DBC = ROOT / "examples" / "rig-sensors.dbc"
TIMEOUT_S = 30.0
"""How long an awaited line, event or frame may take before a test fails."""
RPDO1 = {"ankle_drive": 0x201, "bowden_drive": 0x202}
TPDO1 = {"ankle_drive": 0x181, "bowden_drive": 0x182}
EMCY = {"ankle_drive": 0x081, "bowden_drive": 0x082}
MASTER_HEARTBEAT = 0x77F

_runs = itertools.count()

ZERO_CALIBRATION = """\
rig = "{rig}"
taken_at = "2026-01-01T00:00:00+00:00"

[offsets]
load_cell_N = 0.0
gyro_bias_rad_s = 0.0
prosthesis_motor_rad = 0.0
ankle_encoder_rad = 0.0
knee_encoder_rad = 0.0
"""
"""The calibration file (`RIG.calibration.toml`, drivers/calibration_file.py) each test's
server starts from: no offsets. The emulated wearer walks from the first SYNC on, so a
`calibrate` on the emulated rig finds the shank moving and keeps the calibration before
it; with none the CAN rig would refuse `start`. No offsets is the truth of the emulated
devices: they send the simulated world's readings, which `biartic simulate` uses as they
are."""


@dataclass(frozen=True)
class RigFiles:
    rig: str
    server_config: Path
    emulator_config: Path
    """The same file as `server_config` unless a test gave the two sides different ones."""
    drives: str
    sensors: str
    log: Path

    @property
    def sidecar(self) -> Path:
        return self.log.with_name(self.log.stem + ".faults.json")


def rig_files(
    tmp_path: Path,
    *,
    head: str = "",
    server_edits: dict[str, str] | None = None,
    emulator_edits: dict[str, str] | None = None,
) -> RigFiles:
    """A copy of the example on channels of this test's own, with `head` (TOML tables)
    put before its `[rig]`; `server_edits` / `emulator_edits` replace text in the
    server's or the emulator's copy only (each must occur)."""
    run = f"{os.getpid()}-{next(_runs)}"
    rig = f"canrig-{run}"
    drives, sensors = f"test-canrig-{run}-drives", f"test-canrig-{run}-sensors"
    text = EXAMPLE.read_text(encoding="utf-8")
    for old, new in (
        ('"emulated-drives"', f'"{drives}"'),
        ('"emulated-sensors"', f'"{sensors}"'),
        ('name = "emulated"', f'name = "{rig}"'),
        ("[rig]\n", f"{head}\n[rig]\n"),
    ):
        assert old in text, old
        text = text.replace(old, new, 1)
    shutil.copy(DBC, tmp_path / DBC.name)

    def write(name: str, edits: dict[str, str] | None) -> Path:
        edited = text
        for old, new in (edits or {}).items():
            assert old in edited, old
            edited = edited.replace(old, new)
        path = tmp_path / name
        path.write_text(edited, encoding="utf-8")
        return path

    server_config = write("rig.toml", server_edits)
    server_config.with_name("rig.calibration.toml").write_text(
        ZERO_CALIBRATION.format(rig=rig), encoding="utf-8"
    )
    differ = server_edits or emulator_edits
    emulator_config = write("emulated.toml", emulator_edits) if differ else server_config
    return RigFiles(rig, server_config, emulator_config, drives, sensors, tmp_path / "run.log")


# the emulator --------------------------------------------------------------------------


@dataclass
class EmulatorProcess:
    process: subprocess.Popen[bytes]
    lines: queue.Queue[str] = field(default_factory=queue.Queue)
    seen: list[str] = field(default_factory=list)
    pump: threading.Thread | None = None

    def refresh(self) -> list[str]:
        """Every stderr line so far, without waiting."""
        while True:
            try:
                self.seen.append(self.lines.get_nowait())
            except queue.Empty:
                return self.seen

    def wait_line(self, pattern: str, timeout_s: float = TIMEOUT_S) -> re.Match[str]:
        """The first stderr line (from the start) that matches `pattern`."""
        deadline = time.monotonic() + timeout_s
        while True:
            for line in self.refresh():
                if match := re.search(pattern, line):
                    return match
            ended = self.pump is not None and not self.pump.is_alive() and self.lines.empty()
            assert not ended, f"the emulator ended without a line like {pattern!r}: {self.seen}"
            assert time.monotonic() < deadline, f"no line like {pattern!r}: {self.seen}"
            with contextlib.suppress(queue.Empty):
                self.seen.append(self.lines.get(timeout=0.05))

    def stop(self) -> int:
        """SIGTERM, which closes its log whole; its exit status."""
        if self.process.poll() is None:
            self.process.send_signal(signal.SIGTERM)
        try:
            status = self.process.wait(TIMEOUT_S)
        except subprocess.TimeoutExpired:
            self.process.kill()
            status = self.process.wait()
        if self.pump is not None:
            self.pump.join(TIMEOUT_S)
        self.refresh()
        return status


@contextlib.contextmanager
def running_emulator(
    files: RigFiles, *faults: str, refuse: tuple[str, ...] = ()
) -> Iterator[EmulatorProcess]:
    """`biartic emulate` on the files' emulator config with its log, until the block ends
    (stopped by SIGTERM: the log is whole after it); each of `faults` is a
    `NODE:KIND@SECONDS`, each of `refuse` a `DRIVE:INDEX:SUB`."""
    argv = [
        sys.executable, "-m", "biartic", "emulate", "--config", str(files.emulator_config),
        "--log", str(files.log),
    ]  # fmt: skip
    for fault in faults:
        argv += ["--fault", fault]
    for refusal in refuse:
        argv += ["--refuse", refusal]
    process = subprocess.Popen(_as_hardware(argv), stderr=subprocess.PIPE)
    emulator = EmulatorProcess(process)

    def pump() -> None:
        assert process.stderr is not None
        with process.stderr:
            for raw in process.stderr:
                emulator.lines.put(raw.decode(errors="replace").rstrip("\n"))

    emulator.pump = threading.Thread(target=pump, daemon=True)
    emulator.pump.start()
    try:
        emulator.wait_line("ready")
        yield emulator
    finally:
        emulator.stop()


EMULATOR_PRIORITY = 70
"""SCHED_FIFO priority of the emulator and its hubs' process (which inherits it): below
the server's loop (80), above everything else this machine runs."""


def _as_hardware(argv: list[str]) -> list[str]:
    """`argv` at real-time priority, off the CPU the server's loop pins itself to (the
    last), where `chrt` and `taskset` may do so; as it is otherwise.

    The emulated drives and sensor nodes stand for hardware, which answers a SYNC within
    a few hundred microseconds whatever the lab PC is doing. At normal priority (even
    at niceness -20), on a 2-CPU machine loaded by other work, the hub and the emulator
    were seen to sit for 3-17 ms before relaying or answering a SYNC: the server then
    rightly found its readings stale, which is not what these tests are about. On the
    loop's CPU, real-time, they added to the loop's real-time load, and the kernel's
    throttling (95 % of each second per CPU) stopped the loop for 50 ms at a time."""
    cpus = sorted(os.sched_getaffinity(0))
    chrt, taskset = shutil.which("chrt"), shutil.which("taskset")
    if len(cpus) < 2 or chrt is None or taskset is None or os.geteuid() != 0:
        return argv
    others = ",".join(str(cpu) for cpu in cpus[:-1])
    return [taskset, "-c", others, chrt, "-f", str(EMULATOR_PRIORITY), *argv]


def read_log(files: RigFiles) -> list[can.Message]:
    """Every frame of the emulator's candump log (write it whole first: stop it)."""
    return list(can.LogReader(files.log))


def sidecar(files: RigFiles) -> dict[str, object]:
    value = json.loads(files.sidecar.read_text(encoding="utf-8"))
    assert isinstance(value, dict)
    return value


# the server ----------------------------------------------------------------------------


@dataclass
class RigSession:
    """The server, its stderr in a file, and what its telemetry and events said."""

    client: ServerClient
    stderr: Path
    telemetry: Collector
    events: Collector
    status: Collector
    port: int
    """The server's Zenoh port on loopback."""

    def command(self, name: str, **fields: object) -> dict[str, object]:
        return self.client.command(name, **fields)

    def samples(self) -> list[dict[str, object]]:
        return self.telemetry.snapshot()

    def event_list(self) -> list[dict[str, object]]:
        return self.events.snapshot()

    def wait_samples(self, count: int, timeout_s: float = TIMEOUT_S) -> None:
        """Until `count` more ticks than now have been published."""
        start = len(self.samples())
        wait_until(lambda: len(self.samples()) - start >= count, timeout_s, f"{count} ticks")

    def wait_event(
        self, kind: str, contains: str, timeout_s: float = TIMEOUT_S
    ) -> dict[str, object]:
        """The first event (from the start) of `kind` whose detail contains `contains`."""
        found: list[dict[str, object]] = []

        def seen() -> bool:
            for event in self.event_list():
                if event["kind"] == kind and contains in str(event["detail"]):
                    found.append(event)
                    return True
            return False

        wait_until(seen, timeout_s, f"a {kind} event with {contains!r}: {self.event_list()}")
        return found[0]

    def state(self) -> str:
        return str(self.command("marker", text="state?")["state"])


@contextlib.contextmanager
def running_rig_server(files: RigFiles, stderr: Path) -> Iterator[RigSession]:
    """`biartic server --config` on the files' server config, and a client subscribed to
    its telemetry (every tick), events and status before the server is up (so it hears
    the first events), until the block ends."""
    port = free_port()
    argv = server_argv(files.rig, port, "--config", str(files.server_config))
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1")
    with stderr.open("wb") as sink:
        process = subprocess.Popen(argv, env=env, stderr=sink)
    session = zenoh.open(zenoh_config(connect=[f"tcp/127.0.0.1:{port}"]))
    keys = RigKeys(files.rig)
    telemetry, events, status = Collector(), Collector(), Collector()
    subscribers = [
        session.declare_subscriber(keys.telemetry, telemetry.add_json),
        session.declare_subscriber(keys.events, events.add_json),
        session.declare_subscriber(keys.status, status.add_json),
    ]
    client = ServerClient(process, session, keys)
    try:
        deadline = time.monotonic() + START_TIMEOUT_S
        while not any(r.ok is not None for r in session.liveliness().get(keys.alive, timeout=1.0)):
            assert process.poll() is None, f"the server exited with {process.returncode}"
            assert time.monotonic() < deadline, "the server did not come up"
        wait_until(lambda: len(telemetry.snapshot()) > 0, TIMEOUT_S, "telemetry")
        yield RigSession(client, stderr, telemetry, events, status, port)
    finally:
        for subscriber in subscribers:
            subscriber.undeclare()  # type: ignore[no-untyped-call]
        stop_process(process, signal.SIGTERM)
        session.close()  # type: ignore[no-untyped-call]


def calibrate_if_known(rig: RigSession) -> None:
    """`calibrate`, and its end, where the server knows the command (the CAN rig refuses
    `start` until it is calibrated); nothing on a server that does not know it yet.

    On the emulated rig it ends in one of two ways: done, or refused because the
    walking wearer moved, keeping the calibration the server started with
    (`ZERO_CALIBRATION`)."""
    faults = [e["detail"] for e in rig.event_list() if e["kind"] == "fault"]
    assert not faults, f"the rig faulted before it walked: {faults}"
    reply = rig.command("calibrate")
    if not reply["ok"]:
        assert "unknown command 'calibrate'" in str(reply["error"]), reply
        return
    ends = ("calibration done", "calibration failed")
    wait_until(
        lambda: _calibration_ends(rig, ends),
        TIMEOUT_S,
        f"the calibration's end: {rig.event_list()}",
    )
    (end,) = _calibration_ends(rig, ends)
    detail = str(end["detail"])
    assert detail.startswith("calibration done") or "calibration before it stays" in detail, end


def _calibration_ends(rig: RigSession, ends: tuple[str, ...]) -> list[dict[str, object]]:
    return [
        e for e in rig.event_list()
        if e["kind"] == "calibration" and str(e["detail"]).startswith(ends)
    ]  # fmt: skip


def start_walking(rig: RigSession) -> dict[str, object]:
    calibrate_if_known(rig)
    reply = rig.command("start")
    assert reply["ok"], reply
    return reply


# the loop process ----------------------------------------------------------------------


def children_of(pid: int) -> list[int]:
    """The processes whose parent is `pid`, from /proc/<pid>/task/*/children."""
    found: list[int] = []
    for task in Path(f"/proc/{pid}/task").iterdir():
        with contextlib.suppress(OSError):
            found += [int(c) for c in (task / "children").read_text().split()]
    return found


def loop_process_of(server_pid: int, rig: str) -> int:
    """The server's child named `biartic-loop-<rig>` (multiprocessing names it; the
    name is in its command line as spawn passes it, or in its comm)."""
    wanted = f"biartic-loop-{rig}"
    candidates = []
    for pid in children_of(server_pid):
        with contextlib.suppress(OSError):
            comm = Path(f"/proc/{pid}/comm").read_text().strip()
            cmdline = Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()
            if wanted.startswith(comm) or wanted in cmdline or "spawn_main" in cmdline:
                candidates.append(pid)
    assert len(candidates) == 1, f"children of {server_pid}: {candidates}"
    return candidates[0]
