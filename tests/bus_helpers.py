"""A real `biartic server --sim` process and a plain Zenoh client for the bus tests."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import IO

import zenoh

from contract.bus import RigKeys, zenoh_config
from tests.process_helpers import WALKING_STALL_LIMIT, wait_until

START_TIMEOUT_S = 60.0


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return int(probe.getsockname()[1])


@dataclass
class Collector:
    """Everything a subscription received, thread-safe."""

    items: list[object] = field(default_factory=list)
    lock: threading.Lock = field(default_factory=threading.Lock)

    def add_json(self, sample: zenoh.Sample) -> None:
        value = json.loads(sample.payload.to_bytes())
        with self.lock:
            if isinstance(value, list):
                self.items.extend(value)
            else:
                self.items.append(value)

    def snapshot(self) -> list[dict[str, object]]:
        with self.lock:
            return [item for item in self.items if isinstance(item, dict)]


@dataclass
class ServerClient:
    process: subprocess.Popen[bytes]
    session: zenoh.Session
    keys: RigKeys

    def get(
        self, key: str, payload: object | None = None, who: str = "test"
    ) -> tuple[bool, object]:
        """(ok, decoded JSON) of the first reply of a query."""
        body = (
            None
            if payload is None
            else payload
            if isinstance(payload, bytes)
            else json.dumps(payload).encode()
        )
        for reply in self.session.get(key, payload=body, attachment=who.encode(), timeout=10.0):
            if reply.ok is not None:
                return True, json.loads(reply.ok.payload.to_bytes())
            assert reply.err is not None
            return False, json.loads(reply.err.payload.to_bytes())
        raise AssertionError(f"no reply from {key}")

    def command(self, name: str, /, **fields: object) -> dict[str, object]:
        ok, reply = self.get(self.keys.command, {"command": name, **fields})
        assert ok
        assert isinstance(reply, dict)
        return reply

    def wait_for(self, predicate: object, timeout_s: float = 20.0) -> None:
        assert callable(predicate)  # (untyped: tests bind loop values as lambda defaults)
        wait_until(predicate, timeout_s)


def server_argv(rig: str, port: int, *extra: str) -> list[str]:
    source = [] if "--config" in extra else ["--sim"]
    stall = () if "--stall-limit" in extra else WALKING_STALL_LIMIT
    return [
        sys.executable, "-m", "biartic", "server", *source, "--rig", rig,
        "--listen", f"tcp/127.0.0.1:{port}", *stall, *extra,
    ]  # fmt: skip


@contextmanager
def running_server(
    rig: str, *extra: str, stderr: IO[bytes] | None = None
) -> Iterator[ServerClient]:
    """Start the server, connect a client, wait for its liveliness token; stop both.

    The server's stderr goes to `stderr` (a file) when given, else to the test's.
    """
    port = free_port()
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1")
    process = subprocess.Popen(server_argv(rig, port, *extra), env=env, stderr=stderr)
    session = zenoh.open(zenoh_config(connect=[f"tcp/127.0.0.1:{port}"]))
    keys = RigKeys(rig)
    try:
        deadline = time.monotonic() + START_TIMEOUT_S
        while not any(r.ok is not None for r in session.liveliness().get(keys.alive, timeout=1.0)):
            if process.poll() is not None:
                raise AssertionError(f"server exited with {process.returncode}")
            if time.monotonic() > deadline:
                raise AssertionError("server did not come up")
            time.sleep(0.2)
        yield ServerClient(process, session, keys)
    finally:
        if process.poll() is None:
            process.terminate()
            try:
                process.wait(10.0)
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait()
        session.close()  # type: ignore[no-untyped-call]
