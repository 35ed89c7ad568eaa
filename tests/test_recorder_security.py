"""Security events in session files: the recorder writes biartic/<rig>/security's
`SecurityEvent`s (a console's wrong PINs and unlocks, a router's refusals) into the open
session, on a `security` channel, and the reader gives them back.

A real recorder (continuous, in this process) on a real Zenoh session whose test peer
plays the rig: a status, telemetry batches, and the security events between them.
"""

from __future__ import annotations

import threading
from pathlib import Path

import msgspec
import zenoh
from mcap.reader import make_reader

from contract.access import SecurityEvent
from contract.bus import RigKeys, zenoh_config
from recordings.format import tick_ns
from recordings.recorder import Recorder, RecorderOptions
from recordings.session_reader import read_session
from tests.bus_helpers import free_port
from tests.process_helpers import wait_until
from tests.session_files import bare_status, new_writer, sample

WRONG_PIN = SecurityEvent(
    kind="wrong_pin",
    source="console/console-1",
    client="10.0.0.66",
    detail="wrong PIN 2 in a row",
    t_ns=1_700_000_000_000_000_000,
    failures=2,
    retry_after_s=1.0,
)
UNLOCKED = SecurityEvent(
    kind="unlocked", source="console/console-1", client="10.0.0.5", detail="the operator PIN",
    t_ns=1_700_000_001_000_000_000,
)  # fmt: skip


def test_a_session_file_keeps_its_security_events_at_the_newest_tick(tmp_path: Path) -> None:
    path = tmp_path / "s.mcap"
    writer = new_writer(path)
    writer.add_samples([sample(seq) for seq in range(0, 1500)])
    writer.add_security(WRONG_PIN)
    writer.add_samples([sample(seq) for seq in range(1500, 2000)])
    writer.add_security(UNLOCKED)
    writer.close("stopped")
    assert read_session(path).security == [WRONG_PIN, UNLOCKED]
    with path.open("rb") as stream:
        logged = [
            (channel.topic, message.log_time)
            for _, channel, message in make_reader(stream).iter_messages()
            if channel.topic.endswith("/security")
        ]
    assert logged == [
        ("biartic/lab/security", tick_ns(1.499)),
        ("biartic/lab/security", tick_ns(1.999)),
    ]


def test_the_recorder_writes_the_security_events_of_its_rig(tmp_path: Path) -> None:
    rig = "secrec"
    keys = RigKeys(rig)
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    peer = zenoh.open(zenoh_config(listen=[endpoint]))
    recorder = Recorder(RecorderOptions(rig, tmp_path, (endpoint,), continuous=True))
    writer = threading.Thread(target=recorder.run, daemon=True)
    writer.start()
    seq = 0

    def publish_ticks(count: int) -> None:
        nonlocal seq
        for _ in range(count // 10):
            batch = [sample(s) for s in range(seq, seq + 10)]
            peer.put(keys.telemetry_batch, msgspec.json.encode(batch))
            seq += 10

    try:
        wait_until(lambda: recorder.status().state == "waiting", what="the recorder")

        # until the recorder hears the rig: its status says the type, the ticks open the file
        def heard() -> bool:
            peer.put(keys.status, msgspec.json.encode(bare_status(seq)))
            publish_ticks(100)
            return recorder.status().samples > 0

        wait_until(heard, what="the continuous session")
        peer.put(keys.security, msgspec.json.encode(WRONG_PIN))
        peer.put(RigKeys("another").security, msgspec.json.encode(UNLOCKED))  # not this rig's
        peer.put(keys.security, b'{"kind": "wrong_pin"}')  # not a SecurityEvent: dropped
        peer.put(keys.security, msgspec.json.encode(UNLOCKED))
        publish_ticks(100)
        last = seq - 1
        wait_until(lambda: _written_up_to(recorder) >= last, what="the last tick")
    finally:
        recorder.stop()
        writer.join(10.0)
        recorder.close()
        peer.close()  # type: ignore[no-untyped-call]
    session = read_session(Path(recorder.status().file))
    assert session.security == [WRONG_PIN, UNLOCKED]


def _written_up_to(recorder: Recorder) -> int:
    newest = recorder._newest
    return -1 if newest is None or newest.last_seq is None else newest.last_seq
