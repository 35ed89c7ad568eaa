"""The machine a run measured, and the markdown of BENCHMARKS.md."""

from __future__ import annotations

import os
import platform
import subprocess
import sys
from dataclasses import dataclass
from datetime import datetime
from importlib import metadata
from pathlib import Path

from bench import allocation, control_tick
from bench.allocation import AllocationResult, TracedCalls
from bench.control_tick import CallTimes, TickCosts
from bench.design import DesignTimes
from bench.realtime_loops import RealtimeLoops
from bench.report_realtime import realtime_lines
from bench.simulation import RealtimeFactor
from bench.stats import Percentiles, Spread

MAKE_COMMAND = "make bench"
MAKE_RECIPE = "OPENBLAS_NUM_THREADS=1 .venv/bin/python -m bench"
"""What `make bench` runs (Makefile)."""


@dataclass(frozen=True, slots=True)
class Machine:
    cpu_model: str
    logical_cpus: int
    usable_cpus: int
    memory_GiB: float
    os_name: str
    kernel: str
    architecture: str
    python: str
    packages: dict[str, str]
    openblas_num_threads: str
    load_average: tuple[float, float, float]
    """1, 5 and 15 min load average when the run started."""
    command: str
    """This process's command line, with the OPENBLAS_NUM_THREADS it saw."""
    commit: str


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text(encoding="utf-8").splitlines():
            key, _, value = line.partition(":")
            if key.strip() == "model name":
                return value.strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def _memory_GiB() -> float:
    try:
        for line in Path("/proc/meminfo").read_text(encoding="utf-8").splitlines():
            if line.startswith("MemTotal:"):
                return int(line.split()[1]) * 1024 / 2**30  # the kernel's "kB" is KiB
    except (OSError, ValueError, IndexError):
        pass
    return float("nan")


def _os_name() -> str:
    try:
        for line in Path("/etc/os-release").read_text(encoding="utf-8").splitlines():
            if line.startswith("PRETTY_NAME="):
                return line.partition("=")[2].strip().strip('"')
    except OSError:
        pass
    return platform.system()


def _commit(root: Path) -> str:
    """HEAD of the repository, read only; the working tree may hold uncommitted changes."""
    try:
        done = subprocess.run(
            ["git", "rev-parse", "--short=12", "HEAD"],
            cwd=root,
            capture_output=True,
            text=True,
            timeout=10,
            check=True,
        )
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return done.stdout.strip() or "unknown"


def machine(root: Path) -> Machine:
    openblas = os.environ.get("OPENBLAS_NUM_THREADS", "unset")
    one, five, fifteen = os.getloadavg()
    packages = {}
    for name in ("numpy", "scipy", "control", "msgspec"):
        try:
            packages[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            packages[name] = "not installed"
    return Machine(
        cpu_model=_cpu_model(),
        logical_cpus=os.cpu_count() or 0,
        usable_cpus=len(os.sched_getaffinity(0)),
        memory_GiB=_memory_GiB(),
        os_name=_os_name(),
        kernel=f"{platform.system()} {platform.release()}",
        architecture=platform.machine(),
        python=f"{platform.python_implementation()} {platform.python_version()}",
        packages=packages,
        openblas_num_threads=openblas,
        load_average=(one, five, fifteen),
        command=f"OPENBLAS_NUM_THREADS={openblas} {' '.join(sys.orig_argv)}",
        commit=_commit(root),
    )


@dataclass(frozen=True, slots=True)
class Results:
    started: datetime
    elapsed_s: float
    machine: Machine
    timer: Percentiles
    ticks: list[TickCosts]
    allocation_instrument: TracedCalls
    allocations: list[AllocationResult]
    design: DesignTimes
    simulations: list[RealtimeFactor]
    realtime_loops: RealtimeLoops


def _us(value: float) -> str:
    return f"{value:.1f}"


def _percentile_row(name: str, p: Percentiles) -> str:
    cells = (p.p50_us, p.p99_us, p.p999_us, p.max_us, p.mean_us)
    return f"| {name} | {p.count} | " + " | ".join(_us(v) for v in cells) + f" | {p.over_limit} |"


_PERCENTILE_HEADER = [
    "| call | calls | p50 | p99 | p99.9 | max | mean | calls over 1 ms |",
    "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |",
]


def _spread(s: Spread, digits: int) -> tuple[str, str, str]:
    return f"{s.median:.{digits}f}", f"{s.low:.{digits}f}", f"{s.high:.{digits}f}"


def _machine_lines(m: Machine, r: Results) -> list[str]:
    load = ", ".join(f"{x:.2f}" for x in m.load_average)
    packages = ", ".join(f"{name} {version}" for name, version in m.packages.items())
    return [
        "## Machine",
        "",
        "| | |",
        "| --- | --- |",
        f"| CPU | {m.cpu_model} ({m.architecture}) |",
        f"| cores | {m.logical_cpus} logical CPUs, {m.usable_cpus} usable by this process |",
        f"| memory | {m.memory_GiB:.1f} GiB total |",
        f"| OS | {m.os_name}, {m.kernel} |",
        f"| Python | {m.python} |",
        f"| packages | {packages} |",
        f"| OPENBLAS_NUM_THREADS | {m.openblas_num_threads} |",
        f"| load average at start | {load} (1, 5, 15 min) |",
        f"| date | {r.started.isoformat(timespec='seconds')} |",
        f"| commit | {m.commit} (the working tree may differ) |",
        f"| command | `{MAKE_COMMAND}`, which runs `{MAKE_RECIPE}` |",
        f"| as run | `{m.command}` |",
        f"| duration of the run | {r.elapsed_s:.0f} s |",
    ]


def _slow_calls(name: str, c: CallTimes) -> str | None:
    if c.slow_cpu_max_us is None:
        return None
    calls = "call" if c.wall.over_limit == 1 else "calls"
    return (
        f"{c.wall.over_limit} {calls} of {name} took over 1 ms of wall time, with at most "
        f"{c.slow_cpu_max_us:.0f} µs of CPU time"
    )


def _tick_lines(r: Results) -> list[str]:
    first = r.ticks[0]
    rows = [(f"`stack.step`, {t.kind.value}", t.step) for t in r.ticks]
    rows += [(f"`rig.advance(0.001)`, walk with {t.kind.value}", t.advance) for t in r.ticks]
    lines = [
        "## 1. Per-tick cost",
        "",
        f"Each call timed with `time.perf_counter_ns` over {first.step.wall.count:,} "
        f"consecutive ticks at 1 kHz, after {control_tick.WARMUP_TICKS:,} ticks of warm-up, "
        "of a simulated walk at 1.0 m/s, kappa 0.3, 85 kg. `stack.step(tick)` is the "
        "whole control tick: read sensors, gait phase, reference, allocation, both torque "
        "controllers, write currents, build the telemetry sample. `rig.advance(0.001)`, "
        "the simulated world, is timed apart and is not in the step's numbers. Garbage "
        "collection stays enabled: "
        + ", ".join(f"{t.gc_collections} collections ({t.kind.value})" for t in r.ticks)
        + " during the timed ticks.",
        "",
        "Wall time, microseconds per call:",
        "",
        *_PERCENTILE_HEADER,
    ]
    lines += [_percentile_row(name, c.wall) for name, c in rows]
    lines.append(_percentile_row("timer alone (two `perf_counter_ns` calls)", r.timer))
    lines += [
        "",
        "Thread CPU time of the same calls (`time.thread_time_ns`, read just outside the "
        "wall-clock pair), microseconds per call. Where the wall time's tail is far above "
        "the CPU time's, the process was waiting for a CPU, not working:",
        "",
        *_PERCENTILE_HEADER,
    ]
    lines += [_percentile_row(name, c.cpu) for name, c in rows]
    slow = [text for name, c in rows if (text := _slow_calls(name, c)) is not None]
    waited = all(c.slow_cpu_max_us is None or c.slow_cpu_max_us < c.wall.limit_us for _, c in rows)
    if not slow:
        lines += ["", "No call took over 1 ms of wall time."]
    else:
        end = ": the rest of that time the process waited for a CPU." if waited else "."
        lines += ["", "; ".join(slow) + end]
    return lines


def _allocation_lines(r: Results) -> list[str]:
    calls = r.allocations[0].step.calls
    lines = [
        "### Allocation per tick (tracemalloc)",
        "",
        f"After {allocation.WARMUP_TICKS:,} untraced ticks and "
        f"{allocation.TRACED_WARMUP_TICKS:,} traced ones, {calls:,} ticks of the same walk "
        "with `tracemalloc` on. Around each `stack.step(tick)` the traced size is read "
        "before the call and after it (the returned sample already dropped, so none is "
        "kept), with the peak reset before the call. Net growth sums (after - before) over "
        "the ticks; the peak is one call's high-water mark above the level before it, "
        "which includes the telemetry sample the tick returns. The window growth is the "
        "traced size at the end minus at the start, with `rig.advance` and the clock in "
        "between. The first row is the same instrument around a call that does nothing. "
        "tracemalloc counts bytes handed out by Python's allocators: floats and small "
        "tuples that CPython reuses from its free lists do not appear.",
        "",
        "| call | net growth, B | net growth per tick, B | peak per tick p50, B "
        "| peak per tick max, B | window growth, B |",
        "| --- | ---: | ---: | ---: | ---: | ---: |",
    ]
    rows = [("instrument alone", r.allocation_instrument)]
    rows += [(f"`stack.step`, {a.kind.value}", a.step) for a in r.allocations]
    for name, c in rows:
        lines.append(
            f"| {name} | {c.net_growth_bytes} | {c.net_growth_bytes / c.calls:.2f} "
            f"| {c.peak_median_bytes:.0f} | {c.peak_max_bytes} | {c.window_growth_bytes} |"
        )
    size = r.allocations[0].sample_size_bytes
    kept = ", ".join(
        f"{a.step.net_growth_bytes - r.allocation_instrument.net_growth_bytes} B ({a.kind.value})"
        for a in r.allocations
    )
    lines += [
        "",
        f"Beyond the instrument's own reading the stack kept {kept} over {calls:,} ticks. "
        f"One `TelemetrySample` is {size} B (`sys.getsizeof`); the rest of the peak is "
        "working memory freed within the tick.",
    ]
    return lines


def _simulation_lines(r: Results) -> list[str]:
    duration = r.simulations[0].duration_s
    reps = r.simulations[0].realtime_factor.repetitions
    lines = [
        "## 2. Simulation speed",
        "",
        f"`run_simulation(SimulationConfig(duration_s={duration:g}, controller=...))`, the "
        f"equivalent of `biartic simulate --duration {duration:g}`, {reps} repetitions each. "
        "The real-time factor is simulated seconds per wall second of the tick loop (stack, "
        "world, samples kept); the call adds set-up and the stride metrics. Controller "
        "designs are cached before the first repetition.",
        "",
        "| controller | real-time factor median | min | max | tick loop median, s "
        "| whole call median, s |",
        "| --- | ---: | ---: | ---: | ---: | ---: |",
    ]
    for s in r.simulations:
        median, low, high = _spread(s.realtime_factor, 1)
        lines.append(
            f"| {s.kind.value} | {median} | {low} | {high} | {s.loop_wall_s.median:.2f} "
            f"| {s.call_wall_s.median:.2f} |"
        )
    d = r.design
    lines += [
        "",
        "### Controller design (once per stack, before the loop)",
        "",
        f"`design_sea_controller.__wrapped__` (uncached) with the default `DesignTargets`, "
        f"{d.both_s.repetitions} repetitions. Only ff-pisf designs; pid gains are closed-form.",
        "",
        "| design | median, s | min, s | max, s |",
        "| --- | ---: | ---: | ---: |",
    ]
    for name, times in (("ankle", d.ankle_s), ("Bowden cable", d.bowden_s), ("both", d.both_s)):
        median, low, high = _spread(times, 3)
        lines.append(f"| {name} | {median} | {low} | {high} |")
    return lines


def markdown(r: Results) -> str:
    m = r.machine
    lines = [
        "# Benchmarks",
        "",
        "Written by `make bench` (`bench/`); rerun it rather than editing this file. The "
        "numbers measure this machine under whatever else was running at the time "
        f"(load average {m.load_average[0]:.2f} at the start), in one process (the "
        "real-time runs of section 3 start their own) with "
        f"OPENBLAS_NUM_THREADS={m.openblas_num_threads}, so that numpy's BLAS runs on one "
        "thread. Compare runs on the same machine, not across machines.",
        "",
        *_machine_lines(m, r),
        "",
        *_tick_lines(r),
        "",
        *_allocation_lines(r),
        "",
        *_simulation_lines(r),
        "",
        *realtime_lines(r.realtime_loops),
    ]
    return "\n".join(lines) + "\n"
