"""examples/bus_client.py against the real server, each in its own process, on loopback.

The server (`biartic server --sim`) listens on a free port of 127.0.0.1 under a rig name
of this test alone; the test waits for its liveliness token, runs the example client with
`--set kappa=0.4`, checks what the client printed and what the server's params say
afterwards, then stops the server with SIGTERM, which must end it with status 0.
"""

from __future__ import annotations

import json
import os
import re
import signal
import socket
import subprocess
import sys
import time
import uuid
from pathlib import Path

import pytest
import zenoh

from contract.bus import zenoh_config
from tests.process_helpers import WALKING_STALL_LIMIT

ROOT = Path(__file__).resolve().parents[1]
CLIENT = ROOT / "examples" / "bus_client.py"
START_TIMEOUT_S = 60.0
STOP_TIMEOUT_S = 5.0


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
        probe.bind(("127.0.0.1", 0))
        port: int = probe.getsockname()[1]
    return port


def _wait_alive(session: zenoh.Session, key: str, server: subprocess.Popen[bytes]) -> None:
    deadline = time.monotonic() + START_TIMEOUT_S
    while time.monotonic() < deadline:
        if server.poll() is not None:
            pytest.fail(f"the server exited with {server.returncode} before going live")
        replies = session.liveliness().get(key, timeout=1.0)
        if any(reply.ok is not None for reply in replies):
            return
        time.sleep(0.2)
    pytest.fail(f"no liveliness token {key} within {START_TIMEOUT_S:g} s")


def _params(session: zenoh.Session, key: str) -> dict[str, dict[str, object]]:
    for reply in session.get(key, attachment=b"test_bus_example", timeout=5.0):
        assert reply.ok is not None, reply.err.payload.to_bytes() if reply.err else reply
        params: dict[str, dict[str, object]] = json.loads(reply.ok.payload.to_bytes())
        return params
    pytest.fail(f"no reply on {key}")


@pytest.mark.slow
def test_example_client_reads_sets_and_listens_to_the_real_server(tmp_path: Path) -> None:
    rig = f"test-{uuid.uuid4().hex[:12]}"
    endpoint = f"tcp/127.0.0.1:{_free_port()}"
    env = os.environ | {"OPENBLAS_NUM_THREADS": "1"}
    argv = [sys.executable, "-m", "biartic", "server", "--sim", "--rig", rig, *WALKING_STALL_LIMIT]
    argv += ["--listen", endpoint, "--no-realtime"]
    log_path = tmp_path / "server.log"
    with log_path.open("wb") as log:
        server = subprocess.Popen(argv, cwd=ROOT, env=env, stdout=log, stderr=subprocess.STDOUT)
    try:
        session = zenoh.open(zenoh_config(connect=[endpoint]))
        try:
            _wait_alive(session, f"biartic/{rig}/alive", server)
            client_argv = [sys.executable, str(CLIENT), "--connect", endpoint, "--rig", rig]
            client_argv += ["--set", "kappa=0.4", "--seconds", "2"]
            client = subprocess.run(
                client_argv,
                cwd=tmp_path,  # the example must not need the repository on its path
                env=env,
                capture_output=True,
                text=True,
                timeout=60,
                check=False,
            )
            out = client.stdout
            assert client.returncode == 0, out + client.stderr
            assert re.search(rf"^live rigs on .*\b{rig}\b", out, re.MULTILINE), out
            for name in ("kappa", "ankle_stiffness_Nm_per_rad_kg", "user_mass_kg"):
                assert re.search(rf"^  {name} ", out, re.MULTILINE), out
            assert "set kappa=0.4: ok" in out, out
            telemetry = re.search(r"^telemetry: (\d+) samples .*, (\d+) gaps$", out, re.MULTILINE)
            assert telemetry, out
            assert int(telemetry[1]) > 500, out  # 2 s at 1 kHz, with room for a slow machine
            assert int(telemetry[2]) == 0, out  # every tick, none skipped
            assert "ankle torque" in out, out
            kappa = _params(session, f"biartic/{rig}/params")["kappa"]
            assert kappa["value"] == 0.4
            assert kappa["applied"] == pytest.approx(0.4)  # slewed there within the 2 s
        finally:
            session.close()  # type: ignore[no-untyped-call]
        server.send_signal(signal.SIGTERM)
        assert server.wait(timeout=STOP_TIMEOUT_S) == 0, log_path.read_text()
    finally:
        if server.poll() is None:
            server.kill()
            server.wait()
