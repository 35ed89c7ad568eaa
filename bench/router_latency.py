"""BENCHMARKS.md §14: telemetry latency and the console's tick-to-plot delay, direct peer
links against every process a Zenoh client of a router, on loopback.

`python -m bench.router_latency [--seconds S]` runs twice, one after the other:

- direct: `biartic server --sim` a peer listening on loopback, `biartic console` and
  this process peers connected to it, as on one machine today;
- router: `biartic router --listen tcp/127.0.0.1:<port>` (no TLS, no access control),
  and the server, the console and this process each a Zenoh client of it and nothing
  else (`mode: "client"`, through the same JSON5 file given with `--zenoh-config`).

In each, the rig is started and watched for S seconds. Telemetry latency is what
bench/telemetry_watch.py measures (bench/server_loop.py's): a sample's
`tick_monotonic_ns` to this process's subscriber callback on `telemetry`. Tick-to-plot
is bench/console_cost.py's measure, read by a viser websocket client in this process in
place of Chromium (`bus_processes.PageSocket`): each plot update's newest `t_s`, mapped
to its tick's `tick_monotonic_ns` through the same subscription, to the time this
process's reader got the frame; split at the frame's `timestampSec` (the console packed
it). The section replaces its previous one in BENCHMARKS.md.
Dataflow position: outside the rig, where a lab's clients are.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from collections.abc import Callable
from contextlib import ExitStack
from dataclasses import dataclass
from enum import Enum
from functools import partial
from pathlib import Path

import zenoh

from bench import bus_processes as bp
from bench.can_cycle import ROOT
from bench.console_cost import FrameLog, PageTraffic, TickTimes, summarise
from bench.sections import write_section
from bench.server_loop import LATENCY_LIMIT_NS, free_port
from bench.stats import Percentiles
from bench.telemetry_watch import TelemetryWatch

RIG = "benchrouter"
WINDOW_S = 60.0
QUICK_WINDOW_S = 10.0
SETTLE_S = 2.0
"""After `start`, before the window opens: the controllers settle, the plots fill."""


class Topology(Enum):
    DIRECT = "direct"
    ROUTER = "router"


@dataclass(frozen=True, slots=True)
class Link:
    topology: Topology
    window_s: float
    telemetry_every: Percentiles
    """Tick to this subscriber, every sample of the payloads in the window."""
    telemetry_newest: Percentiles
    """The same for the newest sample of each payload."""
    samples: int
    payloads: int
    seq_gaps: int
    missing_ticks: int
    page: PageTraffic
    """What the console sent this process's page in the window, and how late."""
    cpu: bp.CpuUse
    state: str
    telemetry_dropped: int


@dataclass(frozen=True, slots=True)
class RouterLatency:
    window_s: float
    links: tuple[Link, ...]
    elapsed_s: float


class _Telemetry:
    """One subscriber callback for both uses, so neither waits behind the other's."""

    def __init__(self) -> None:
        self.watch = TelemetryWatch()
        self.ticks = TickTimes()

    def on_sample(self, sample: zenoh.Sample) -> None:
        self.watch.on_sample(sample)  # stamps its arrival first
        self.ticks.on_sample(sample)


def _router(stack: ExitStack, bus: bp.Bus, folder: Path) -> list[int]:
    router = bp.launch(bp.router_argv(bus), folder / "router.log")
    stack.callback(bp.stop, router)
    port = bp.endpoint_port(bus.endpoint)
    bp.wait_for(partial(bp.port_open, port), "router listening", [router])
    return [router.pid]


def _run(topology: Topology, window_s: float, say: Callable[[str], None]) -> Link:
    say(f"router latency: {topology.value}, {window_s:g} s")
    with tempfile.TemporaryDirectory(prefix="bench-router-") as name, ExitStack() as stack:
        folder = Path(name)
        direct = topology is Topology.DIRECT
        bus = bp.direct_bus() if direct else bp.router_bus(folder)
        router = [] if direct else _router(stack, bus, folder)
        http_port = free_port()
        console = bp.launch(bp.console_argv(RIG, bus, http_port), folder / "console.log")
        stack.callback(bp.stop, console)
        server = stack.enter_context(bp.running_server(RIG, bus, folder / "server.log"))
        telemetry = _Telemetry()
        subscriber = server.session.declare_subscriber(server.keys.telemetry, telemetry.on_sample)
        stack.callback(subscriber.undeclare)
        bp.wait_for(partial(bp.port_open, http_port), "console page", [console])
        bp.wait_for(lambda: server.latest().consoles == 1, "the console's heartbeat", [console])
        page = bp.PageSocket(http_port, keep=True)
        stack.callback(page.close)
        server.command("start")
        time.sleep(SETTLE_S)
        groups = {
            "server": bp.tree(server.process.pid),
            "console": [console.pid],
            "router": router,
            "bench": [os.getpid()],
        }
        watch = bp.CpuWatch(groups)
        telemetry.watch.open_window(watch.start_ns)
        time.sleep(window_s)
        telemetry.watch.close_window()
        cpu = watch.end()
        end_ns = time.monotonic_ns()
        time.sleep(0.5)  # the window's last frames' ticks are in the map by now
        frames = FrameLog()
        frames.frames = list(page.frames)
        traffic = summarise(frames, watch.start_ns, end_ns, dict(telemetry.ticks.ticks))
        last = server.latest()
        w = telemetry.watch
        return Link(
            topology=topology,
            window_s=cpu.duration_s,
            telemetry_every=Percentiles.of_ns(w.every_ns, LATENCY_LIMIT_NS),
            telemetry_newest=Percentiles.of_ns(w.newest_ns, LATENCY_LIMIT_NS),
            samples=w.samples,
            payloads=w.payloads,
            seq_gaps=w.seq.gaps,
            missing_ticks=w.seq.missing,
            page=traffic,
            cpu=cpu,
            state=last.state,
            telemetry_dropped=last.telemetry_dropped,
        )


def measure(window_s: float = WINDOW_S, say: Callable[[str], None] = print) -> RouterLatency:
    started_s = time.monotonic()
    links = tuple(_run(topology, window_s, say) for topology in Topology)
    return RouterLatency(window_s, links, time.monotonic() - started_s)


# the section -----------------------------------------------------------------------------

HEADING = "## 14. Across a Zenoh router: telemetry latency and the console's tick-to-plot delay"
_NAMES = {
    Topology.DIRECT: "direct: server a peer on loopback, clients peers of it",
    Topology.ROUTER: "router: `biartic router` on loopback, every process its client",
}


def _ms(p: Percentiles | None) -> str:
    if p is None:
        return "- | - | - | -"
    return f"{p.p50_us / 1e3:.1f} | {p.p99_us / 1e3:.1f} | {p.max_us / 1e3:.1f} | {p.count:,}"


def _us(p: Percentiles) -> str:
    return (
        f"{p.p50_us:.1f} | {p.p99_us:.1f} | {p.p999_us:.1f} | {p.max_us:.1f} | {p.mean_us:.1f} | "
        f"{p.count:,}"
    )


def router_lines(r: RouterLatency) -> list[str]:
    direct, routed = r.links
    lines = [
        HEADING,
        "",
        f"`python -m bench.router_latency` ({r.elapsed_s / 60:.0f} min). Twice, one after "
        f"the other, the rig started and watched for {r.window_s:g} s: `biartic server "
        "--sim`, one `biartic console` and this process (a bus client and a viser "
        "websocket page) connected directly, as peers of the server on loopback; then the "
        'same three each a Zenoh client (`mode: "client"`, `--zenoh-config` of one JSON5 '
        "file, no listener, no scouting) of `biartic router` on loopback, which forwards "
        "every message. No TLS and no access control in either.",
        "",
        "Telemetry latency, µs: a sample's `tick_monotonic_ns` (when its tick woke) to this "
        "process's callback on `biartic/<rig>/telemetry` (bench/telemetry_watch.py):",
        "",
        "| link | samples | p50 | p99 | p99.9 | max | mean | count |",
        "| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    for link in r.links:
        lines.append(f"| {_NAMES[link.topology]} | every | {_us(link.telemetry_every)} |")
        lines.append(f"| | newest of each payload | {_us(link.telemetry_newest)} |")
    lines += [
        "",
        "The console's tick-to-plot delay, ms: each plot update's newest point, from its "
        "tick to this process's websocket reader getting the frame (what bench/console_cost"
        ".py measures with Chromium, here without the browser's relay), and to the frame "
        "packed in the console (`timestampSec`; before it the bus, the wait for the next "
        "redraw at 8 per second, viser's message window):",
        "",
        "| link | to the page: p50 | p99 | max | updates | to the frame packed: p50 | p99 | "
        "max | updates |",
        "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    for link in r.links:
        lines.append(
            f"| {link.topology.value} | {_ms(link.page.delay)} | {_ms(link.page.to_send)} |"
        )
    lines += ["", *_summary(direct, routed), "", *_cpu(r.links)]
    return lines


def _summary(direct: Link, routed: Link) -> list[str]:
    d, q = direct.telemetry_every, routed.telemetry_every
    lines = [
        f"Through the router the telemetry's p50 is {q.p50_us - d.p50_us:+.1f} µs and its "
        f"p99 {q.p99_us - d.p99_us:+.1f} µs from the direct link's."
    ]
    dp, rp = direct.page.delay, routed.page.delay
    if dp is not None and rp is not None:
        lines[0] += (
            f" The console's tick-to-plot p50 is {rp.p50_us / 1e3 - dp.p50_us / 1e3:+.1f} ms "
            f"and its p99 {rp.p99_us / 1e3 - dp.p99_us / 1e3:+.1f} ms from the direct one's."
        )
    for link in (direct, routed):
        lines.append(
            f"- {link.topology.value}: {link.samples:,} samples in {link.payloads:,} payloads, "
            f"{link.seq_gaps} seq gaps ({link.missing_ticks} ticks missing), the publisher "
            f"dropped {link.telemetry_dropped}; {link.page.plot_updates} plot updates "
            f"({link.page.unmatched_updates} without a tick heard), "
            f"{link.page.bytes_per_s / 1e3:.1f} kB/s to the page; the rig ended `{link.state}`."
        )
    return lines


def _cpu(links: tuple[Link, ...]) -> list[str]:
    lines = [
        "CPU in the windows, % of one core (utime + stime from /proc/<pid>/stat per wall "
        "second); other CPU is the machine's outside this run's processes:",
        "",
        "| link | server (and its loop process) | console | router | this process | "
        "other CPU, s | steal, s | 1-minute load, start → end |",
        "| --- | ---: | ---: | ---: | ---: | ---: | ---: | --- |",
    ]
    for link in links:
        c = link.cpu
        p = c.percent
        lines.append(
            f"| {link.topology.value} | {p['server']:.1f} | {p['console']:.1f} | "
            f"{p['router']:.1f} | {p['bench']:.1f} | {c.other_cpu_s:.1f} | {c.steal_s:.1f} | "
            f"{c.load_average[0]:.2f} → {c.load_average[1]:.2f} |"
        )
    return lines


def _say(message: str) -> None:
    print(f"bench: {message}", file=sys.stderr, flush=True)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench.router_latency", description=__doc__)
    parser.add_argument(
        "--seconds", type=float, default=WINDOW_S, help=f"each window (default {WINDOW_S:g})"
    )
    args = parser.parse_args(argv)
    if not args.seconds > 0.0:
        parser.error("--seconds must be positive")
    write_section(ROOT / "BENCHMARKS.md", router_lines(measure(args.seconds, _say)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
