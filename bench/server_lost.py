"""How soon a recording ends when its server dies: SIGKILL to the file's last byte.

Each run starts `biartic server --sim` and `biartic record` (their own loopback port),
starts a session, lets it record 2 s, SIGKILLs the server and polls the session file
every millisecond until it ends with MCAP's closing magic; the file is then read to
check that it says `ended = "server lost"`. The floor is the bus's own: a bare Zenoh
process holding a liveliness token is SIGKILLed and a subscriber waits for the token's
withdrawal, so what is left above it is the recorder's (closing and syncing the file).
Run alone, `python -m bench.server_lost` rewrites only its own section of BENCHMARKS.md.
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
from pathlib import Path

import zenoh

from bench.sections import write_section
from bench.server_loop import free_port, stop_process
from bench.stats import Spread
from contract.bus import RigKeys, zenoh_config
from recordings.session_reader import read_session

RIG = "benchlost"
RUNS = 5
START_TIMEOUT_S = 90.0
MCAP_MAGIC = b"\x89MCAP0\r\n"
OUTPUT = Path(__file__).resolve().parents[1] / "BENCHMARKS.md"
_TOKEN_HOLDER = (
    "import sys, time, zenoh\n"
    "from contract.bus import zenoh_config\n"
    "s = zenoh.open(zenoh_config(listen=[sys.argv[1]]))\n"
    "t = s.liveliness().declare_token('biartic/floor/alive')\n"
    "print('up', flush=True)\n"
    "time.sleep(3600)\n"
)


def _wait(predicate: object, what: str, timeout_s: float = START_TIMEOUT_S) -> None:
    assert callable(predicate)
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            raise RuntimeError(f"bench: no {what} within {timeout_s:g} s")
        time.sleep(0.05)


def _closed(directory: Path) -> Path | None:
    for path in directory.glob("*.mcap"):
        with path.open("rb") as file:
            file.seek(0, os.SEEK_END)
            if file.tell() > len(MCAP_MAGIC) * 2:
                file.seek(-len(MCAP_MAGIC), os.SEEK_END)
                if file.read() == MCAP_MAGIC:
                    return path
    return None


def one_kill(environment: dict[str, str]) -> float:
    """Seconds from the server's SIGKILL to its session file's last byte."""
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    python = sys.executable
    with tempfile.TemporaryDirectory(prefix="bench-lost-") as folder:
        out = Path(folder)
        server = subprocess.Popen(
            [python, "-m", "biartic", "server", "--sim", "--rig", RIG, "--listen", endpoint],
            env=environment, stderr=subprocess.DEVNULL,
        )  # fmt: skip
        recorder = subprocess.Popen(
            [python, "-m", "biartic", "record", "--rig", RIG, "--out", folder,
             "--connect", endpoint],
            env=environment, stderr=subprocess.DEVNULL,
        )  # fmt: skip
        session = zenoh.open(zenoh_config(connect=[endpoint]))
        keys = RigKeys(RIG)
        statuses: list[dict[str, object]] = []
        watcher = session.declare_subscriber(
            keys.recorder_status, lambda s: statuses.append(json.loads(s.payload.to_bytes()))
        )
        try:
            _wait(lambda: statuses and statuses[-1].get("state") == "waiting", "recorder")
            start = b'{"command": "start"}'
            _wait(lambda: any(r.ok for r in session.get(keys.command, payload=start)), "start")
            _wait(lambda: float(str(statuses[-1].get("duration_s", 0))) > 2.0, "2 s recorded")
            killed_s = time.monotonic()
            server.send_signal(signal.SIGKILL)
            while (path := _closed(out)) is None:
                if time.monotonic() - killed_s > 30.0:
                    raise RuntimeError("bench: the session file did not end within 30 s")
                time.sleep(0.001)
            ended_s = time.monotonic()
            ended = read_session(path).metadata["biartic.result"]["ended"]
            if ended != "server lost":
                raise RuntimeError(f"bench: the session ended {ended!r}, not 'server lost'")
            return ended_s - killed_s
        finally:
            watcher.undeclare()  # type: ignore[no-untyped-call]
            session.close()  # type: ignore[no-untyped-call]
            for process in (server, recorder):
                stop_process(process)


def one_floor(environment: dict[str, str]) -> float:
    """Seconds from a bare token holder's SIGKILL to the token's withdrawal."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    holder = subprocess.Popen(
        [sys.executable, "-c", _TOKEN_HOLDER, endpoint], env=environment, stdout=subprocess.PIPE
    )
    assert holder.stdout is not None
    holder.stdout.readline()
    session = zenoh.open(zenoh_config(connect=[endpoint]))
    gone, seen = threading.Event(), threading.Event()

    def on_token(sample: zenoh.Sample) -> None:
        (gone if sample.kind == zenoh.SampleKind.DELETE else seen).set()

    subscriber = session.liveliness().declare_subscriber(
        "biartic/floor/alive", on_token, history=True
    )
    try:
        _wait(seen.is_set, "token")
        killed_s = time.monotonic()
        holder.send_signal(signal.SIGKILL)
        gone.wait(30.0)
        return time.monotonic() - killed_s
    finally:
        subscriber.undeclare()  # type: ignore[no-untyped-call]
        session.close()  # type: ignore[no-untyped-call]
        holder.wait()


def server_lost_lines(kills: Spread, floor: Spread) -> list[str]:
    return [
        "## When the server dies: the session file ends",
        "",
        "`python -m bench.server_lost`: `biartic server --sim` and `biartic record` on loopback; "
        f"a session records 2 s, the server is SIGKILLed, and the time to the session file's "
        'last byte (MCAP\'s closing magic, with `ended = "server lost"`) is taken, '
        f"{kills.repetitions} runs. The floor: a bare Zenoh process holding a liveliness "
        "token, SIGKILLed, to the token's withdrawal at a subscriber (what the recorder "
        "waits for).",
        "",
        "| | median | min | max |",
        "|---|---|---|---|",
        f"| SIGKILL to the file's end | {kills.median * 1e3:.0f} ms | {kills.low * 1e3:.0f} ms "
        f"| {kills.high * 1e3:.0f} ms |",
        f"| floor: SIGKILL to the token's withdrawal | {floor.median * 1e3:.1f} ms "
        f"| {floor.low * 1e3:.1f} ms | {floor.high * 1e3:.1f} ms |",
        "",
        "On loopback a killed process's TCP links close at once, so the token goes in "
        "milliseconds. Across a network a host that vanishes (power, cable) closes nothing: "
        "the link's lease (docs/lab-network.md) decides, and the recorder on the control "
        "PC, which loses no sample to the network, is the one to trust.",
    ]


def measure() -> tuple[Spread, Spread]:
    """(SIGKILL to the file's end, the floor), RUNS each."""
    environment = dict(os.environ, OPENBLAS_NUM_THREADS="1")
    floor = Spread.of([one_floor(environment) for _ in range(RUNS)])
    kills = Spread.of([one_kill(environment) for _ in range(RUNS)])
    return kills, floor


def main() -> int:
    write_section(OUTPUT, server_lost_lines(*measure()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
