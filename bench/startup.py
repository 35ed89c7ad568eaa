"""Start-up: `biartic server --sim` to its first status, `biartic up` to its console page.

Each start is a fresh subprocess, as in the lab, with OPENBLAS_NUM_THREADS=1 and its own
loopback ports; this process opened its Zenoh session (peer, retrying its connection
every 20 ms) before the launch, and a start ends when the first sample on the rig's
status key arrives. Cold: a new, empty `--design-cache` directory each run, so the
server imports python-control and designs both controllers; warm: one directory filled
by a run that is not counted, so it loads both designs. The design reply's `cache`
field of every run says which it was. `biartic up` runs with XDG_CACHE_HOME in a warmed
directory; its start ends when http://127.0.0.1:<port>/ answers, and its server's first
status is noted too. Then each heavy dependency's import in a fresh interpreter, and
`python -c pass` as the floor of any start. Run alone, `python -m bench.startup`
rewrites only its own section of BENCHMARKS.md.
Dataflow position: outside the rig, like an operator starting it; rendered by
bench/report_startup.py.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
import urllib.request
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import zenoh

from bench.background import Background, BackgroundWatch
from bench.server_loop import free_port
from bench.stats import Spread
from contract.bus import RigKeys, zenoh_config

RIG = "benchstartup"
COLD_RUNS = 3
WARM_RUNS = 5
UP_RUNS = 3
IMPORT_RUNS = 3
FLOOR_RUNS = 5
START_TIMEOUT_S = 90.0
STOP_TIMEOUT_S = 15.0
RETRY_PERIOD_MS = 20
"""This process's connection retry: a start is seen at most this late."""
HEAVY_MODULES = (
    "control", "scipy", "scipy.signal", "matplotlib", "numpy", "zenoh", "viser", "msgspec",
    "mcap",
)  # fmt: skip
AVOIDABLE = ("control", "scipy", "scipy.signal", "matplotlib", "viser")
"""What a server with its designs in the cache has no use for."""
ENTRY_MODULES = (
    ("biartic.commands.server", "`biartic server`'s own process"),
    ("server.loop_process", "the loop process (what spawn imports)"),
    ("console.app", "`biartic console`"),
)
"""Project modules whose import is a process's start-up, and what runs them."""


@dataclass(frozen=True, slots=True)
class Start:
    launch_to_status_s: float
    cache: dict[str, str]
    """The design reply's `cache` field: `hit`, `miss` or `replaced` per design."""


@dataclass(frozen=True, slots=True)
class UpStart:
    page_s: float
    """Launch of `biartic up` to the console's page answering."""
    status_s: float
    """Launch to its server's first status."""


@dataclass(frozen=True, slots=True)
class ImportTime:
    module: str
    seconds: Spread


@dataclass(frozen=True, slots=True)
class StartupResult:
    cold: tuple[Start, ...]
    warm: tuple[Start, ...]
    up: tuple[UpStart, ...]
    heavy_imports: tuple[ImportTime, ...]
    entry_imports: tuple[ImportTime, ...]
    python_floor_s: Spread
    """Wall time of `python -c pass`, launch to exit."""
    warm_heavy: tuple[str, ...]
    """Heavy modules that `biartic server`'s modules and a warm loop process imported."""
    load_before: tuple[float, float, float]
    load_after: tuple[float, float, float]
    background: Background
    elapsed_s: float

    @property
    def cold_s(self) -> Spread:
        return Spread.of([s.launch_to_status_s for s in self.cold])

    @property
    def warm_s(self) -> Spread:
        return Spread.of([s.launch_to_status_s for s in self.warm])

    @property
    def up_page_s(self) -> Spread:
        return Spread.of([s.page_s for s in self.up])

    @property
    def up_status_s(self) -> Spread:
        return Spread.of([s.status_s for s in self.up])


def _environment(**extra: str) -> dict[str, str]:
    return dict(os.environ, OPENBLAS_NUM_THREADS="1", **extra)


def _session(port: int) -> zenoh.Session:
    """A peer that retries its connection to `port` every RETRY_PERIOD_MS."""
    config = zenoh_config(connect=[f"tcp/127.0.0.1:{port}"])
    retry = {
        "period_init_ms": RETRY_PERIOD_MS,
        "period_max_ms": RETRY_PERIOD_MS,
        "period_increase_factor": 1.0,
    }
    config.insert_json5("connect/retry", json.dumps(retry))
    return zenoh.open(config)


class _FirstSample:
    """When the first sample on a key arrived (time.monotonic), or None yet."""

    def __init__(self) -> None:
        self._arrived = threading.Event()
        self.at_s: float | None = None

    def on_sample(self, sample: zenoh.Sample) -> None:
        if self.at_s is None:
            self.at_s = time.monotonic()
            self._arrived.set()

    def wait(self, timeout_s: float) -> bool:
        return self._arrived.wait(timeout_s)


def _stop(process: subprocess.Popen[bytes]) -> None:
    """SIGTERM (the server and `up` stop their rig and children), then wait."""
    if process.poll() is not None:
        return
    process.send_signal(signal.SIGTERM)
    try:
        process.wait(STOP_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        process.kill()
        process.wait()


def _tail(log: Path, lines: int = 15) -> str:
    return "\n".join(log.read_text(encoding="utf-8", errors="replace").splitlines()[-lines:])


def _cache_report(session: zenoh.Session, keys: RigKeys) -> dict[str, str]:
    for reply in session.get(keys.design, timeout=10.0):
        if reply.ok is None:
            break
        design = json.loads(reply.ok.payload.to_bytes())
        cache = design.get("cache") if isinstance(design, dict) else None
        if isinstance(cache, dict):
            return {str(k): str(v) for k, v in cache.items() if k != "directory"}
    return {}


def server_start(design_cache: Path, folder: Path) -> Start:
    """One `biartic server --sim`, launch to its first status."""
    port = free_port()
    keys = RigKeys(RIG)
    argv = [
        sys.executable, "-m", "biartic", "server", "--sim", "--rig", RIG,
        "--listen", f"tcp/127.0.0.1:{port}", "--design-cache", str(design_cache),
    ]  # fmt: skip
    log = folder / "server.log"
    session = _session(port)
    first = _FirstSample()
    subscriber = session.declare_subscriber(keys.status, first.on_sample)
    try:
        with log.open("wb") as output:
            launched_s = time.monotonic()
            process = subprocess.Popen(argv, env=_environment(), stdout=output, stderr=output)
        try:
            if not first.wait(START_TIMEOUT_S) or first.at_s is None:
                raise RuntimeError(f"no status in {START_TIMEOUT_S:g} s:\n{_tail(log)}")
            return Start(first.at_s - launched_s, _cache_report(session, keys))
        finally:
            _stop(process)
    finally:
        subscriber.undeclare()  # type: ignore[no-untyped-call]
        session.close()  # type: ignore[no-untyped-call]


def _page_answers(url: str) -> bool:
    try:
        with urllib.request.urlopen(url, timeout=1.0) as response:
            return bool(response.status == 200)
    except OSError:
        return False


def up_start(cache_home: Path, folder: Path) -> UpStart:
    """One `biartic up`, launch to its console page answering and to its first status."""
    http_port, bus_port = free_port(), free_port()
    keys = RigKeys(RIG)
    argv = [
        sys.executable, "-m", "biartic", "up", "--rig", RIG, "--port", str(http_port),
        "--endpoint", f"tcp/127.0.0.1:{bus_port}",
    ]  # fmt: skip
    url = f"http://127.0.0.1:{http_port}/"
    log = folder / "up.log"
    session = _session(bus_port)
    first = _FirstSample()
    subscriber = session.declare_subscriber(keys.status, first.on_sample)
    try:
        env = _environment(XDG_CACHE_HOME=str(cache_home))
        with log.open("wb") as output:
            launched_s = time.monotonic()
            process = subprocess.Popen(argv, env=env, stdout=output, stderr=output)
        try:
            deadline_s = launched_s + START_TIMEOUT_S
            while not _page_answers(url):
                if process.poll() is not None or time.monotonic() > deadline_s:
                    raise RuntimeError(f"{url} did not answer:\n{_tail(log)}")
                time.sleep(0.02)
            page_s = time.monotonic() - launched_s
            if not first.wait(max(0.0, deadline_s - time.monotonic())) or first.at_s is None:
                raise RuntimeError(f"no status from `biartic up`'s server:\n{_tail(log)}")
            return UpStart(page_s, first.at_s - launched_s)
        finally:
            _stop(process)
    finally:
        subscriber.undeclare()  # type: ignore[no-untyped-call]
        session.close()  # type: ignore[no-untyped-call]


def import_time(module: str, runs: int = IMPORT_RUNS) -> ImportTime:
    """`import module` alone in a fresh interpreter, timed inside it."""
    script = (
        "import time\n"
        "start = time.perf_counter()\n"
        f"import {module}\n"
        "print(time.perf_counter() - start)\n"
    )
    times = []
    for _ in range(runs):
        done = subprocess.run(
            [sys.executable, "-c", script],
            env=_environment(),
            capture_output=True,
            text=True,
            timeout=120,
            check=True,
        )
        times.append(float(done.stdout.strip()))
    return ImportTime(module, Spread.of(times))


def warm_heavy_modules(design_cache: Path) -> tuple[str, ...]:
    """Which of HEAVY_MODULES the server's modules and a loop process built on a warm
    `design_cache` import, in one fresh interpreter."""
    script = (
        "import sys\n"
        "from pathlib import Path\n"
        "import biartic.commands.server, server.app, server.loop_process\n"
        "from server.rig_loop import RigLoop\nfrom server.rig_spec import RigSpec\n"
        f"RigLoop(RigSpec(design_cache=Path({str(design_cache)!r})), lambda event: None)\n"
        f"print(' '.join(sorted(m for m in {HEAVY_MODULES!r} if m in sys.modules)))\n"
    )
    done = subprocess.run(
        [sys.executable, "-c", script],
        env=_environment(),
        capture_output=True,
        text=True,
        timeout=120,
        check=True,
    )
    return tuple(done.stdout.split())


def python_floor(runs: int = FLOOR_RUNS) -> Spread:
    """`python -c pass`, launch to exit: what no start of a Python process can beat."""
    times = []
    for _ in range(runs):
        start = time.perf_counter()
        subprocess.run([sys.executable, "-c", "pass"], env=_environment(), check=True)
        times.append(time.perf_counter() - start)
    return Spread.of(times)


def _repeat(
    runs: int, start: Callable[[Path], Start], folder: Path, say: Callable[[str], None], what: str
) -> tuple[Start, ...]:
    starts = []
    for i in range(runs):
        starts.append(start(folder))
        say(f"start-up, {what} {i + 1}/{runs}: {starts[-1].launch_to_status_s:.2f} s")
    return tuple(starts)


def measure(say: Callable[[str], None] = print) -> StartupResult:
    started_s = time.perf_counter()
    load_before = os.getloadavg()
    with BackgroundWatch() as watch, tempfile.TemporaryDirectory(prefix="bench-start-") as tmp:
        folder = Path(tmp)
        floor = python_floor()
        cold_dirs = iter(folder / f"cold-{i}" for i in range(COLD_RUNS))
        cold = _repeat(
            COLD_RUNS, lambda f: server_start(next(cold_dirs), f), folder, say, "cold cache"
        )
        warm_dir = folder / "warm"
        server_start(warm_dir, folder)  # fills it; not counted
        warm = _repeat(WARM_RUNS, lambda f: server_start(warm_dir, f), folder, say, "warm cache")
        warm_heavy = warm_heavy_modules(warm_dir)
        cache_home = folder / "xdg-cache"
        up_start(cache_home, folder)  # fills its cache; not counted
        up = []
        for i in range(UP_RUNS):
            up.append(up_start(cache_home, folder))
            say(f"start-up, biartic up {i + 1}/{UP_RUNS}: page after {up[-1].page_s:.2f} s")
        heavy = tuple(import_time(m) for m in HEAVY_MODULES)
        entry = tuple(import_time(m) for m, _ in ENTRY_MODULES)
    assert watch.result is not None
    return StartupResult(
        cold=cold,
        warm=warm,
        up=tuple(up),
        heavy_imports=heavy,
        entry_imports=entry,
        python_floor_s=floor,
        warm_heavy=warm_heavy,
        load_before=load_before,
        load_after=os.getloadavg(),
        background=watch.result,
        elapsed_s=time.perf_counter() - started_s,
    )


def main() -> int:
    """Measure, and put this section into BENCHMARKS.md in place of its previous one."""
    from bench.report_startup import startup_lines  # noqa: PLC0415 (a cycle)
    from bench.sections import replace_section  # noqa: PLC0415

    result = measure(lambda message: print(f"bench: {message}", file=sys.stderr, flush=True))
    path = Path(__file__).resolve().parents[1] / "BENCHMARKS.md"
    text = path.read_text(encoding="utf-8")
    path.write_text(replace_section(text, startup_lines(result)), encoding="utf-8")
    print(f"bench: wrote the start-up section of {path.name}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
