"""The processes of a bench on the bus: a server, consoles, a Zenoh router, and viser
pages read over their websocket; with the CPU time each group of them used.

Shared by bench/viewers.py (many viewers on the server's loop) and
bench/router_latency.py (the same streams through a router). Two ways to the bus:

- `direct_bus`: as today on one machine, the server a peer listening on loopback and
  every client a peer connecting to it;
- `router_bus`: `biartic router` listening on loopback and every process, the server
  included, a Zenoh client of it (`mode: "client"`), through a JSON5 Zenoh configuration
  given with `--zenoh-config`, as a lab's files are.

Dataflow position: outside the rig, where a lab's clients and browsers are.
"""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from contextlib import ExitStack, contextmanager
from dataclasses import dataclass
from pathlib import Path

import msgspec
import viser
import zenoh
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect
from websockets.typing import Subprotocol

from bench.console_cost import cpu_s, descendants
from bench.server_loop import free_port, stop_process
from bench.telemetry_watch import StatusWatch
from contract.bus import RigKeys, zenoh_config
from contract.messages import Status

START_TIMEOUT_S = 120.0
"""A console loads viser and a server builds its loop; on a busy machine both take long."""
STOP_TIMEOUT_S = 15.0
ENV = dict(os.environ, OPENBLAS_NUM_THREADS="1")


@dataclass(frozen=True, slots=True)
class Bus:
    """How every process of a run reaches the server."""

    endpoint: str
    """The server's listening endpoint (direct), or the router's."""
    client_file: Path | None
    """The Zenoh client configuration of every process, when through a router."""

    def server_args(self) -> list[str]:
        if self.client_file is None:
            return ["--listen", self.endpoint]
        return ["--zenoh-config", str(self.client_file)]

    def client_args(self) -> list[str]:
        if self.client_file is None:
            return ["--connect", self.endpoint]
        return ["--zenoh-config", str(self.client_file)]

    def open_session(self) -> zenoh.Session:
        """This process's own session, a client like the others."""
        if self.client_file is None:
            return zenoh.open(zenoh_config(connect=[self.endpoint]))
        return zenoh.open(zenoh.Config.from_file(str(self.client_file)))


def direct_bus() -> Bus:
    return Bus(f"tcp/127.0.0.1:{free_port()}", None)


def router_client_json(router_endpoint: str) -> dict[str, object]:
    """A Zenoh client of the router and nothing else: no listener, no scouting."""
    return {
        "mode": "client",
        "connect": {"endpoints": [router_endpoint]},
        "listen": {"endpoints": []},
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
    }


def router_bus(folder: Path) -> Bus:
    """A router's endpoint on a free loopback port and the client file that names it."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    client_file = folder / "client.json5"
    client_file.write_text(json.dumps(router_client_json(endpoint), indent=2) + "\n")
    return Bus(endpoint, client_file)


# processes -------------------------------------------------------------------------------


def biartic_argv(*args: str) -> list[str]:
    return [sys.executable, "-m", "biartic", *args]


def server_argv(rig: str, bus: Bus) -> list[str]:
    return biartic_argv("server", "--sim", "--rig", rig, *bus.server_args())


def console_argv(rig: str, bus: Bus, http_port: int) -> list[str]:
    return biartic_argv("console", "--rig", rig, *bus.client_args(), "--port", str(http_port))


def router_argv(bus: Bus) -> list[str]:
    return biartic_argv("router", "--listen", bus.endpoint)


def launch(argv: Sequence[str], log: Path) -> subprocess.Popen[bytes]:
    """A process with its output in `log` (the reason it failed, if it does)."""
    with log.open("ab") as output:
        return subprocess.Popen(list(argv), env=ENV, stdout=output, stderr=output)


def stop(process: subprocess.Popen[bytes]) -> None:
    """SIGTERM, then kill if it must (bench/server_loop.py), with this module's timeout."""
    stop_process(process, STOP_TIMEOUT_S)


def tail(log: Path, lines: int = 15) -> str:
    return "\n".join(log.read_text(encoding="utf-8", errors="replace").splitlines()[-lines:])


def wait_for(
    ready: Callable[[], bool],
    what: str,
    processes: Iterable[subprocess.Popen[bytes]] = (),
    timeout_s: float = START_TIMEOUT_S,
) -> None:
    """Until `ready()`; RuntimeError if one of `processes` exits first or time runs out."""
    watched = list(processes)
    deadline = time.monotonic() + timeout_s
    while not ready():
        for process in watched:
            if process.poll() is not None:
                raise RuntimeError(f"{process.args!r} exited with {process.returncode}")
        if time.monotonic() > deadline:
            raise RuntimeError(f"no {what} within {timeout_s:.0f} s")
        time.sleep(0.1)


def port_open(port: int) -> bool:
    """Whether something accepts TCP connections on 127.0.0.1:port (a router, a page)."""
    with socket.socket() as probe:
        probe.settimeout(1.0)
        return probe.connect_ex(("127.0.0.1", port)) == 0


def endpoint_port(endpoint: str) -> int:
    return int(endpoint.rsplit(":", 1)[1])


# the server -----------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class ServerRun:
    """A running `biartic server --sim` and this process's session on its bus."""

    process: subprocess.Popen[bytes]
    log: Path
    session: zenoh.Session
    keys: RigKeys
    statuses: StatusWatch
    launched_ns: int
    """time.monotonic_ns() at the launch."""

    def command(self, name: str) -> None:
        """A command the server must accept (`start`); RuntimeError if it does not."""
        payload = json.dumps({"command": name}).encode()
        for reply in self.session.get(self.keys.command, payload=payload, timeout=5.0):
            answer = None if reply.ok is None else json.loads(reply.ok.payload.to_bytes())
            if not (isinstance(answer, dict) and answer.get("ok") is True):
                raise RuntimeError(f"command {name!r} refused: {answer or reply.err!r}")
            return
        raise RuntimeError(f"no reply to command {name!r}")

    def latest(self) -> Status:
        return self.statuses.latest()


@contextmanager
def running_server(rig: str, bus: Bus, log: Path) -> Iterator[ServerRun]:
    """Launch the server (its output to `log`), open a session, follow its statuses until
    the first; stop both at the end. RuntimeError, with the end of the server's output,
    if it does not come up."""
    with ExitStack() as stack:
        launched_ns = time.monotonic_ns()
        process = launch(server_argv(rig, bus), log)
        stack.callback(stop, process)
        session = bus.open_session()
        stack.callback(session.close)
        statuses = StatusWatch()
        keys = RigKeys(rig)
        subscriber = session.declare_subscriber(keys.status, statuses.on_sample)
        stack.callback(subscriber.undeclare)
        try:
            wait_for(lambda: statuses.received > 0, "status from the server", [process])
        except RuntimeError as error:
            raise RuntimeError(f"{error}; the server's output ends:\n{tail(log)}") from None
        yield ServerRun(process, log, session, keys, statuses, launched_ns)


# pages -----------------------------------------------------------------------------------

_CAMERA = {
    "type": "ViewerCameraMessage", "wxyz": (1.0, 0.0, 0.0, 0.0),
    "position": (0.0, -3.0, 1.0), "fov": 1.0, "near": 0.01, "far": 100.0,
    "image_height": 900, "image_width": 1400, "look_at": (0.0, 0.0, 0.5),
    "up_direction": (0.0, 0.0, 1.0),
}  # fmt: skip
"""viser counts a client as connected at its first camera message, as a page sends."""


class PageSocket:
    """A viser page's websocket on a console, read by a thread of its own as fast as the
    console sends: what a browser elsewhere costs the console, without drawing anything.
    With `keep`, every frame is kept with `time.monotonic_ns()` as this reader got it."""

    def __init__(self, http_port: int, keep: bool = False) -> None:
        protocol = Subprotocol(f"viser-v{viser.__version__}")
        self._socket = connect(f"ws://127.0.0.1:{http_port}", subprotocols=[protocol])
        self._socket.send(msgspec.msgpack.encode(_CAMERA))
        self._keep = keep
        self.frames: list[tuple[int, bytes]] = []
        self.frame_count = 0
        self.bytes = 0
        self.closed_early = False
        """The console closed the websocket before `close()`."""
        self._closing = False
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        try:
            while True:
                frame = self._socket.recv()
                received_ns = time.monotonic_ns()
                if not isinstance(frame, bytes):
                    continue
                self.frame_count += 1
                self.bytes += len(frame)
                if self._keep:
                    self.frames.append((received_ns, frame))
        except ConnectionClosed:
            self.closed_early = not self._closing

    def close(self) -> None:
        self._closing = True
        self._socket.close()
        self._reader.join(5.0)


# CPU -------------------------------------------------------------------------------------


def machine_cpu_s() -> tuple[float, float]:
    """(user + nice + system, steal) of all CPUs since boot, from /proc/stat."""
    fields = Path("/proc/stat").read_text(encoding="utf-8").splitlines()[0].split()
    ticks = os.sysconf("SC_CLK_TCK")
    return sum(int(fields[i]) for i in (1, 2, 3)) / ticks, int(fields[8]) / ticks


@dataclass(frozen=True, slots=True)
class CpuUse:
    duration_s: float
    percent: dict[str, float]
    """Of one core, by group of this run's processes."""
    other_cpu_s: float
    """The machine's CPU time outside this process and its descendants."""
    steal_s: float
    """CPU time the hypervisor gave to someone else."""
    load_average: tuple[float, float]
    """1-minute load average at the start and the end."""


class CpuWatch:
    """CPU time of groups of processes over a window, each read at both ends."""

    def __init__(self, groups: Mapping[str, Sequence[int]]) -> None:
        self.groups = groups
        self.ours = [os.getpid(), *descendants(os.getpid())]
        self._load = os.getloadavg()[0]
        self._machine = machine_cpu_s()
        self._start = {name: cpu_s(pids) for name, pids in groups.items()}
        self._ours = cpu_s(self.ours)
        self.start_ns = time.monotonic_ns()

    def end(self) -> CpuUse:
        end = {name: cpu_s(pids) for name, pids in self.groups.items()}
        ours = cpu_s(self.ours)
        busy_s, steal_s = machine_cpu_s()
        wall_s = (time.monotonic_ns() - self.start_ns) * 1e-9
        percent = {}
        for name, before in self._start.items():
            used = sum(end[name][pid] - t for pid, t in before.items() if pid in end[name])
            percent[name] = 100.0 * used / wall_s
        ours_s = sum(ours[pid] - t for pid, t in self._ours.items() if pid in ours)
        return CpuUse(
            duration_s=wall_s,
            percent=percent,
            other_cpu_s=max(0.0, busy_s - self._machine[0] - ours_s),
            steal_s=steal_s - self._machine[1],
            load_average=(self._load, os.getloadavg()[0]),
        )


def tree(pid: int) -> list[int]:
    """A process and its descendants (a server and its loop process)."""
    return [pid, *descendants(pid)]


def others_of(known: Iterable[int]) -> list[int]:
    """This process's descendants not in `known`: Playwright's driver and Chromium."""
    taken = set(known)
    return [pid for pid in descendants(os.getpid()) if pid not in taken]
