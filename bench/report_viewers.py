"""BENCHMARKS.md §13, rendered from `bench.viewers.ViewersBench`: the server's loop quiet
and with many viewers, beside the machine's floor. Every sentence that compares runs is
computed from the numbers in the table.
"""

from __future__ import annotations

import os
from typing import TYPE_CHECKING

from contract.messages import LoopTiming

if TYPE_CHECKING:
    from bench.viewers import Run, ViewersBench

HEADING = "## 13. Many viewers: the server's loop with 10 browsers on one console and 3 more"

_RUN_NAMES = {
    "quiet": "quiet: the server alone",
    "browsers": "browsers: 4 consoles, 10 Chromium pages on one and 1 on each other",
    "sockets": "sockets: 4 consoles, 13 websocket pages that draw nothing",
}
_GROUP_NAMES = {
    "server": "server (`biartic server`, its loop process)",
    "consoles": "the 4 consoles (`biartic console`)",
    "browser": "browser (Playwright's driver, Chromium)",
    "bench": "this process (bus client, websocket pages, Playwright client)",
}


def per_minute(count: int, ticks: int) -> float:
    """Overruns per minute of 1 kHz ticks."""
    return count / (ticks / 60_000.0) if ticks else 0.0


def _row(name: str, t: LoopTiming, window: str, consoles: str, other: str) -> str:
    rate = per_minute(t.overruns, t.ticks)
    return (
        f"| {name} | {t.ticks:,} | {t.lateness_p50_us:.1f} | {t.lateness_p99_us:.1f} | "
        f"{t.lateness_max_us:.1f} | {t.overruns} | {rate:.1f} | {window} | {consoles} | {other} |"
    )


def _run_row(run: Run) -> str:
    window = per_minute(run.window_overruns, run.window_ticks)
    other = f"{run.cpu.other_cpu_s:.1f} / {run.cpu.steal_s:.1f}"
    return _row(
        _RUN_NAMES[run.viewers.value], run.since_start, f"{window:.1f}", str(run.consoles), other
    )


def _cpu_lines(runs: tuple[Run, ...]) -> list[str]:
    names = [run.viewers.value for run in runs]
    lines = [
        "| process, % of one core | " + " | ".join(names) + " |",
        "| --- |" + " ---: |" * len(runs),
    ]
    for group, label in _GROUP_NAMES.items():
        cells = [f"{run.cpu.percent.get(group, 0.0):.1f}" for run in runs]
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    totals = [f"{sum(run.cpu.percent.values()):.1f}" for run in runs]
    lines.append(
        f"| all of these (the machine has {100 * (os.cpu_count() or 1)}) | "
        + " | ".join(totals)
        + " |"
    )
    loads = [f"{run.cpu.load_average[0]:.2f} → {run.cpu.load_average[1]:.2f}" for run in runs]
    lines.append("| 1-minute load average, start → end | " + " | ".join(loads) + " |")
    return lines


def _comparison(result: ViewersBench) -> list[str]:
    quiet, *loaded = result.runs
    q = quiet.since_start
    floor_rate = per_minute(result.floor.overruns, result.floor.ticks)
    lines = []
    for run in loaded:
        t = run.since_start
        rate = per_minute(run.window_overruns, run.window_ticks)
        quiet_rate = per_minute(quiet.window_overruns, quiet.window_ticks)
        lines.append(
            f"- {run.viewers.value}: p99 lateness {t.lateness_p99_us:.1f} µs against "
            f"{q.lateness_p99_us:.1f} µs quiet ({t.lateness_p99_us - q.lateness_p99_us:+.1f} µs), "
            f"{rate:.1f} overruns per minute in the window against {quiet_rate:.1f} quiet and "
            f"{floor_rate:.1f} on the machine's floor; the server counted {run.consoles} "
            f"operator consoles; the rig ended `{run.state}`, the publisher dropped "
            f"{run.telemetry_dropped} samples."
        )
        for exit_line in run.exits:
            lines.append(f"  A console ended during the run: {exit_line}.")
        if run.pages_dropped:
            lines.append(f"  The consoles closed {run.pages_dropped} websocket pages early.")
    return lines


def viewers_lines(result: ViewersBench) -> list[str]:
    f = result.floor
    floor_rate = per_minute(f.overruns, f.ticks)
    floor_row = (
        f"| machine floor: the loop's clock with no work, idle CPUs polling | {f.ticks:,} | "
        f"{f.lateness_p50_us:.1f} | {f.lateness_p99_us:.1f} | {f.lateness_max_us:.1f} | "
        f"{f.overruns} | {floor_rate:.1f} | - | - | - |"
    )
    quiet = result.runs[0]
    realtime = ", ".join(f"{k} {v}" for k, v in quiet.realtime.items())
    w = result.window_s
    return [
        HEADING,
        "",
        f"`python -m bench.viewers` ({result.elapsed_s / 60:.0f} min). One run after the other "
        f"on the same machine: the machine's floor (bench/machine_floor.py, {w:g} s), then "
        "`biartic server --sim` three times, each a fresh server on loopback with the rig "
        f"started by `start` and watched for {w:g} s: alone; with four `biartic console` "
        "processes on it, ten headless Chromium pages (one browser, a context each, "
        "1000x700, software WebGL) on the first and one on each of the three others; and "
        "with the same four consoles and thirteen viser websocket clients in this process "
        "that read every frame and draw nothing, as browsers on other machines do. With "
        "viewers, a first server brings the consoles and pages up and stops; the measured "
        "server then starts on the same endpoint, the consoles reconnect by themselves, and "
        "every tick in its statistics ran with the viewers settled there.",
        "",
        "| run | ticks | lateness p50, µs | p99, µs | max, µs | overruns | per minute | "
        "per minute, window | consoles counted | other CPU / steal, s |",
        "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | --- |",
        floor_row,
        *(_run_row(run) for run in result.runs),
        "",
        "The server's rows are its own `loop_since_start` from the last status: every tick "
        "from the loop's first, so they include the seconds before `start` "
        f"({', '.join(f'{r.before_start_s:.0f} s' for r in result.runs)} from the launch), "
        "the rig idle but computing and publishing as it does running. Percentiles are upper "
        "edges of 1 µs bins; the maximum is exact. An overrun is a wake-up more than 500 µs "
        'late. "Window" counts only the ticks from `start` to the end. Consoles counted is '
        "the status's `consoles` (a console process's heartbeat, however many browsers it "
        "serves). Other CPU is the machine's CPU time outside this run's processes, steal "
        f"the hypervisor's. The loop ran {realtime}.",
        "",
        *_comparison(result),
        "",
        f"CPU in the {w:g} s windows, utime + stime from /proc/<pid>/stat per wall second:",
        "",
        *_cpu_lines(result.runs),
    ]
