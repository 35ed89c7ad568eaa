"""Section 6 of BENCHMARKS.md: how long the server and the bench take to start.

Rendered from `bench.startup.StartupResult`; every sentence that says a target was met,
or how busy the machine was, is computed from the numbers beside it.
"""

from __future__ import annotations

import os

from bench.startup import (
    AVOIDABLE,
    ENTRY_MODULES,
    RETRY_PERIOD_MS,
    ImportTime,
    Start,
    StartupResult,
)
from bench.stats import Spread

HEADING = "## 6. Start-up"
TARGET_WARM_S = 3.0
"""`biartic server --sim` to its first status, designs in the cache."""
TARGET_PAGE_S = 5.0
"""`biartic up` to its console page answering."""
QUIET_SHARE = 0.02
"""Quiet: other processes and the hypervisor took under 2 % of one CPU (as section 3)."""


def _met(ok: bool) -> str:
    return "**met**" if ok else "**not met**"


def _row(name: str, s: Spread, note: str = "", digits: int = 2) -> str:
    return (
        f"| {name} | {s.repetitions} | {s.median:.{digits}f} | {s.low:.{digits}f} "
        f"| {s.high:.{digits}f} | {note} |"
    )


def _outcomes(starts: tuple[Start, ...]) -> str:
    """`ankle hit, bowden hit` when every run agrees, else each run's."""
    runs = [", ".join(f"{k} {v}" for k, v in sorted(s.cache.items())) or "?" for s in starts]
    return runs[0] if len(set(runs)) == 1 else "; ".join(runs)


def _import_rows(imports: tuple[ImportTime, ...], names: dict[str, str]) -> list[str]:
    rows = []
    for i in imports:
        name = f"`{i.module}`" + (f", {names[i.module]}" if i.module in names else "")
        s = i.seconds
        rows.append(f"| {name} | {s.repetitions} | {s.median:.3f} | {s.low:.3f} | {s.high:.3f} |")
    return rows


def _heavy_line(r: StartupResult) -> str:
    avoidable = [m for m in r.warm_heavy if m in AVOIDABLE]
    used = ", ".join(f"`{m}`" for m in r.warm_heavy if m not in AVOIDABLE) or "nothing heavy"
    if avoidable:
        found = ", ".join(f"`{m}`" for m in avoidable)
        return f"With the designs in the cache, the server's modules still import {found}."
    return (
        "With the designs in the cache, the modules of `biartic server` and a loop process "
        f"built on them import none of {', '.join(f'`{m}`' for m in AVOIDABLE)} "
        f"(tests/test_design_cache.py checks it); of the modules above they import {used}, "
        "which they use."
    )


def _load_lines(r: StartupResult) -> list[str]:
    b = r.background
    before = ", ".join(f"{x:.2f}" for x in r.load_before)
    after = ", ".join(f"{x:.2f}" for x in r.load_after)
    cpus = os.cpu_count() or 1
    other = b.other_cpu_s
    steal = b.steal_s or 0.0
    if other is None:
        share = "could not be read"
        quiet = False
    else:
        share_of_one = (other + steal) / r.elapsed_s
        share = (
            f"{other:.1f} CPU-seconds of other processes and {steal:.1f} of steal in "
            f"{r.elapsed_s:.0f} s, {100 * share_of_one:.0f} % of one CPU (the machine has {cpus})"
        )
        quiet = share_of_one < QUIET_SHARE
    verdict = (
        "The machine was quiet"
        if quiet
        else "**The machine was not quiet**: other work competed for the CPUs, so these "
        "times are upper bounds of a quiet machine's; the `python -c pass` row is this "
        "run's floor"
    )
    return [
        f"Load average (1, 5, 15 min) {before} at the start, {after} at the end; "
        f"other work: {share}. {verdict}.",
    ]


def startup_lines(r: StartupResult) -> list[str]:
    warm, page = r.warm_s, r.up_page_s
    return [
        HEADING,
        "",
        "`biartic server --sim` as a subprocess (bench/startup.py), default real-time set-up, "
        "OPENBLAS_NUM_THREADS=1, its own loopback port; this process opened its Zenoh "
        f"session (retrying its connection every {RETRY_PERIOD_MS} ms) before the launch, and "
        "a start is the time from `Popen` to the first sample on the rig's status key. "
        "Cold: an empty `--design-cache` directory each run, so the loop process imports "
        "python-control and designs both controllers; warm: a directory filled by a run "
        "not counted, so it loads both designs. The last column is what each run's design "
        "reply said of its cache. `biartic up` (server and console) with XDG_CACHE_HOME "
        "in a warmed directory, launch to `GET /` of the console answering 200 and to its "
        "server's first status.",
        "",
        *_load_lines(r),
        "",
        "| start | runs | median, s | min, s | max, s | designs |",
        "| --- | ---: | ---: | ---: | ---: | --- |",
        _row("`biartic server --sim` to first status, cold cache", r.cold_s, _outcomes(r.cold)),
        _row("`biartic server --sim` to first status, warm cache", warm, _outcomes(r.warm)),
        _row("`biartic up` to the console page answering", page),
        _row("`biartic up` to its server's first status", r.up_status_s),
        _row("`python -c pass`, launch to exit (the floor)", r.python_floor_s, digits=3),
        "",
        "Imports, each alone in a fresh interpreter (`import X` timed inside it, so the "
        "interpreter's own start is not in it), seconds:",
        "",
        "| module | runs | median, s | min, s | max, s |",
        "| --- | ---: | ---: | ---: | ---: |",
        *_import_rows(r.heavy_imports, {}),
        *_import_rows(r.entry_imports, dict(ENTRY_MODULES)),
        "",
        _heavy_line(r),
        "",
        "Targets on this machine:",
        "",
        f"- `biartic server --sim` to its first status within {TARGET_WARM_S:g} s with a warm "
        f"cache: {_met(warm.high <= TARGET_WARM_S)} (max {warm.high:.2f} s, median "
        f"{warm.median:.2f} s; cold, median {r.cold_s.median:.2f} s).",
        f"- The console page within {TARGET_PAGE_S:g} s of `biartic up`: "
        f"{_met(page.high <= TARGET_PAGE_S)} (max {page.high:.2f} s, median {page.median:.2f} s).",
    ]
