"""The server on the emulated CAN rig, across processes: bring-up errors and a dead loop.

Each test starts `biartic emulate` (tests/can_rig_processes.py: a copy of
examples/rig-emulated.toml on channels of the test's own, with its candump log) and
`biartic server --config` on it. A server whose config names a node the emulator does
not have, a drive of another product code, or a drive that refuses a write of bring-up
(`biartic emulate --refuse`) stops at start-up with status 1, naming the node and the
step. A loop process killed mid-walk stops producing SYNC and heartbeat: the candump log
shows each emulated drive's EMCY 0x8130 (heartbeat lost; 0x6007 = 2 then disables it)
within the consumer timeout of the config (50 ms) and a cycle of the last master
heartbeat, and the server process stops, saying its loop died.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import can
import pytest

from tests.can_rig_processes import (
    EMCY,
    MASTER_HEARTBEAT,
    RPDO1,
    TIMEOUT_S,
    RigFiles,
    loop_process_of,
    read_log,
    rig_files,
    running_emulator,
    running_rig_server,
    start_walking,
)

pytestmark = pytest.mark.timeout(120)

HEARTBEAT_TIMEOUT_S = 0.050
"""`heartbeat_timeout_ms` of both drives in examples/rig-emulated.toml."""
CYCLE_S = 0.001
EMCY_HEARTBEAT_LOST = 0x8130


def _server_fails(files: RigFiles) -> tuple[int, str]:
    """`biartic server --config` run to its end: exit status and stderr."""
    done = subprocess.run(
        [sys.executable, "-m", "biartic", "server", "--config", str(files.server_config),
         "--listen", "tcp/127.0.0.1:0"],
        capture_output=True,
        timeout=TIMEOUT_S,
        check=False,
        env=dict(os.environ, OPENBLAS_NUM_THREADS="1"),
    )  # fmt: skip
    return done.returncode, done.stderr.decode(errors="replace")


# bring-up ------------------------------------------------------------------------------


def test_a_drive_node_the_bus_does_not_have_stops_the_server_naming_it(tmp_path: Path) -> None:
    files = rig_files(
        tmp_path,
        server_edits={"node_id = 1\nproduct_code": "node_id = 5\nproduct_code"},
    )
    with running_emulator(files):
        status, stderr = _server_fails(files)
    assert status == 1, stderr
    assert "the rig did not come up" in stderr
    assert "ankle_drive: identity: reading 0x1018:02: no answer" in stderr, stderr
    assert "is node 5 on channel 'drives'" in stderr


def test_a_drive_of_another_product_code_stops_the_server_naming_it(tmp_path: Path) -> None:
    code = "node_id = 2\nproduct_code = 0x6050_0000\n"
    files = rig_files(tmp_path, server_edits={code: code.replace("0x6050_0000", "0x6050_0001")})
    with running_emulator(files):
        status, stderr = _server_fails(files)
    assert status == 1, stderr
    assert "bowden_drive: identity: 0x1018:02 is 0x60500000, the config says 0x60500001" in stderr


def test_a_drive_that_refuses_a_write_of_bring_up_stops_the_server_naming_it(
    tmp_path: Path,
) -> None:
    files = rig_files(tmp_path)
    with running_emulator(files, refuse=("ankle_drive:0x6060:0",)):
        status, stderr = _server_fails(files)
    assert status == 1, stderr
    assert (
        "ankle_drive: mode of operation: writing 0x6060:00 = 0xA refused: SDO abort 0x06090030"
        in stderr
    ), stderr


# the loop process dies -----------------------------------------------------------------


def test_a_killed_loop_stops_the_heartbeat_and_the_drives_disable(tmp_path: Path) -> None:
    files = rig_files(tmp_path)
    with running_emulator(files), running_rig_server(files, tmp_path / "server.err") as rig:
        start_walking(rig)
        rig.wait_samples(1500)
        loop_pid = loop_process_of(rig.client.process.pid, files.rig)
        os.kill(loop_pid, signal.SIGKILL)
        status = rig.client.process.wait(TIMEOUT_S)
    stderr = (tmp_path / "server.err").read_text(encoding="utf-8")
    assert status == 1, stderr
    assert "the loop process died; stopping" in stderr

    frames = read_log(files)
    beats = [m.timestamp for m in frames if m.arbitration_id == MASTER_HEARTBEAT and m.is_rx]
    last_beat_s = beats[-1]
    torques = [_target_torque(m) for m in frames if m.arbitration_id in RPDO1.values()]
    assert any(torques), "the rig was not walking when its loop was killed"
    for drive, cob_id in EMCY.items():
        lost = [
            m.timestamp for m in frames
            if m.arbitration_id == cob_id and not m.is_rx
            and int.from_bytes(m.data[:2], "little") == EMCY_HEARTBEAT_LOST
        ]  # fmt: skip
        assert len(lost) == 1, f"{drive}: {lost}"
        after_s = lost[0] - last_beat_s
        print(f"{drive}: EMCY 0x8130 {after_s * 1e3:.1f} ms after the last heartbeat")
        assert HEARTBEAT_TIMEOUT_S < after_s <= HEARTBEAT_TIMEOUT_S + CYCLE_S, drive


def _target_torque(msg: can.Message) -> int:
    """Bytes 2-3 of RPDO1, per mille of the rated current."""
    return int.from_bytes(msg.data[2:4], "little", signed=True)
