"""The bus across machines and a bad network, in a lab of network namespaces
(tests/netns_lab.py): what biartic relies on when a lab's network fails.

A rig-like session (tests/netns_agent.py: puts a counter, answers queries, holds a
liveliness token) runs in namespace `rig` (A), a Zenoh router in namespace `router` (B),
and the operator's client in this test process, in the root namespace (C, the operator's
machine). A and C reach only B: the router carries everything. Every session is built
with contract.bus.link_resilience_json(), the settings these tests are about: a silent
link is closed within its 2 s lease and the tokens behind it are withdrawn, the client
reconnects by itself when the network comes back, and loss or delay alone closes
nothing. Skipped without root (network namespaces need it).
"""

from __future__ import annotations

import itertools
import json
import signal
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from types import TracebackType
from typing import Any

import pytest
import zenoh

from contract.bus import link_resilience_json
from tests.netns_agent import Agent, AgentKeys, lab_zenoh_config, open_session
from tests.netns_lab import ROOT, Lab, lab_fixture

PARTITION_S = 5.0
DEADLINE_S = 30.0
"""How long a test waits for an outcome; never reached when all is well."""
QUERIES = 20
PORT = 7447
RIG = AgentKeys("rig")
_OPERATORS = itertools.count()
"""Each operator's token is its own: one test's closed session is not the next one's."""

lab = lab_fixture(["rig", "router"], [("rig", "router"), (ROOT, "router")])


@dataclass
class Bus:
    """The lab with its router and its rig running."""

    lab: Lab
    rig: Agent = field(init=False)
    router: Agent = field(init=False)
    router_zid: str = field(init=False)

    @property
    def router_listen(self) -> list[str]:
        return [
            f"tcp/{self.lab.address('router', 'rig')}:{PORT}",
            f"tcp/{self.lab.address('router', ROOT)}:{PORT}",
        ]

    @property
    def operator_endpoint(self) -> str:
        return self.router_listen[1]

    @property
    def operator_devs(self) -> tuple[str, str]:
        """Both ends of the operator's link: this machine's, the router's."""
        return self.lab.dev(ROOT, "router"), self.lab.dev("router", ROOT)

    def start_router(self) -> None:
        config = lab_zenoh_config("router", self.router_listen, [], link_resilience_json())
        self.router = Agent.start(self.lab, "router", "router", config)
        self.router_zid = str(self.router.wait_ready()["zid"])

    def start_rig(self, keys: AgentKeys) -> Agent:
        config = lab_zenoh_config("client", [], [self.router_listen[0]], link_resilience_json())
        agent = Agent.start(self.lab, "rig", "rig", config, "--name", keys.name)
        agent.wait_ready()
        return agent


@pytest.fixture(scope="module")
def bus(lab: Lab) -> Bus:
    """The router and the rig, ended by the lab when it closes."""
    bus = Bus(lab)
    bus.start_router()
    bus.rig = bus.start_rig(RIG)
    return bus


@dataclass
class Operator:
    """The operator's session in this process: what it received, as it came."""

    session: zenoh.Session
    name: str
    ticks: list[tuple[float, int]] = field(default_factory=list)
    transports: list[tuple[float, str]] = field(default_factory=list)
    liveliness: list[tuple[float, str, str]] = field(default_factory=list)
    lock: threading.Lock = field(default_factory=threading.Lock)
    handles: list[object] = field(default_factory=list)

    @classmethod
    def open(cls, bus: Bus, mode: str) -> Operator:
        config = lab_zenoh_config(mode, [], [bus.operator_endpoint], link_resilience_json())
        operator = cls(open_session(config), f"operator-{mode}-{next(_OPERATORS)}")
        operator.listen()
        return operator

    def listen(self) -> None:
        def on_tick(sample: zenoh.Sample) -> None:
            seq = int(json.loads(sample.payload.to_bytes())["seq"])
            with self.lock:
                self.ticks.append((time.monotonic(), seq))

        def on_transport(event: zenoh.TransportEvent) -> None:
            kind = "open" if event.kind == zenoh.SampleKind.PUT else "close"
            with self.lock:
                self.transports.append((time.monotonic(), kind))

        def on_token(sample: zenoh.Sample) -> None:
            kind = "put" if sample.kind == zenoh.SampleKind.PUT else "delete"
            with self.lock:
                self.liveliness.append((time.monotonic(), kind, str(sample.key_expr)))

        session = self.session
        self.handles = [
            session.declare_subscriber(RIG.tick, on_tick),
            session.info.declare_transport_events_listener(on_transport),
            session.liveliness().declare_subscriber("lab/*/alive", on_token, history=True),
            session.liveliness().declare_token(AgentKeys(self.name).alive),
        ]

    def __enter__(self) -> Operator:
        return self

    def __exit__(
        self,
        kind: type[BaseException] | None,
        error: BaseException | None,
        traceback: TracebackType | None,
    ) -> None:
        self.handles.clear()
        self.session.close()  # type: ignore[no-untyped-call]

    def ticks_after(self, since_s: float) -> list[int]:
        with self.lock:
            return [seq for at_s, seq in self.ticks if at_s > since_s]

    def token_events(self, key: str) -> list[tuple[float, str]]:
        with self.lock:
            return [(at_s, kind) for at_s, kind, seen in self.liveliness if seen == key]

    def timeline(self, since_s: float, *others: Agent) -> str:
        """What this session and `others` saw since `since_s`, for a failure's message."""
        with self.lock:
            mine = [(at_s, f"transport {kind}") for at_s, kind in self.transports]
            mine += [(at_s, f"token {kind} {key}") for at_s, kind, key in self.liveliness]
            if self.ticks:
                mine.append((self.ticks[-1][0], f"newest tick {self.ticks[-1][1]}"))
        lines = [f"{at_s - since_s:+.2f} s operator: {what}" for at_s, what in sorted(mine)]
        for agent in others:
            for event in agent.told():
                if event["event"] in {"transport", "liveliness"}:
                    told = " ".join(str(v) for k, v in event.items() if k not in {"t_s", "event"})
                    lines.append(f"{event['t_s'] - since_s:+.2f} s agent: {event['event']} {told}")
        return "; ".join(lines)

    def ask(self, key: str, question: str) -> list[dict[str, Any]]:
        """Every good reply to one query."""
        replies = self.session.get(key, payload=question, timeout=DEADLINE_S)
        return [json.loads(r.ok.payload.to_bytes()) for r in replies if r.ok is not None]


def wait_for(
    predicate: Callable[[], object], what: str, explain: Callable[[], str] = lambda: ""
) -> None:
    deadline = time.monotonic() + DEADLINE_S
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError(f"{what}: not within {DEADLINE_S:g} s. {explain()}")
        time.sleep(0.02)


def is_token(event: dict[str, Any], key: str, kind: str) -> bool:
    return bool(event["event"] == "liveliness" and event["key"] == key and event["kind"] == kind)


def test_a_put_from_the_rig_reaches_the_operator_through_the_router(bus: Bus) -> None:
    with Operator.open(bus, "client") as operator:
        wait_for(lambda: len(operator.ticks_after(0.0)) >= 5, "five puts from the rig")
        seqs = operator.ticks_after(0.0)
        assert seqs == list(range(seqs[0], seqs[0] + len(seqs)))
        # The rig is not this machine's neighbour: only the router is.
        assert [str(zid) for zid in operator.session.info.routers_zid()] == [bus.router_zid]
        assert operator.session.info.peers_zid() == []


@pytest.mark.parametrize("mode", ["client", "peer"])
def test_b_puts_flow_again_after_a_partition_without_reopening_the_session(
    bus: Bus, mode: str
) -> None:
    """A 5 s partition of the operator's link is noticed on both sides while it lasts
    (the link closed, the other side's token withdrawn), and when it heals the same
    session is back by itself: the rig's puts arrive again, both tokens are back."""
    operator_dev, _ = bus.operator_devs
    with Operator.open(bus, mode) as operator:
        mine = AgentKeys(operator.name).alive
        wait_for(lambda: operator.ticks_after(0.0), "a put from the rig")
        bus.rig.wait_event(lambda e: is_token(e, mine, "put"), DEADLINE_S, f"{mine} at the rig")

        partitioned_s = time.monotonic()
        bus.lab.partition(operator_dev)
        try:
            time.sleep(PARTITION_S)
        finally:
            healed_s = time.monotonic()
            bus.lab.heal(operator_dev)

        def story() -> str:
            return f"healed at {healed_s - partitioned_s:+.2f} s: " + operator.timeline(
                partitioned_s, bus.rig
            )

        closed = [at_s for at_s, kind in operator.transports if kind == "close"]
        assert closed, f"the operator never noticed its link was gone; {story()}"
        assert partitioned_s < closed[0] < healed_s, story()
        withdrawn = [at_s for at_s, kind in operator.token_events(RIG.alive) if kind == "delete"]
        assert withdrawn, story()
        assert partitioned_s < withdrawn[0] < healed_s, story()
        gone = bus.rig.wait_event(lambda e: is_token(e, mine, "delete"), 0.0, f"{mine} gone")
        assert partitioned_s < gone["t_s"] < healed_s, story()

        wait_for(lambda: operator.ticks_after(healed_s), "a put after the heal", story)
        after = operator.ticks_after(healed_s)
        assert after == sorted(after), story()
        assert not operator.session.is_closed()
        wait_for(
            lambda: any(s > healed_s and k == "put" for s, k in operator.token_events(RIG.alive)),
            "the rig's token back at the operator",
            story,
        )
        wait_for(
            lambda: any(is_token(e, mine, "put") and e["t_s"] > healed_s for e in bus.rig.told()),
            f"{mine} back at the rig",
            story,
        )


@pytest.mark.parametrize("netem", ["loss 10%", "delay 100ms 20ms"])
def test_c_queries_and_puts_get_through_a_bad_link(bus: Bus, netem: str) -> None:
    """With loss or delay on both directions of the operator's link, every query to the
    rig is answered, every put arrives in order, and the link is never torn down."""
    with Operator.open(bus, "client") as operator:
        wait_for(lambda: operator.ticks_after(0.0), "a put from the rig")
        impaired_s = time.monotonic()
        for dev in bus.operator_devs:
            bus.lab.netem(dev, netem)
        try:
            for index in range(QUERIES):
                question = f"question {index} under {netem}"
                replies = operator.ask(RIG.echo, question)
                assert [reply["query"] for reply in replies] == [question]
            wait_for(lambda: len(operator.ticks_after(impaired_s)) >= 20, "puts under " + netem)
        finally:
            for dev in bus.operator_devs:
                bus.lab.netem_clear(dev)
        seqs = operator.ticks_after(impaired_s)
        assert seqs == list(range(seqs[0], seqs[0] + len(seqs))), "a put was lost or reordered"
        assert [kind for _, kind in operator.transports if kind == "close"] == []


def test_d_a_killed_rig_s_token_is_withdrawn_at_the_operator(bus: Bus) -> None:
    doomed = AgentKeys("doomed")
    process = bus.start_rig(doomed)
    with Operator.open(bus, "client") as operator:
        wait_for(
            lambda: [k for _, k in operator.token_events(doomed.alive)] == ["put"],
            "the doomed rig's token at the operator",
        )
        process.process.send_signal(signal.SIGKILL)
        process.process.wait()
        wait_for(
            lambda: [k for _, k in operator.token_events(doomed.alive)] == ["put", "delete"],
            "the killed rig's token withdrawn",
        )
        replies = list(operator.session.liveliness().get(doomed.alive, timeout=2.0))
        assert [r for r in replies if r.ok is not None] == []
        # The other rig, on the same router, is untouched.
        assert [k for _, k in operator.token_events(RIG.alive)] == ["put"]


def test_e_sessions_reconnect_by_themselves_to_a_restarted_router(bus: Bus) -> None:
    """The router killed and started again: the operator's session and the rig's find
    it by themselves, unopened, and the rig's puts reach the operator again."""
    with Operator.open(bus, "client") as operator:
        wait_for(lambda: operator.ticks_after(0.0), "a put from the rig")
        killed_s = time.monotonic()
        bus.router.process.send_signal(signal.SIGKILL)
        bus.router.process.wait()
        wait_for(
            lambda: any(at_s > killed_s and k == "close" for at_s, k in operator.transports),
            "the operator's link to the killed router closed",
        )
        bus.start_router()
        restarted_s = time.monotonic()
        wait_for(
            lambda: operator.ticks_after(restarted_s),
            "a put from the rig through the restarted router",
            lambda: operator.timeline(killed_s, bus.rig),
        )
        assert [str(zid) for zid in operator.session.info.routers_zid()] == [bus.router_zid]
        assert not operator.session.is_closed()
