"""The rig as the control PC sees it: a Zenoh session beside the rig's server, on its
loopback, in the control PC's namespace of a network lab (tests/netns_lab.py). It tells
the test every status and event of the rig as they come, so a test that cuts or impairs
the operator's link still sees what the server did meanwhile (the E-STOP arrived, the
deadman fired, the loop kept ticking), over a link that no impairment touches.

Child side: `python -m tests.netns_rig_watch --rig NAME --connect tcp/127.0.0.1:PORT`,
JSON lines on stdout, `t_s` CLOCK_MONOTONIC (one clock for every namespace of the
machine, so the test compares it with its own `time.monotonic()`):

    {"ready": true, "t_s": ...}
    {"status": {...}, "t_s": ...}     every Status (contract/messages.py)
    {"event": {...}, "t_s": ...}      every Event

Parent side: `RigWatch` starts one on a lab host and keeps what it told.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import msgspec

from contract.bus import RigKeys
from contract.messages import Event, Status
from tests.netns_agent import lab_zenoh_config, open_session

if TYPE_CHECKING:
    from tests.netns_lab import Lab

WAIT_S = 60.0
"""How long a wait for the rig's view lasts; never reached when all is well."""


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--rig", required=True)
    parser.add_argument("--connect", required=True, help="the server's loopback endpoint")
    args = parser.parse_args(argv)
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    lock = threading.Lock()

    def tell(what: str, payload: bytes | None) -> None:
        body = True if payload is None else json.loads(payload)
        line = json.dumps({what: body, "t_s": time.monotonic()})
        with lock:
            sys.stdout.write(line + "\n")
            sys.stdout.flush()

    # peer to peer with the server only: no gossip, so no try at the router's TLS link
    session = open_session(lab_zenoh_config("peer", [], [args.connect]))
    keys = RigKeys(args.rig)
    try:
        subscribers = [
            session.declare_subscriber(keys.status, lambda s: tell("status", s.payload.to_bytes())),
            session.declare_subscriber(keys.events, lambda s: tell("event", s.payload.to_bytes())),
        ]
        tell("ready", None)
        stop.wait()
        del subscribers
    finally:
        session.close()  # type: ignore[no-untyped-call]
    return 0


@dataclass
class RigWatch:
    """One watcher process on a lab host, and everything it told so far."""

    process: subprocess.Popen[bytes]
    rig: str
    statuses: list[tuple[float, Status]] = field(default_factory=list)
    events: list[tuple[float, Event]] = field(default_factory=list)
    ready: threading.Event = field(default_factory=threading.Event)
    lock: threading.Lock = field(default_factory=threading.Lock)

    @classmethod
    def start(cls, lab: Lab, host: str, rig: str, endpoint: str) -> RigWatch:
        argv = [sys.executable, "-m", "tests.netns_rig_watch", "--rig", rig, "--connect", endpoint]
        process = lab.run_in(host, argv, stdout=subprocess.PIPE)
        watch = cls(process, rig)
        threading.Thread(target=watch._pump, daemon=True).start()
        return watch

    def _pump(self) -> None:
        stream = self.process.stdout
        assert stream is not None
        # The lab closes the pipe when it ends the watcher, maybe while this reads it.
        with contextlib.suppress(ValueError, OSError), stream:
            for line in stream:
                told = json.loads(line)
                at_s = float(told["t_s"])
                with self.lock:
                    if "status" in told:
                        status = msgspec.convert(told["status"], Status)
                        self.statuses.append((at_s, status))
                    elif "event" in told:
                        self.events.append((at_s, msgspec.convert(told["event"], Event)))
                    else:
                        self.ready.set()

    def statuses_since(self, since_s: float, until_s: float = float("inf")) -> list[Status]:
        with self.lock:
            return [status for at_s, status in self.statuses if since_s < at_s <= until_s]

    def events_since(self, since_s: float) -> list[Event]:
        with self.lock:
            return [event for at_s, event in self.events if at_s > since_s]

    def latest(self) -> Status | None:
        with self.lock:
            return self.statuses[-1][1] if self.statuses else None

    def wait_status(
        self,
        predicate: Callable[[Status], bool],
        what: str,
        since_s: float = 0.0,
        timeout_s: float = WAIT_S,
    ) -> tuple[float, Status]:
        """The first status since `since_s` for which `predicate` holds, and when it came."""
        deadline = time.monotonic() + timeout_s
        while True:
            with self.lock:
                found = [(t, s) for t, s in self.statuses if t > since_s and predicate(s)]
            if found:
                return found[0]
            if self.process.poll() is not None:
                raise AssertionError(f"the watcher of {self.rig} ended before {what}")
            if time.monotonic() > deadline:
                newest = self.latest()
                seen = "none" if newest is None else f"{newest.state} {newest.faults}"
                waited = f"{timeout_s:.1f} s"
                raise AssertionError(f"{self.rig}: no {what} within {waited}; newest {seen}")
            time.sleep(0.05)

    def wait_state(
        self, state: str, since_s: float = 0.0, timeout_s: float = WAIT_S
    ) -> tuple[float, Status]:
        return self.wait_status(lambda s: s.state == state, f"state {state}", since_s, timeout_s)


if __name__ == "__main__":
    sys.exit(main())
