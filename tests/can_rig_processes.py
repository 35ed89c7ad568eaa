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
import re
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import TypeVar

import can
import pytest
import zenoh

from contract.bus import RigKeys, zenoh_config
from tests.bus_helpers import START_TIMEOUT_S, Collector, ServerClient, free_port, server_argv
from tests.child_stderr import StderrLines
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
_T = TypeVar("_T")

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


class EmulatorProcess(StderrLines):
    """`biartic emulate` running, with its stderr lines."""

    def __init__(self, process: subprocess.Popen[bytes]) -> None:
        super().__init__(process, TIMEOUT_S)

    def stop(self) -> int:
        """SIGTERM, which closes its log whole; its exit status."""
        if self.process.poll() is None:
            self.process.send_signal(signal.SIGTERM)
        try:
            status = self.process.wait(TIMEOUT_S)
        except subprocess.TimeoutExpired:
            self.process.kill()
            status = self.process.wait()
        self.pump.join(TIMEOUT_S)
        self.refresh()
        return status


@contextlib.contextmanager
def running_emulator(
    files: RigFiles,
    *faults: str,
    refuse: tuple[str, ...] = (),
    extra: tuple[str, ...] = (),
) -> Iterator[EmulatorProcess]:
    """`biartic emulate` on the files' emulator config with its log, until the block ends
    (stopped by SIGTERM: the log is whole after it); each of `faults` is a
    `NODE:KIND@SECONDS`, each of `refuse` a `DRIVE:INDEX:SUB`; `extra`: more arguments."""
    argv = [
        sys.executable, "-m", "biartic", "emulate", "--config", str(files.emulator_config),
        "--log", str(files.log),
    ]  # fmt: skip
    for fault in faults:
        argv += ["--fault", fault]
    for refusal in refuse:
        argv += ["--refuse", refusal]
    argv += extra
    # the emulator takes real-time priority off the loop's CPU itself (biartic emulate)
    emulator = EmulatorProcess(subprocess.Popen(argv, stderr=subprocess.PIPE))
    try:
        emulator.wait_line("ready")
        yield emulator
    finally:
        emulator.stop()


_STALL = re.compile(r"stalled (\d+\.\d) ms at monotonic (\d+\.\d+)")


def emulator_stalls(emulator: EmulatorProcess) -> list[tuple[float, float]]:
    """(monotonic end, length in s) of each stall the emulator reported so far: passes
    in which the machine did not run it (drivers/can/emulator/runner.py)."""
    return [
        (float(m.group(2)), float(m.group(1)) * 1e-3)
        for line in emulator.refresh()
        if (m := _STALL.search(line))
    ]


def first_not_void(
    attempt: Callable[[int], _T],
    void_because: Callable[[_T], str | None],
    attempts: int,
    label: str,
) -> _T:
    """The first of `attempts` runs (`attempt(n)`, n from 1) that the machine did not void,
    each void one printed; a skip naming every stall when all are void."""
    voided: list[str] = []
    for n in range(1, attempts + 1):
        result = attempt(n)
        why = void_because(result)
        if why is None:
            return result
        voided.append(why)
        print(f"{label}attempt {n} void: {why}")
    pytest.skip(f"the machine stalled in every attempt, nothing measured: {voided}")


SERVER_STALL_S = 0.002
"""Ticks of the server this far apart (two periods) are a stall of the server."""


def server_stalls(samples: list[dict[str, object]]) -> list[tuple[float, float]]:
    """(monotonic end, length in s) of each gap between the wake-ups of consecutive
    ticks (`tick_monotonic_ns` of their telemetry) longer than `SERVER_STALL_S`."""
    ordered = sorted(samples, key=lambda s: int(str(s["seq"])))
    wakes = [int(str(s["tick_monotonic_ns"])) * 1e-9 for s in ordered]
    return [(b, b - a) for a, b in itertools.pairwise(wakes) if b - a > SERVER_STALL_S]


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
def running_rig_server(
    files: RigFiles, stderr: Path, port: int | None = None
) -> Iterator[RigSession]:
    """`biartic server --config` on the files' server config (on `port`, else a free
    one), and a client subscribed to its telemetry (every tick), events and status before
    the server is up (so it hears the first events), until the block ends."""
    port = free_port() if port is None else port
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
