"""Section 3 of BENCHMARKS.md: the real-time loops side by side, and the stated targets.

Rendered by `bench.report.markdown` from `bench.realtime_loops.RealtimeLoops`; every
sentence that says a target was met or not is computed from the numbers beside it.
"""

from __future__ import annotations

from bench import server_loop, soft_realtime_loop
from bench.background import Background
from bench.machine_floor import FloorResult
from bench.realtime_loops import RealtimeLoops
from bench.server_loop import ServerLoopResult
from bench.soft_realtime_loop import SoftRealtimeLoopResult
from bench.stats import Percentiles

TARGET_LATENESS_P99_US = 20.0
TARGET_OVERRUN_FREE_S = 300.0
"""No overrun in 5 minutes."""
TARGET_LATENCY_P99_US = 1000.0
QUIET_SHARE = 0.02
"""A run is quiet when other processes and the hypervisor took under 2 % of one CPU."""
_SDK_WITH_DOUBLE_SLEEP = ("3.5.0",)
"""Versions whose `_next_original_phase` was read and found to sleep twice (see below)."""


def _us(value: float) -> str:
    return f"{value:.1f}"


def _seconds(value: float | None) -> str:
    return "n/a" if value is None else f"{value:.2f}"


def _background_cells(b: Background) -> str:
    others = ", ".join(b.realtime_others) or "none"
    return f"{_seconds(b.other_cpu_s)} | {_seconds(b.steal_s)} | {others} |"


def _server_row(s: ServerLoopResult, background: Background) -> str:
    rt = s.realtime
    setup = f"{rt.get('scheduler', '?')}, CPU {rt.get('cpu', '?')}, memory locked: "
    setup += rt.get("memory_lock", "?") + f", idle CPUs: {rt.get('cpu_idle', '?')}"
    t = s.since_start
    cells = (t.lateness_p50_us, t.lateness_p99_us, t.lateness_max_us)
    return (
        f"| biartic server loop ({setup}) | {t.ticks:,} | "
        + " | ".join(_us(v) for v in cells)
        + f" | {t.overruns} | {_background_cells(background)}"
    )


def _floor_row(floor: FloorResult, background: Background) -> str:
    o = floor.report
    idle = "idle CPUs polling" if floor.idle_poll else "idle CPUs may halt"
    name = f"machine floor: the biartic clock with no work, {idle}"
    cells = (o.lateness_p50_us, o.lateness_p99_us, o.lateness_max_us)
    return (
        f"| {name} | {o.ticks:,} | "
        + " | ".join(_us(v) for v in cells)
        + f" | {o.overruns} | {_background_cells(background)}"
    )


def _floor_notes(loops: RealtimeLoops) -> list[str]:
    if not loops.machine_floors:
        return []
    return [
        "",
        "The machine-floor rows are bench/machine_floor.py: `configure_realtime` as in the "
        "loop process (SCHED_FIFO 80, pinned, memory locked) and the same `DeadlineClock` "
        "at 1 kHz, with nothing done between wake-ups, so no loop in Python can do better "
        "on this machine in the same minutes. The halting row leaves out the loop's PM QoS "
        "request (/dev/cpu_dma_latency held at 0 us), so idle CPUs halt as they do by "
        "default; under a virtual machine a halted vCPU wakes when its host schedules it "
        "again.",
    ]


def _floor_verdict(loops: RealtimeLoops) -> str:
    polling = [f.report for f, _ in loops.machine_floors if f.idle_poll]
    if not polling or polling[0].overruns == 0:
        return ""
    return (
        f"; the machine itself overran {polling[0].overruns} times in as long with no work "
        "(machine floor, idle CPUs polling)"
    )


def _sdk_row(run: SoftRealtimeLoopResult, background: Background) -> str:
    name = f"opensourceleg `SoftRealtimeLoop`, {run.setup}"
    o = run.report
    if o is None:
        return f"| {name} | {run.skipped} | | | | | {_background_cells(background)}"
    ran = f"{o.scheduler}, CPU {o.cpu}"  # what the OS gave
    cells = (o.lateness_p50_us, o.lateness_p99_us, o.lateness_max_us)
    return (
        f"| {name} (ran {ran}) | {o.ticks:,} | "
        + " | ".join(_us(v) for v in cells)
        + f" | {o.overruns} | {_background_cells(background)}"
    )


def disturbances(name: str, b: Background, duration_s: float) -> list[str]:
    """What kept one run from being quiet; empty if it was."""
    limit_s = QUIET_SHARE * duration_s
    found = []
    if b.other_cpu_s is not None and b.other_cpu_s >= limit_s:
        found.append(f"other processes used {b.other_cpu_s:.1f} s of CPU during {name}")
    if b.steal_s is not None and b.steal_s >= limit_s:
        found.append(f"the hypervisor took {b.steal_s:.1f} s of CPU during {name}")
    if b.realtime_others:
        found.append(f"{', '.join(b.realtime_others)} ran real-time during {name}")
    return found


def _quiet_lines(loops: RealtimeLoops) -> list[str]:
    found = disturbances("the biartic run", loops.server_background, loops.duration_s)
    for run, background in loops.soft_realtime_loops:
        found += disturbances(f"the SDK's run {run.setup}", background, loops.duration_s)
    for floor, background in loops.machine_floors:
        idle = "polling" if floor.idle_poll else "halting"
        found += disturbances(f"the floor run ({idle})", background, loops.duration_s)
    if not found:
        return [
            f"The machine was quiet during every run (other CPU time and steal under "
            f"{QUIET_SHARE:.0%} of one CPU, no other real-time process)."
        ]
    return [
        "**The machine was not quiet, so these rows are not of the loops alone**: "
        + "; ".join(found)
        + ". Rerun when nothing else runs."
    ]


def _latency_row(name: str, p: Percentiles) -> str:
    cells = (p.p50_us, p.p99_us, p.p999_us, p.max_us, p.mean_us)
    return f"| {name} | {p.count:,} | " + " | ".join(_us(v) for v in cells) + f" | {p.over_limit} |"


def _met(ok: bool) -> str:
    return "**met**" if ok else "**not met**"


def target_lines(loops: RealtimeLoops) -> list[str]:
    """One line per target, each saying plainly whether this run met it."""
    s = loops.server
    t = s.since_start
    p99 = t.lateness_p99_us
    lines = [
        f"- Loop lateness p99 under {TARGET_LATENESS_P99_US:g} µs: "
        f"{_met(p99 < TARGET_LATENESS_P99_US)} (p99 at most {_us(p99)} µs).",
    ]
    ran_s = t.ticks * 1e-3
    if t.overruns:
        verdict = (
            f"{_met(False)} ({t.overruns} overruns in {ran_s:.0f} s of loop{_floor_verdict(loops)})"
        )
    elif s.exited is not None:
        verdict = f"{_met(False)} (the server exited {s.duration_s:.0f} s after `start`)"
    elif s.duration_s < TARGET_OVERRUN_FREE_S:
        verdict = (
            f"**not tested** (no overrun, but the run lasted {s.duration_s:g} s, "
            f"not {TARGET_OVERRUN_FREE_S / 60:g} minutes)"
        )
    else:
        verdict = f"{_met(True)} (0 overruns in {ran_s:.0f} s of loop)"
    lines.append(f"- No overrun in {TARGET_OVERRUN_FREE_S / 60:g} minutes: {verdict}.")
    latency = s.latency_every.p99_us
    lines.append(
        f"- Telemetry latency p99 under {TARGET_LATENCY_P99_US / 1e3:g} ms: "
        f"{_met(latency < TARGET_LATENCY_P99_US)} (p99 {_us(latency)} µs over every sample)."
    )
    return lines


def _when(after_start_s: float) -> str:
    if after_start_s < 0.0:
        return f"{-after_start_s:.1f} s before `start`"
    return f"{after_start_s:.1f} s after `start`"


def _server_notes(s: ServerLoopResult) -> list[str]:
    end = f"the rig was `{s.state}` at the end"
    if s.faults:
        end += " with faults " + "; ".join(f"`{f}`" for f in s.faults)
    if s.fault_after_start_s is not None:
        end += (
            f" (the first status in `fault` came {s.fault_after_start_s:.1f} s after `start`; "
            "from then on the loop ticked and published with both currents at zero)"
        )
    if "warning" in s.realtime:
        end += f"; the loop's real-time set-up warned: {s.realtime['warning']}"
    t = s.since_start
    return [
        f"The biartic row is the server's own `loop_since_start` from its last status: every "
        f"tick since the loop's first, so it includes the seconds between the loop's start "
        f"and `start` (the server answered its first status {s.startup_s:.1f} s after launch). "
        "Its percentiles are upper edges of 1 µs bins (at most 1 µs above the observed "
        f"value); the maximum is exact. {s.window_overruns} of its {t.overruns} overruns came "
        f"after `start`; {end}. The worst second (a status's `loop_last_second`) "
        f"arrived {_when(s.worst_second_after_start_s)}, with wake-ups at most "
        f"{_us(s.worst_second.lateness_max_us)} µs late and {s.worst_second.overruns} "
        f"overruns. Its compute time (wake-up to commands written) was at most "
        f"{_us(t.compute_p99_us)} µs at p99. The loop sleeps until 200 µs before each absolute "
        "deadline, then busy-waits; a tick woken after the next deadline skips the missed ones.",
    ]


def _sdk_notes(runs: list[SoftRealtimeLoopResult]) -> list[str]:
    reports = [run.report for run in runs if run.report is not None]
    version = reports[0].opensourceleg if reports else "?"
    lines = [
        f"The `SoftRealtimeLoop` rows are opensourceleg {version} in .venv-osl "
        "(bench/osl_loop.py), `SoftRealtimeLoop(dt=0.001, report=False, "
        "maintain_original_phase=True)` iterated with `for t in loop:` and an empty body: "
        "each iteration reads `time.monotonic_ns()` first and stores its lateness against "
        "`loop_start_time + n * 1 ms`, the schedule that mode aims at. Its percentiles are "
        "observed values (inverted CDF). As shipped means the priority the script was "
        "started with (normal, any CPU). The SCHED_FIFO run is the same script after "
        f"`os.sched_setaffinity` and `os.sched_setscheduler(SCHED_FIFO, "
        f"{soft_realtime_loop.FIFO_PRIORITY})`, without the memory lock and the frozen "
        "garbage collector of the biartic loop. The SDK sleeps up to the deadline and "
        "busy-waits the last nanoseconds; it adds dt to its deadline whatever happened, so "
        "a late tick is followed by ticks back to back until it has caught up.",
    ]
    if version in _SDK_WITH_DOUBLE_SLEEP:
        lines += [
            "",
            f"In opensourceleg {version}, `_next_original_phase` first sleeps until the "
            "deadline, then sleeps again for the time it had computed before the first sleep "
            "(its second `while sleep_time > 0` loop). The loop alternates: a tick near its "
            "deadline, then one about 1 ms late (an overrun), then one back to back that is "
            "near its deadline again, so about every other tick is an overrun whatever the "
            "priority; the mean rate stays 1 kHz.",
        ]
    return lines


def _latency_lines(s: ServerLoopResult) -> list[str]:
    gaps = (
        "no seq gap"
        if s.seq_gaps == 0
        else f"{s.seq_gaps} seq gaps ({s.missing_ticks} ticks missing)"
    )
    return [
        "### Telemetry latency, tick to a subscriber in another process",
        "",
        f"For every telemetry sample that arrived from {server_loop.LATENCY_SKIP_S:g} s after "
        "`start` to the end of the run: `time.monotonic_ns()` at the first line of this "
        "process's Zenoh callback minus the sample's `tick_monotonic_ns` (CLOCK_MONOTONIC is "
        "one clock for all processes of a Linux machine). `tick_monotonic_ns` is read when "
        "the tick wakes, so the latency includes the tick's own compute. A payload carries "
        "the samples the server's publisher found new when it woke; a payload's earlier "
        "samples also carry the batch's waiting time, hence the second row.",
        "",
        "| samples | count | p50 | p99 | p99.9 | max | mean | over 1 ms |",
        "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |",
        _latency_row("every sample", s.latency_every),
        _latency_row("newest sample of each payload", s.latency_newest),
        "",
        f"From its first sample to the end the subscriber received {s.samples:,} samples in "
        f"{s.payloads:,} payloads (at most {s.largest_payload} samples in one) with {gaps}"
        + (f" and {s.out_of_order} out of order" if s.out_of_order else "")
        + f"; the server's publisher dropped {s.telemetry_dropped}.",
    ]


def realtime_lines(loops: RealtimeLoops) -> list[str]:
    minutes = f"{loops.duration_s / 60:g} minutes" if loops.duration_s >= 60 else ""
    length = minutes or f"{loops.duration_s:g} s"
    lines = [
        "## 3. Real-time loop",
        "",
        f"`biartic server --sim --rig {server_loop.RIG}` as a subprocess, listening on "
        "loopback; this process opens a Zenoh session to it, subscribes to its telemetry and "
        f"status, sends `start` (the controllers run the simulated walk) and watches for "
        f"{length}. Then, one after the other and for as many ticks, the opensourceleg "
        "SDK's `SoftRealtimeLoop` at 1 kHz, as shipped and under SCHED_FIFO. Never two at "
        "once. Lateness is how long after its ideal time a tick woke; an overrun is a tick "
        f"more than {soft_realtime_loop.OVERRUN_THRESHOLD_US:g} µs late (the server's "
        "threshold). The last three columns say what else the machine did during each run "
        "(bench/background.py): CPU time of processes outside the bench's own (another "
        "session's tests, say), CPU time the hypervisor took (steal; 0 on bare metal), and "
        "other user processes under SCHED_FIFO or SCHED_RR seen during the run. A "
        "run with much of the first two, or any of the third, is not of the loop alone.",
    ]
    if loops.server.exited is not None:
        lines += [
            "",
            f"**The server exited {loops.server.duration_s:.1f} s after `start`** "
            f"({loops.server.exited}); its row and the latency are of the run until then.",
        ]
    if loops.duration_s < TARGET_OVERRUN_FREE_S:
        lines += [
            "",
            f"**Quick run**: each run lasted {loops.duration_s:g} s (`python -m bench "
            "--quick` or BENCH_QUICK=1), not the 5 minutes of `make bench`.",
        ]
    lines += [
        "",
        "| loop | ticks | lateness p50, µs | p99, µs | max, µs | overruns "
        "| other CPU, s | steal, s | other real-time processes |",
        "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | --- |",
        _server_row(loops.server, loops.server_background),
        *(_sdk_row(run, background) for run, background in loops.soft_realtime_loops),
        *(_floor_row(floor, background) for floor, background in loops.machine_floors),
        "",
        *_quiet_lines(loops),
        "",
        *_server_notes(loops.server),
        "",
        *_sdk_notes([run for run, _ in loops.soft_realtime_loops]),
        *_floor_notes(loops),
        "",
        "Targets on this machine, for the biartic server:",
        "",
        *target_lines(loops),
        "",
        *_latency_lines(loops.server),
    ]
    return lines
