"""A Zenoh party on one host of a network lab (tests/netns_lab.py): a router, or a
server-like session that puts, answers and holds a liveliness token. It runs as its own
process in its namespace, so a test can kill it or cut its link; it tells the test what
it sees as JSON lines on stdout.

Child side: `python -m tests.netns_agent router|rig --config JSON [...]`, where JSON is
the whole Zenoh configuration as key paths and values (never Zenoh's defaults). Events:

    {"event": "ready", "t_s": ...}
    {"event": "transport", "kind": "open" | "close", "whatami": "client", "t_s": ...}
    {"event": "liveliness", "kind": "put" | "delete", "key": "...", "t_s": ...}

`t_s` is CLOCK_MONOTONIC, one clock for every namespace of the machine, so the test
compares it with its own `time.monotonic()`.

Parent side: `Agent` starts one on a lab host and waits for its events.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import queue
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import zenoh

if TYPE_CHECKING:
    from tests.netns_lab import Lab

ALL_KEYS = "lab/**"


@dataclass(frozen=True, slots=True)
class AgentKeys:
    """The keys of one rig agent, `lab/<name>/...`."""

    name: str

    @property
    def tick(self) -> str:
        """Its puts: {"seq": n}, one every `--put-period-s`."""
        return f"lab/{self.name}/tick"

    @property
    def echo(self) -> str:
        """Its queryable: replies {"seq": <its newest>, "query": <the query's payload>}."""
        return f"lab/{self.name}/echo"

    @property
    def alive(self) -> str:
        """Its liveliness token."""
        return f"lab/{self.name}/alive"


def lab_zenoh_config(
    mode: str,
    listen: list[str] | None = None,
    connect: list[str] | None = None,
    extra: dict[str, object] | None = None,
) -> dict[str, object]:
    """A whole Zenoh configuration for a lab party: this mode, these endpoints, no
    scouting, and `extra` (lease, keep-alive, retry) on top."""
    return {
        "mode": mode,
        "listen/endpoints": list(listen or []),
        "connect/endpoints": list(connect or []),
        "scouting/multicast/enabled": False,
        "scouting/gossip/enabled": False,
        **(extra or {}),
    }


def open_session(config_json: dict[str, object]) -> zenoh.Session:
    config = zenoh.Config()
    for key, value in config_json.items():
        config.insert_json5(key, json.dumps(value))
    return zenoh.open(config)


# -- the child ---------------------------------------------------------------------------


class _Reporter:
    """JSON lines on stdout, one writer at a time (Zenoh calls back from its threads)."""

    def __init__(self) -> None:
        self.lock = threading.Lock()

    def __call__(self, event: str, **fields: object) -> None:
        line = json.dumps({"event": event, "t_s": time.monotonic(), **fields})
        with self.lock:
            sys.stdout.write(line + "\n")
            sys.stdout.flush()


def _listen_to_transports(session: zenoh.Session, report: _Reporter) -> object:
    def on_event(event: zenoh.TransportEvent) -> None:
        kind = "open" if event.kind == zenoh.SampleKind.PUT else "close"
        report("transport", kind=kind, whatami=str(event.transport.whatami).lower())

    return session.info.declare_transport_events_listener(on_event)


def _listen_to_liveliness(session: zenoh.Session, report: _Reporter) -> object:
    def on_sample(sample: zenoh.Sample) -> None:
        kind = "put" if sample.kind == zenoh.SampleKind.PUT else "delete"
        report("liveliness", kind=kind, key=str(sample.key_expr))

    return session.liveliness().declare_subscriber(ALL_KEYS, on_sample, history=True)


def run_router(session: zenoh.Session, report: _Reporter, stop: threading.Event) -> None:
    listener = _listen_to_transports(session, report)
    report("ready", zid=str(session.zid()))
    stop.wait()
    del listener


PUT_STALL_REPORTED_S = 0.2
"""A put that takes longer is told (`put_stalled`): with congestion control BLOCK a put
waits while a subscriber's link is stuck, as the server's telemetry would."""


def run_rig(
    session: zenoh.Session,
    report: _Reporter,
    stop: threading.Event,
    keys: AgentKeys,
    put_period_s: float,
    congestion_control: zenoh.CongestionControl,
) -> None:
    """Put a counter, answer queries with it, hold a token, until stopped."""
    seq = [0]

    def on_query(query: zenoh.Query) -> None:
        asked = query.payload.to_bytes().decode() if query.payload is not None else ""
        query.reply(keys.echo, json.dumps({"seq": seq[0], "query": asked}))

    listener = _listen_to_transports(session, report)
    others = _listen_to_liveliness(session, report)
    token = session.liveliness().declare_token(keys.alive)
    queryable = session.declare_queryable(keys.echo, on_query)
    publisher = session.declare_publisher(keys.tick, congestion_control=congestion_control)
    report("ready", zid=str(session.zid()))
    while not stop.wait(put_period_s):
        seq[0] += 1
        started_s = time.monotonic()
        publisher.put(json.dumps({"seq": seq[0]}))
        if (put_s := time.monotonic() - started_s) > PUT_STALL_REPORTED_S:
            report("put_stalled", seq=seq[0], duration_s=put_s)
    del listener, others, token, queryable


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("role", choices=["router", "rig"])
    parser.add_argument("--config", required=True, help="the Zenoh configuration, JSON")
    parser.add_argument("--name", default="rig", help="a rig's keys are lab/<name>/...")
    parser.add_argument("--put-period-s", type=float, default=0.05)
    parser.add_argument("--block", action="store_true", help="put with congestion control BLOCK")
    args = parser.parse_args(argv)
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    report = _Reporter()
    session = open_session(json.loads(args.config))
    try:
        if args.role == "router":
            run_router(session, report, stop)
        else:
            congestion = (
                zenoh.CongestionControl.BLOCK if args.block else zenoh.CongestionControl.DROP
            )
            run_rig(session, report, stop, AgentKeys(args.name), args.put_period_s, congestion)
    finally:
        session.close()  # type: ignore[no-untyped-call]
    return 0


# -- the parent --------------------------------------------------------------------------


@dataclass
class Agent:
    """One agent process on a lab host, and every event it has told so far."""

    process: subprocess.Popen[bytes]
    events: queue.Queue[dict[str, Any]] = field(default_factory=queue.Queue)
    seen: list[dict[str, Any]] = field(default_factory=list)

    @classmethod
    def start(
        cls, lab: Lab, host: str, role: str, config_json: dict[str, object], *extra: str
    ) -> Agent:
        argv = [sys.executable, "-m", "tests.netns_agent", role, "--config"]
        process = lab.run_in(host, [*argv, json.dumps(config_json), *extra], stdout=subprocess.PIPE)
        agent = cls(process)
        threading.Thread(target=agent._pump, daemon=True).start()
        return agent

    def _pump(self) -> None:
        stream = self.process.stdout
        assert stream is not None
        # The lab closes the pipe when it ends the agent, maybe while this reads it.
        with contextlib.suppress(ValueError, OSError), stream:
            for line in stream:
                self.events.put(json.loads(line))

    def wait_event(
        self, predicate: Callable[[dict[str, Any]], bool], timeout_s: float, what: str
    ) -> dict[str, Any]:
        """The first event (since the start) for which `predicate` holds; with `timeout_s`
        0, the first of those told so far."""
        deadline = time.monotonic() + timeout_s
        while True:
            for event in self.told():
                if predicate(event):
                    return event
            if time.monotonic() >= deadline:
                raise AssertionError(f"no {what} in {timeout_s:g} s; the agent told {self.seen}")
            if self.process.poll() is not None and self.events.empty():
                raise AssertionError(
                    f"the agent ended ({self.process.returncode}) before {what}: {self.seen}"
                )
            with contextlib.suppress(queue.Empty):
                self.seen.append(self.events.get(timeout=0.05))

    def wait_ready(self, timeout_s: float = 30.0) -> dict[str, Any]:
        return self.wait_event(lambda e: e["event"] == "ready", timeout_s, "ready")

    def told(self) -> list[dict[str, Any]]:
        """Every event so far, without waiting."""
        while True:
            try:
                self.seen.append(self.events.get_nowait())
            except queue.Empty:
                return list(self.seen)


if __name__ == "__main__":
    sys.exit(main())
