"""The operator console's own cost: its CPU, its bytes to one browser, tick-to-plot delay.

A real `biartic up` (server and console as child processes) with the rig running and one
headless Chromium on the console page (Playwright). This process is a bus client of the
server, subscribed to telemetry, and hears every websocket frame the page receives:

- CPU: utime + stime of the console process (/proc/<pid>/stat, all its threads) over
  the window, per wall second; once with no browser, once with the page open;
- bytes: the payload length of every frame the page received in the window (not the
  websocket or TCP framing), split by the kind of viser message in it (`FrameReader`);
- delay: each plot update's newest tick time t_s, mapped to that tick's
  `tick_monotonic_ns` through the telemetry, to `time.monotonic_ns()` when this process
  got Playwright's `framereceived` event; split at the frame's `timestampSec`, the
  console's `time.perf_counter()` as viser packed the frame (CLOCK_MONOTONIC on Linux,
  like `tick_monotonic_ns`).

Dataflow position: outside the rig, like the lab's browser; rendered by
bench/report_console.py.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
import urllib.request
from collections import defaultdict
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import msgspec
import zenoh
from playwright.sync_api import Error as PlaywrightError
from playwright.sync_api import WebSocket, sync_playwright

from bench.server_loop import free_port
from bench.stats import Percentiles
from bench.viser_frames import FrameReader
from contract.bus import RigKeys, zenoh_config

RIG = "benchconsole"
DURATION_S = 60.0
QUICK_DURATION_S = 10.0
NO_BROWSER_S = 20.0
QUICK_NO_BROWSER_S = 5.0
SETTLE_S = 2.0
"""After `start`, and after the page is up, before a window opens."""
START_TIMEOUT_S = 90.0
PAGE_TIMEOUT_MS = 60_000
STOP_TIMEOUT_S = 15.0
DELAY_LIMIT_NS = 100_000_000
"""The target: a tick on the plot within 100 ms."""

# ticks -----------------------------------------------------------------------------------


def tick_key(t_s: float) -> int:
    """Tick time to the ms it names (t_s = seq * 0.001), the same from JSON or float64."""
    return round(t_s * 1000.0)


def plot_delays_ns(
    updates: Iterable[tuple[int, float]], ticks: Mapping[int, int]
) -> tuple[list[int], int]:
    """(received_ns - tick_monotonic_ns of each update's newest t_s, updates without a tick)."""
    delays, unmatched = [], 0
    for received_ns, t_s in updates:
        tick_ns = ticks.get(tick_key(t_s))
        if tick_ns is None:
            unmatched += 1
        else:
            delays.append(received_ns - tick_ns)
    return delays, unmatched


class _Tick(msgspec.Struct, frozen=True):
    t_s: float
    tick_monotonic_ns: int


class TickTimes:
    """tick_key(t_s): tick_monotonic_ns of every telemetry sample heard (a Zenoh callback)."""

    def __init__(self) -> None:
        self.ticks: dict[int, int] = {}
        self._decode = msgspec.json.Decoder(list[_Tick]).decode

    def on_sample(self, sample: zenoh.Sample) -> None:
        for tick in self._decode(sample.payload.to_bytes()):
            self.ticks[tick_key(tick.t_s)] = tick.tick_monotonic_ns  # one dict write: atomic


# processes -------------------------------------------------------------------------------


def children(pid: int) -> list[int]:
    """Child processes of `pid`, from /proc/<pid>/task/*/children."""
    found: list[int] = []
    for task in Path(f"/proc/{pid}/task").glob("*"):
        try:
            found += [int(x) for x in (task / "children").read_text(encoding="utf-8").split()]
        except OSError:
            continue  # the thread ended meanwhile
    return found


def descendants(pid: int) -> list[int]:
    found, todo = [], [pid]
    while todo:
        for child in children(todo.pop()):
            found.append(child)
            todo.append(child)
    return found


def argv_of(pid: int) -> list[str]:
    try:
        raw = Path(f"/proc/{pid}/cmdline").read_bytes()
    except OSError:
        return []
    return raw.decode(errors="replace").split("\0")[:-1]


def child_running(pid: int, word: str) -> int | None:
    """The child of `pid` with `word` as one of its arguments (`biartic console`)."""
    return next((child for child in children(pid) if word in argv_of(child)), None)


def _cpu_s(stat: Path) -> float:
    """utime + stime from a /proc/.../stat file: of a process, all its threads; or a thread."""
    text = stat.read_text(encoding="utf-8", errors="replace")
    fields = text.rpartition(")")[2].split()  # fields[0] is field 3 of proc(5), the state
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def cpu_s(pids: Iterable[int]) -> dict[int, float]:
    """CPU time of each process that could be read (an ended one cannot)."""
    found = {}
    for pid in pids:
        with contextlib.suppress(OSError, ValueError, IndexError):
            found[pid] = _cpu_s(Path(f"/proc/{pid}/stat"))
    return found


def thread_cpu_s(pid: int) -> dict[tuple[int, str], float]:
    """(tid, name): CPU time of each thread of a process; the main thread's name is "main"."""
    found = {}
    for task in Path(f"/proc/{pid}/task").glob("*"):
        with contextlib.suppress(OSError, ValueError, IndexError):
            text = (task / "stat").read_text(encoding="utf-8", errors="replace")
            tid = int(task.name)
            name = "main" if tid == pid else text.partition(" (")[2].rpartition(")")[0]
            found[tid, name] = _cpu_s(task / "stat")
    return found


# the run ---------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class CpuWindow:
    duration_s: float
    percent: dict[str, float]
    """Of one core, by group of processes (`CPU_GROUPS`); each process read at both ends."""
    console_threads: tuple[tuple[str, int, float], ...]
    """(name, threads, % of one core) of the console's threads, busiest first."""
    load_average: tuple[float, float]
    """1-minute load average at the window's start and end."""


CPU_GROUPS = ("console", "server", "browser", "bench")
"""The console process; `up`, the server and its loop process; Playwright's driver and
Chromium; this process."""


class _CpuWatch:
    def __init__(self, groups: Mapping[str, Sequence[int]], console_pid: int) -> None:
        self.groups = groups
        self.console_pid = console_pid
        self.load = os.getloadavg()[0]
        self.threads = thread_cpu_s(console_pid)
        self.start = {name: cpu_s(pids) for name, pids in groups.items()}
        self.start_ns = time.monotonic_ns()

    def end(self) -> CpuWindow:
        end = {name: cpu_s(pids) for name, pids in self.groups.items()}
        threads = thread_cpu_s(self.console_pid)
        wall_s = (time.monotonic_ns() - self.start_ns) * 1e-9
        percent = {}
        for name, before in self.start.items():
            used = sum(end[name][pid] - t for pid, t in before.items() if pid in end[name])
            percent[name] = 100.0 * used / wall_s
        by_name: dict[str, list[float]] = defaultdict(list)
        for key, t in self.threads.items():
            if key in threads:
                by_name[key[1]].append(threads[key] - t)
        rows = [(name, len(ts), 100.0 * sum(ts) / wall_s) for name, ts in by_name.items()]
        return CpuWindow(
            duration_s=wall_s,
            percent=percent,
            console_threads=tuple(sorted(rows, key=lambda row: -row[2])),
            load_average=(self.load, os.getloadavg()[0]),
        )


def _groups(up_pid: int, console_pid: int) -> dict[str, list[int]]:
    up_tree = {up_pid, *descendants(up_pid)}
    return {
        "console": [console_pid],
        "server": sorted(up_tree - {console_pid}),
        "browser": [pid for pid in descendants(os.getpid()) if pid not in up_tree],
        "bench": [os.getpid()],
    }


@dataclass(frozen=True, slots=True)
class KindBytes:
    kind: str
    messages: int
    bytes: float


@dataclass(frozen=True, slots=True)
class PageTraffic:
    """What the page received in the window, and how late its plot updates were."""

    frames: int
    bytes_per_s: float
    by_kind: tuple[KindBytes, ...]
    """Largest first."""
    plot_updates: int
    redraws: int
    """Distinct newest t_s among the plot updates: one per redraw of the five plots."""
    plot_dtypes: tuple[str, ...]
    unmatched_updates: int
    """Plot updates whose newest t_s this process had no telemetry sample for."""
    delay: Percentiles | None
    """Tick to this process's `framereceived` event."""
    to_send: Percentiles | None
    """Tick to the frame's `timestampSec`, in the console; None if the clocks differ."""
    from_send: Percentiles | None
    """`timestampSec` to this process's event: websocket, Chromium, Playwright."""


@dataclass(frozen=True, slots=True)
class ConsoleCost:
    quick: bool
    startup_s: float
    """From launching `biartic up` to the server's status and the console's page answering."""
    page_s: float
    """From `page.goto` to the operator controls on the page."""
    no_browser: CpuWindow
    browser: CpuWindow
    traffic: PageTraffic


class FrameLog:
    """Every frame the page receives, stamped as this process hears of it."""

    def __init__(self) -> None:
        self.frames: list[tuple[int, bytes]] = []

    def on_websocket(self, socket: WebSocket) -> None:
        socket.on("framereceived", self.on_frame)

    def on_frame(self, payload: bytes | str) -> None:
        received_ns = time.monotonic_ns()  # first: the rest of the handler is not the delay's
        self.frames.append((received_ns, payload.encode() if isinstance(payload, str) else payload))


def _command(session: zenoh.Session, keys: RigKeys, name: str) -> None:
    payload = json.dumps({"command": name}).encode()
    for reply in session.get(keys.command, payload=payload, timeout=5.0):
        if reply.ok is None:
            raise RuntimeError(f"command {name!r} failed: {reply.err!r}")
        answer = json.loads(reply.ok.payload.to_bytes())
        if not (isinstance(answer, dict) and answer.get("ok") is True):
            raise RuntimeError(f"command {name!r} refused: {answer!r}")
        return
    raise RuntimeError(f"no reply to command {name!r}")


def _wait(ready: Callable[[], bool], what: str, process: subprocess.Popen[bytes]) -> None:
    deadline = time.monotonic() + START_TIMEOUT_S
    while not ready():
        if process.poll() is not None:
            raise RuntimeError(f"`biartic up` exited with {process.returncode} before {what}")
        if time.monotonic() > deadline:
            raise RuntimeError(f"no {what} within {START_TIMEOUT_S:.0f} s")
        time.sleep(0.1)


def _page_answers(url: str) -> bool:
    try:
        with urllib.request.urlopen(url, timeout=1.0):
            return True
    except OSError:
        return False


def _percentiles(values_ns: Sequence[int]) -> Percentiles | None:
    return Percentiles.of_ns(values_ns, DELAY_LIMIT_NS) if values_ns else None


def _window(
    process: subprocess.Popen[bytes],
    console_pid: int,
    duration_s: float,
    pause: Callable[[float], None],
) -> tuple[CpuWindow, int, int]:
    """(CPU, start and end in monotonic ns) of a window, waiting in `pause(seconds)`."""
    watch = _CpuWatch(_groups(process.pid, console_pid), console_pid)
    end_ns = watch.start_ns + round(duration_s * 1e9)
    while (left_ns := end_ns - time.monotonic_ns()) > 0:
        if process.poll() is not None:
            raise RuntimeError(f"`biartic up` exited with {process.returncode} while measured")
        pause(min(1.0, left_ns * 1e-9))
    return watch.end(), watch.start_ns, time.monotonic_ns()


def _same_clock() -> bool:
    """Whether viser's `timestampSec` (perf_counter) and `tick_monotonic_ns` compare."""
    return "CLOCK_MONOTONIC" in time.get_clock_info("perf_counter").implementation


def summarise(log: FrameLog, start_ns: int, end_ns: int, ticks: Mapping[int, int]) -> PageTraffic:
    """The frames this process heard from `start_ns` to `end_ns` (its own stamps)."""
    reader = FrameReader()
    counts: dict[str, int] = defaultdict(int)
    sizes: dict[str, float] = defaultdict(float)
    received: list[tuple[int, float]] = []
    sent: list[tuple[int, float]] = []
    dtypes: set[str] = set()
    from_send = []
    frames = total = 0
    for received_ns, payload in log.frames:
        contents = reader.read(payload)  # every frame in order, for the components' uuids
        if received_ns < start_ns:
            continue
        if received_ns > end_ns:
            break
        frames += 1
        total += len(payload)
        for kind, share in contents.kinds:
            counts[kind] += 1
            sizes[kind] += share
        sent_ns = round(contents.sent_s * 1e9)
        received += [(received_ns, t_s) for t_s in contents.plot_t_s]
        sent += [(sent_ns, t_s) for t_s in contents.plot_t_s]
        dtypes |= contents.plot_dtypes
        from_send += [received_ns - sent_ns] * len(contents.plot_t_s)
    delays, unmatched = plot_delays_ns(received, ticks)
    kinds = sorted((KindBytes(k, counts[k], sizes[k]) for k in counts), key=lambda k: -k.bytes)
    same_clock = _same_clock()
    return PageTraffic(
        frames=frames,
        bytes_per_s=total / ((end_ns - start_ns) * 1e-9),
        by_kind=tuple(kinds),
        plot_updates=len(received),
        redraws=len({t_s for _, t_s in received}),
        plot_dtypes=tuple(sorted(dtypes)),
        unmatched_updates=unmatched,
        delay=_percentiles(delays),
        to_send=_percentiles(plot_delays_ns(sent, ticks)[0]) if same_clock else None,
        from_send=_percentiles(from_send) if same_clock else None,
    )


def up_argv(http_port: int, endpoint: str) -> list[str]:
    return [
        sys.executable, "-m", "biartic", "up", "--rig", RIG, "--port", str(http_port),
        "--endpoint", endpoint,
    ]  # fmt: skip


def _stop(process: subprocess.Popen[bytes], tree: Sequence[int]) -> None:
    """SIGINT to `up`, which stops its children; killed, with them, if not done in time."""
    if process.poll() is not None:
        return
    process.send_signal(signal.SIGINT)
    try:
        process.wait(STOP_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        process.kill()
        process.wait()
        for pid in tree:  # in sessions of their own, so a kill of `up` leaves them running
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)


def _browser_window(
    url: str, process: subprocess.Popen[bytes], console_pid: int, duration_s: float
) -> tuple[float, CpuWindow, FrameLog, int, int]:
    """(page load s, CPU, frames, window start and end ns) with one page open."""
    chromium = shutil.which("chromium")
    if chromium is None:
        raise RuntimeError("no `chromium` on PATH")
    log = FrameLog()
    with sync_playwright() as playwright:
        browser = playwright.chromium.launch(executable_path=chromium, args=["--no-sandbox"])
        try:
            page = browser.new_page(viewport={"width": 1400, "height": 900})
            page.on("websocket", log.on_websocket)  # before goto: every frame is heard
            goto_s = time.monotonic()
            page.goto(url)
            page.get_by_text("Allocation κ").first.wait_for(timeout=PAGE_TIMEOUT_MS)
            page_s = time.monotonic() - goto_s
            page.wait_for_timeout(SETTLE_S * 1000.0)
            # Playwright hands over the page's events only inside its own calls
            cpu, start_ns, end_ns = _window(
                process, console_pid, duration_s, lambda s: page.wait_for_timeout(s * 1000.0)
            )
        finally:
            browser.close()
    return page_s, cpu, log, start_ns, end_ns


def _run(
    process: subprocess.Popen[bytes],
    http_port: int,
    endpoint: str,
    quick: bool,
    tree: list[int],
    say: Callable[[str], None],
) -> ConsoleCost:
    launched_s = time.monotonic()
    url = f"http://127.0.0.1:{http_port}"
    keys = RigKeys(RIG)
    ticks, statuses = TickTimes(), threading.Event()
    session = zenoh.open(zenoh_config(connect=[endpoint]))
    try:
        subscribers = [
            session.declare_subscriber(keys.telemetry, ticks.on_sample),
            session.declare_subscriber(keys.status, lambda _: statuses.set()),
        ]
        try:
            _wait(statuses.is_set, "status from the server", process)
            _wait(lambda: _page_answers(url), f"page at {url}", process)
            _wait(lambda: child_running(process.pid, "console") is not None, "console", process)
            startup_s = time.monotonic() - launched_s
            console_pid = child_running(process.pid, "console")
            assert console_pid is not None
            tree[:] = descendants(process.pid)
            _command(session, keys, "start")
            time.sleep(SETTLE_S)
            no_browser_s = QUICK_NO_BROWSER_S if quick else NO_BROWSER_S
            say(f"operator console, no browser, {no_browser_s:g} s")
            alone, _, _ = _window(process, console_pid, no_browser_s, time.sleep)
            duration_s = QUICK_DURATION_S if quick else DURATION_S
            say(f"operator console, one headless Chromium on its page, {duration_s:g} s")
            page_s, cpu, log, start_ns, end_ns = _browser_window(
                url, process, console_pid, duration_s
            )
        finally:
            for subscriber in subscribers:
                subscriber.undeclare()  # type: ignore[no-untyped-call]
    finally:
        session.close()  # type: ignore[no-untyped-call]
    traffic = summarise(log, start_ns, end_ns, dict(ticks.ticks))
    return ConsoleCost(quick, startup_s, page_s, alone, cpu, traffic)


def _tail(log: Path, lines: int = 20) -> str:
    return "\n".join(log.read_text(encoding="utf-8", errors="replace").splitlines()[-lines:])


def measure(quick: bool = False, say: Callable[[str], None] = print) -> ConsoleCost:
    http_port, bus_port = free_port(), free_port()
    endpoint = f"tcp/127.0.0.1:{bus_port}"
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1")
    tree: list[int] = []
    with tempfile.TemporaryDirectory(prefix="bench-console-") as folder:
        log = Path(folder) / "up.log"
        with log.open("wb") as output:
            process = subprocess.Popen(
                up_argv(http_port, endpoint), env=env, stdout=output, stderr=output
            )
        try:
            return _run(process, http_port, endpoint, quick, tree, say)
        except (RuntimeError, PlaywrightError, zenoh.ZError) as error:
            _stop(process, tree)
            raise RuntimeError(f"{error}; `biartic up`'s output ends:\n{_tail(log)}") from None
        finally:
            _stop(process, tree)
