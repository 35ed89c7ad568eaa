"""Section 4 of BENCHMARKS.md: the operator console's own cost, and its stated targets.

Rendered from `bench.console_cost.ConsoleCost`; every sentence that says a target was
met or not, or that the machine was busy, is computed from the numbers beside it.
"""

from __future__ import annotations

import os

from bench import console_cost
from bench.console_cost import CPU_GROUPS, ConsoleCost, CpuWindow, PageTraffic
from bench.stats import Percentiles
from bench.viser_frames import PLOT_KIND
from console.plots import REDRAW_PERIOD_S

TARGET_CPU_PERCENT = 15.0
"""Of one core, with one browser on the page."""
TARGET_BYTES_PER_S = 300_000.0
TARGET_DELAY_MS = console_cost.DELAY_LIMIT_NS / 1e6
"""Tick to its point on the plot, at p99."""
SATURATED_SHARE = 0.9
"""This run's processes using more of the CPUs than this: the delays include queueing."""

_GROUP_NAMES = {
    "console": "console (`biartic console`)",
    "server": "server (`biartic up`, `biartic server`, its loop process)",
    "browser": "browser (Playwright's driver, Chromium)",
    "bench": "this process (bus subscriber, Playwright client)",
}


def _met(ok: bool) -> str:
    return "**met**" if ok else "**not met**"


def _ms(us: float) -> str:
    return f"{us / 1e3:.1f}"


def _cpu_lines(r: ConsoleCost) -> list[str]:
    a, b = r.no_browser, r.browser
    lines = [
        f"| process, % of one core | no browser ({a.duration_s:.0f} s) "
        f"| one browser ({b.duration_s:.0f} s) |",
        "| --- | ---: | ---: |",
    ]
    for key in CPU_GROUPS:
        name = _GROUP_NAMES[key]
        lines.append(f"| {name} | {a.percent[key]:.1f} | {b.percent[key]:.1f} |")
    lines += [
        f"| all of these (the machine has {100 * _cores()}) | {_sum(a):.1f} | {_sum(b):.1f} |",
        f"| 1-minute load average, start → end | {_load(a)} | {_load(b)} |",
    ]
    return lines


def _cores() -> int:
    return os.cpu_count() or 1


def _sum(w: CpuWindow) -> float:
    return sum(w.percent.values())


def _load(w: CpuWindow) -> str:
    return f"{w.load_average[0]:.2f} → {w.load_average[1]:.2f}"


def _thread_lines(w: CpuWindow) -> list[str]:
    rows = [
        f"{name} ({count} threads) {percent:.1f} %" if count > 1 else f"{name} {percent:.1f} %"
        for name, count, percent in w.console_threads
        if percent >= 0.05
    ]
    return [
        "The console's threads with the page open, % of one core (/proc/<pid>/task; `main` "
        "runs the console's refresh loop, Zenoh names its own threads `net-*`, `rx-*`, "
        "`tx-*`, `app-*`, and Python 3.11 leaves the others named `python`: viser's event "
        "loop and thread pool, the bus callbacks, the heartbeat): " + ", ".join(rows) + "."
    ]


def _bytes_lines(r: ConsoleCost) -> list[str]:
    t = r.traffic
    seconds = r.browser.duration_s
    lines = [
        f"In the window the page received {t.frames:,} frames, "
        f"{t.bytes_per_s / 1e3:.1f} kB/s (kB = 1000 B). By kind of viser message, each "
        "message's numpy arrays counted exactly and the rest of its frame (header, "
        "zstd-compressed msgpack) shared in proportion to its msgpack size:",
        "",
        "| message | per second | kB/s | share |",
        "| --- | ---: | ---: | ---: |",
    ]
    total = sum(k.bytes for k in t.by_kind) or 1.0
    for k in t.by_kind:
        lines.append(
            f"| {k.kind} | {k.messages / seconds:.1f} | {k.bytes / seconds / 1e3:.1f} "
            f"| {k.bytes / total:.0%} |"
        )
    return lines


def _plot_lines(t: PageTraffic, seconds: float) -> list[str]:
    intended = 1.0 / REDRAW_PERIOD_S
    redraws = t.redraws / seconds
    plot = next((k for k in t.by_kind if k.kind == PLOT_KIND), None)
    per_redraw = plot.bytes / t.redraws if plot is not None and t.redraws else 0.0
    dtypes = ", ".join(f"`{d}`" for d in t.plot_dtypes) or "none"
    lines = [
        f"The five plots were redrawn {redraws:.1f} times a second ({t.redraws} distinct "
        f"newest t_s, {t.plot_updates} uplot updates), against the "
        f"{intended:g} of `REDRAW_PERIOD_S` in console/plots.py, at "
        f"{per_redraw / 1e3:.1f} kB a redraw; their arrays arrived as {dtypes}."
    ]
    if "<f4" not in t.plot_dtypes and t.plot_dtypes:
        lines[0] += (
            " The values, not only the tick time, travel as float64: viser casts a uplot's "
            "`data` to its type hint (a tuple of float64 arrays), which undoes the float32 "
            "cast in console/plots.py."
        )
    if redraws < 0.9 * intended:
        lines[0] += (
            f" At the intended {intended:g} redraws a second the plots alone would send "
            f"{per_redraw * intended / 1e3:.0f} kB/s."
        )
    return lines


def _delay_row(name: str, p: Percentiles | None) -> str:
    if p is None:
        return f"| {name} | n/a | | | | | |"
    cells = (p.p50_us, p.p99_us, p.max_us, p.mean_us)
    return f"| {name} | {p.count:,} | " + " | ".join(_ms(v) for v in cells) + f" | {p.over_limit} |"


def _delay_lines(t: PageTraffic) -> list[str]:
    unmatched = (
        ""
        if not t.unmatched_updates
        else f" {t.unmatched_updates} updates had a newest t_s this process had no "
        "telemetry sample for, and are left out."
    )
    return [
        "Delay from a tick to its point in a plot update, for the newest point of every "
        "uplot `data` update in the window: the update's largest t_s is mapped to that "
        "tick's `tick_monotonic_ns` through this process's own telemetry subscription. "
        "The first row ends at `time.monotonic_ns()` as this process's `framereceived` "
        "handler starts: Playwright relays the frame from Chromium's worker (viser's "
        "websocket lives in a Web Worker) over its driver process and hands it over only "
        "while this process is inside a Playwright call, so the row includes that relay's "
        "lag and not the page's decoding or drawing. The other two rows split it at the "
        "frame's `timestampSec`, the console's `time.perf_counter()` (CLOCK_MONOTONIC, "
        "like `tick_monotonic_ns`) when viser packed the frame: before it, the bus, the "
        "wait for the next redraw and viser's message window; after it, compression, the "
        "websocket, Chromium and Playwright's relay.",
        "",
        f"| delay | updates | p50, ms | p99, ms | max, ms | mean, ms "
        f"| over {TARGET_DELAY_MS:g} ms |",
        "| --- | ---: | ---: | ---: | ---: | ---: | ---: |",
        _delay_row("tick → this process's `framereceived` event", t.delay),
        _delay_row("tick → frame packed in the console", t.to_send),
        _delay_row("frame packed → this process's event", t.from_send),
        *([""] if unmatched else []),
        *([unmatched.strip()] if unmatched else []),
    ]


def _busy_lines(r: ConsoleCost) -> list[str]:
    b = r.browser
    if _sum(b) < SATURATED_SHARE * 100 * _cores():
        return []
    return [
        f"**With the page open this run's processes used {_sum(b):.0f} % of a core, of the "
        f"{100 * _cores()} the machine has** (the browser {b.percent['browser']:.0f} %: "
        "headless Chromium draws the 3D leg with SwiftShader, its software WebGL; the server "
        f"{b.percent['server']:.0f} %), so the delay's tail is time spent waiting for a CPU "
        "as much as the console's own. A lab browser with a GPU, or on another machine, "
        "leaves the console more room."
    ]


def target_lines(r: ConsoleCost) -> list[str]:
    """One line per target, each saying plainly whether this run met it."""
    cpu = r.browser.percent["console"]
    rate = r.traffic.bytes_per_s
    delay, packed = r.traffic.delay, r.traffic.to_send
    lines = [
        f"- Console CPU under {TARGET_CPU_PERCENT:g} % of one core with one browser: "
        f"{_met(cpu < TARGET_CPU_PERCENT)} ({cpu:.1f} %; {r.no_browser.percent['console']:.1f} "
        "% with none).",
        f"- Under {TARGET_BYTES_PER_S / 1e3:g} kB/s to one browser: "
        f"{_met(rate < TARGET_BYTES_PER_S)} ({rate / 1e3:.1f} kB/s).",
    ]
    if delay is None:
        lines.append(
            f"- Tick-to-plot delay under {TARGET_DELAY_MS:g} ms: **not tested** (no plot update "
            "could be matched to a tick)."
        )
    else:
        ok = delay.p99_us < TARGET_DELAY_MS * 1e3
        lines.append(
            f"- Tick-to-plot delay under {TARGET_DELAY_MS:g} ms at p99: {_met(ok)} (p99 "
            f"{_ms(delay.p99_us)} ms, p50 {_ms(delay.p50_us)} ms, max {_ms(delay.max_us)} ms, "
            "to this process's event"
            + ("" if packed is None else f"; tick to frame packed, p99 {_ms(packed.p99_us)} ms")
            + ")."
        )
    return lines


def console_lines(r: ConsoleCost) -> list[str]:
    lines = [
        "## 4. Operator console",
        "",
        f"`biartic up --rig {console_cost.RIG}` as a subprocess (the server and the console, "
        "each a process of its own; the console with its default 5 s plot window), the rig "
        "started with `start`, and this process subscribed to its telemetry (the server's "
        f"first status and the console's page came {r.startup_s:.0f} s after launch). First "
        f"{r.no_browser.duration_s:.0f} s with no browser on the console; then one headless "
        "Chromium (Playwright, a 1400x900 viewport) opens the page, and from "
        f"{console_cost.SETTLE_S:g} s after the operator controls showed (the page took "
        f"{r.page_s:.1f} s) the window of {r.browser.duration_s:.0f} s. CPU is utime + stime "
        "from /proc/<pid>/stat (all threads) per wall second, each process read at both "
        "ends of a window (the machine's total from /proc/stat is left out: sampled at the "
        "scheduler's tick, it missed most of the server's 1 kHz wake-ups on this machine). "
        "Bytes are the payloads of every websocket frame the page "
        "received (Playwright's `framereceived`), without websocket and TCP framing.",
    ]
    if r.quick:
        lines += [
            "",
            f"**Quick run**: a window of {r.browser.duration_s:.0f} s (`python -m bench --quick` "
            f"or BENCH_QUICK=1), not the {console_cost.DURATION_S:g} s of `make bench`.",
        ]
    lines += [
        "",
        *_cpu_lines(r),
        "",
        *_thread_lines(r.browser),
        "",
        *_bytes_lines(r),
        "",
        *_plot_lines(r.traffic, r.browser.duration_s),
        "",
        *_delay_lines(r.traffic),
    ]
    busy = _busy_lines(r)
    lines += ["", *busy] if busy else []
    lines += ["", "Targets on this machine, for the console:", "", *target_lines(r)]
    return lines
