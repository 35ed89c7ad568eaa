"""BENCHMARKS.md §13: the server's loop with many viewers: 10 browsers on one console and
3 more console processes, against the server alone and the machine's own floor.

`python -m bench.viewers [--seconds S]` runs, one after the other, never two at once:

1. the machine's floor (bench/machine_floor.py): the loop's clock with no work, as long
   as each window;
2. quiet: `biartic server --sim` alone, this process its only client (the statuses);
3. browsers: four `biartic console` processes on the rig, ten headless Chromium pages
   (one browser, a context each) on the first and one on each of the others;
4. sockets: the same four consoles and thirteen viser websocket clients in this process
   that read every frame and draw nothing, as browsers on other machines would.

In 3 and 4 a first server brings the consoles and the pages up (the pages load, the
consoles build every page's controls from its status), then it stops and the measured
server starts on the same endpoint: every tick in its statistics ran with the viewers
settled there. Once the consoles' heartbeats count four and every browser shows the idle
rig: `start`, then the window. The lateness figures are the last status's
`loop_since_start` (as bench/server_loop.py takes them: 1 us histogram bins from the
loop's first tick); the window's overruns are the difference of two statuses' counts.
The section replaces its previous one in BENCHMARKS.md.
Dataflow position: outside the rig, where the lab's consoles and browsers are.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from contextlib import ExitStack, contextmanager
from dataclasses import dataclass
from enum import Enum
from functools import partial
from pathlib import Path

from playwright.sync_api import Page, ViewportSize, sync_playwright

from bench import bus_processes as bp
from bench.can_cycle import ROOT
from bench.machine_floor import FloorReport
from bench.machine_floor import measure as measure_floor
from bench.sections import write_section
from bench.server_loop import free_port
from bench.telemetry_watch import StatusWatch
from contract.messages import LoopTiming

RIG = "benchviewers"
WINDOW_S = 60.0
QUICK_WINDOW_S = 10.0
BROWSER_PAGES = 10
OTHER_CONSOLES = 3
SETTLE_S = 2.0
"""After `start`, before the window opens."""
PAGE_TIMEOUT_MS = 180_000
"""Thirteen pages load at once on two CPUs, each drawing the leg in software WebGL."""
VIEWPORT: ViewportSize = {"width": 1000, "height": 700}
CPU_GROUPS = ("server", "consoles", "browser", "bench")
"""The server and its loop process; the four consoles; Playwright's driver and Chromium;
this process (the bus client, the websocket clients, Playwright's client)."""


class Viewers(Enum):
    NONE = "quiet"
    BROWSERS = "browsers"
    SOCKETS = "sockets"


@dataclass(frozen=True, slots=True)
class Run:
    viewers: Viewers
    since_start: LoopTiming
    """The last status's: every tick from the loop's first, the viewers there throughout."""
    before_start_s: float
    """From the measured server's launch to `start`."""
    window_s: float
    window_ticks: int
    window_overruns: int
    worst_second: LoopTiming
    """The `loop_last_second` of the window's status that woke latest."""
    consoles: int
    """The server's count of operator consoles in the last status."""
    state: str
    telemetry_dropped: int
    cpu: bp.CpuUse
    realtime: dict[str, str]
    exits: tuple[str, ...]
    """Consoles that ended during the run, each with its last error line."""
    pages_dropped: int
    """Websocket clients whose console closed them before the end."""


@dataclass(frozen=True, slots=True)
class ViewersBench:
    window_s: float
    floor: FloorReport
    runs: tuple[Run, ...]
    elapsed_s: float


@dataclass
class _Viewing:
    """The consoles of one run and what looks at them."""

    stack: ExitStack
    ports: list[int]
    consoles: list[subprocess.Popen[bytes]]
    logs: list[Path]
    pages: list[Page]
    sockets: list[bp.PageSocket]

    def pause(self, seconds: float) -> None:
        """Wait; inside Playwright when there are pages, which keeps its events flowing."""
        if self.pages:
            self.pages[0].wait_for_timeout(seconds * 1000.0)
        else:
            time.sleep(seconds)

    def open_browsers(self) -> None:
        """Ten Chromium pages on the first console, one on each other; until every page
        shows the controls, which the console builds from the server's status."""
        chromium = shutil.which("chromium")
        if chromium is None:
            raise RuntimeError("no `chromium` on PATH")
        playwright = self.stack.enter_context(sync_playwright())
        browser = playwright.chromium.launch(
            executable_path=chromium, args=["--no-sandbox", "--use-gl=swiftshader"]
        )
        self.stack.callback(browser.close)
        for port in self._targets():
            page = browser.new_page(viewport=VIEWPORT)
            page.goto(f"http://127.0.0.1:{port}", wait_until="commit")
            self.pages.append(page)
        for page in self.pages:
            page.get_by_text("Allocation κ").first.wait_for(timeout=PAGE_TIMEOUT_MS)

    def open_sockets(self) -> None:
        for port in self._targets():
            socket = bp.PageSocket(port)
            self.stack.callback(socket.close)
            self.sockets.append(socket)
        bp.wait_for(lambda: all(s.frame_count for s in self.sockets), "frames on every page")

    def _targets(self) -> list[int]:
        return [self.ports[0]] * BROWSER_PAGES + self.ports[1:]

    def wait_following(self, server: bp.ServerRun) -> None:
        """Until the server counts every console and every browser shows the idle rig."""
        if self.consoles:
            heard = f"{len(self.consoles)} consoles' heartbeats"
            bp.wait_for(lambda: server.latest().consoles == len(self.consoles), heard)
        for page in self.pages:
            page.locator('[data-state="STOPPED"]').wait_for(timeout=PAGE_TIMEOUT_MS)

    def exits(self) -> tuple[str, ...]:
        ended = []
        for process, log in zip(self.consoles, self.logs, strict=True):
            if process.poll() is not None:
                errors = [line for line in bp.tail(log, 40).splitlines() if "Error" in line]
                last = errors[-1].strip() if errors else "no error printed"
                ended.append(f"{log.stem} exited with {process.returncode}: `{last}`")
        return tuple(ended)


@contextmanager
def _consoles(viewers: Viewers, bus: bp.Bus, folder: Path) -> Iterator[_Viewing]:
    """The run's consoles (none when quiet), up and serving their page; stopped after."""
    with ExitStack() as stack:
        count = 0 if viewers is Viewers.NONE else 1 + OTHER_CONSOLES
        viewing = _Viewing(stack, [free_port() for _ in range(count)], [], [], [], [])
        for index, port in enumerate(viewing.ports):
            log = folder / f"console-{index}.log"
            process = bp.launch(bp.console_argv(RIG, bus, port), log)
            stack.callback(bp.stop, process)
            viewing.consoles.append(process)
            viewing.logs.append(log)
        for port, process in zip(viewing.ports, viewing.consoles, strict=True):
            bp.wait_for(partial(bp.port_open, port), "console page", [process])
        yield viewing


def _window_worst(statuses: StatusWatch, start_ns: int) -> LoopTiming:
    timed = [s.loop_last_second for t, s in statuses.history if t >= start_ns]
    return max(timed, key=lambda timing: timing.lateness_max_us)


def _run(viewers: Viewers, window_s: float, say: Callable[[str], None]) -> Run:
    """One run. With viewers, a first server brings the consoles and the pages up (the
    pages load, the consoles build every page's controls); then it stops and a second
    server comes on the same endpoint, so that the loop measured starts with the viewers
    settled, as the quiet one starts alone. The consoles reconnect by themselves."""
    say(f"viewers: {viewers.value}; the window {window_s:g} s")
    bus = bp.direct_bus()
    with (
        tempfile.TemporaryDirectory(prefix="bench-viewers-") as name,
        _consoles(viewers, bus, Path(name)) as viewing,
    ):
        folder = Path(name)
        if viewers is not Viewers.NONE:
            with bp.running_server(RIG, bus, folder / "first-server.log") as first:
                viewing.wait_following(first)
                if viewers is Viewers.BROWSERS:
                    viewing.open_browsers()
                else:
                    viewing.open_sockets()
        with bp.running_server(RIG, bus, folder / "server.log") as server:
            viewing.wait_following(server)
            return _watch(viewers, viewing, server, window_s)


def _watch(viewers: Viewers, viewing: _Viewing, server: bp.ServerRun, window_s: float) -> Run:
    start_ns = time.monotonic_ns()
    server.command("start")
    viewing.pause(SETTLE_S)
    statuses = server.statuses
    first = statuses.wait_after(statuses.received, 5.0)
    if first is None:
        raise RuntimeError("no status after `start`")
    loop = bp.tree(server.process.pid)
    consoles = [process.pid for process in viewing.consoles]
    groups = {
        "server": loop,
        "consoles": consoles,
        "browser": bp.others_of([*loop, *consoles]),
        "bench": [os.getpid()],
    }
    watch = bp.CpuWatch(groups)
    end_ns = watch.start_ns + round(window_s * 1e9)
    while (left_ns := end_ns - time.monotonic_ns()) > 0 and server.process.poll() is None:
        viewing.pause(min(1.0, left_ns * 1e-9))
    cpu = watch.end()
    last = statuses.wait_after(statuses.received, 5.0)
    if last is None:
        raise RuntimeError(f"no status after the window; the server's log:\n{bp.tail(server.log)}")
    return Run(
        viewers=viewers,
        since_start=last.loop_since_start,
        before_start_s=(start_ns - server.launched_ns) * 1e-9,
        window_s=cpu.duration_s,
        window_ticks=last.loop_since_start.ticks - first.loop_since_start.ticks,
        window_overruns=last.loop_since_start.overruns - first.loop_since_start.overruns,
        worst_second=_window_worst(statuses, watch.start_ns),
        consoles=last.consoles,
        state=last.state,
        telemetry_dropped=last.telemetry_dropped,
        cpu=cpu,
        realtime=dict(last.realtime),
        exits=viewing.exits(),
        pages_dropped=sum(socket.closed_early for socket in viewing.sockets),
    )


def measure(window_s: float = WINDOW_S, say: Callable[[str], None] = print) -> ViewersBench:
    started_s = time.monotonic()
    say(f"viewers: the machine's floor, {window_s:g} s")
    floor = measure_floor(window_s, idle_poll=True).report
    runs = tuple(_run(viewers, window_s, say) for viewers in Viewers)
    return ViewersBench(window_s, floor, runs, time.monotonic() - started_s)


def _say(message: str) -> None:
    print(f"bench: {message}", file=sys.stderr, flush=True)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench.viewers", description=__doc__)
    parser.add_argument(
        "--seconds",
        type=float,
        default=WINDOW_S,
        help=f"each window, and the floor's run (default {WINDOW_S:g})",
    )
    args = parser.parse_args(argv)
    if not args.seconds > 0.0:
        parser.error("--seconds must be positive")
    from bench.report_viewers import viewers_lines  # noqa: PLC0415 (it imports this module)

    write_section(ROOT / "BENCHMARKS.md", viewers_lines(measure(args.seconds, _say)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
