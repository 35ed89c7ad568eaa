"""BENCHMARKS.md §8, the CAN rig, rendered from `bench.can_rig.CanRigResult`.

Every sentence that compares, or says how busy the machine was, is computed from the
numbers beside it.
"""

from __future__ import annotations

import statistics

from bench.background import Background
from bench.can_backend_cycle import PERIOD_S, BackendCycleResult
from bench.can_rig import CanRigResult
from bench.can_rig_loop import RigRun
from bench.report_realtime import QUIET_SHARE
from bench.stats import Percentiles
from contract.messages import LoopTiming
from drivers.can import bus_load
from drivers.can.bus_load import frame_bits

HEADING = "## 8. The CAN rig"
FRAME_KINDS = (
    ("SYNC", 0),
    ("heartbeat (NMT state)", 1),
    ("RPDO1, a 4-byte sensor frame", 4),
    ("TPDO1, the IMU frame", 6),
    ("TPDO2", 8),
)


def _pct(share: float) -> str:
    return f"{100 * share:.1f} %"


def _load_lines(r: CanRigResult) -> list[str]:
    rows = [*r.loads, r.one_bus]
    frames = [
        f"| {name} | {n} | {frame_bits(n)} | {frame_bits(n, True)} "
        f"| {frame_bits(n)}-{frame_bits(n, True)} |"
        for name, n in FRAME_KINDS
    ]
    table = [
        f"| {c.name} | {c.bitrate // 1000} kbit/s | {c.frames_per_cycle():.1f} "
        f"| {c.bits():.1f} | {c.bits(True):.1f} | {c.capacity_bits:.0f} "
        f"| {_pct(c.share())} - {_pct(c.share(True))} "
        f"| {c.sync_to_answers_us():.0f} - {c.sync_to_answers_us(True):.0f} |"
        for c in rows
    ]
    worst_drain = max(r.loads, key=lambda c: c.sync_to_answers_us(True))
    fits = all(c.share(True) < 1.0 for c in r.loads)
    both = r.one_bus
    budget = r.drain_budget_us
    over = worst_drain.sync_to_answers_us(True) > budget
    return [
        "### Bus load per channel",
        "",
        f"What {r.config.name} puts on each channel per 1 ms cycle (drivers/can/bus_load.py): "
        "SYNC on every channel; per drive RPDO1 (4 bytes), TPDO1 (6) and TPDO2 (8); one "
        "frame per sensor node, of its DBC message's length; heartbeats of one byte "
        "(the master's on the drives' channel, each drive's) amortised over their "
        "periods; no EMCY and no SDO, as in normal operation. A CAN 2.0A frame of n data "
        f"bytes is {bus_load.STANDARD_FIXED_BITS} + 8 n bits from SOF to EOF plus "
        f"{bus_load.INTERFRAME_BITS} of interframe space; stuffing adds none (nominal) to "
        f"floor(({bus_load.STANDARD_STUFFED_BITS} + 8 n - 1) / 4) bits (worst case). At "
        "1 Mbit/s a bit is 1 µs:",
        "",
        "| frame | data bytes | bits, nominal | bits, worst case | µs at 1 Mbit/s |",
        "| --- | ---: | ---: | ---: | ---: |",
        *frames,
        "",
        "| channel | bitrate | frames per cycle | bits, nominal | bits, worst case "
        "| capacity, bits | load | SYNC to last answer, µs |",
        "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |",
        *table,
        "",
        "The last column is the least time from the start of SYNC to the end of the "
        "cycle's last TPDO or sensor frame, all back to back, which is what the drain "
        f"waits for (the RPDOs go after it). {'Each channel' if fits else 'Not every channel'} "
        f"fits its cycle even at worst-case stuffing; on one bus the same frames take "
        f"{_pct(both.share())} of the cycle nominally and {_pct(both.share(True))} at worst, "
        f"so one bus {'cannot carry' if both.share(True) >= 1.0 else 'could carry'} the "
        "cycle with any margin, and its answers alone would take "
        f"{both.sync_to_answers_us():.0f}-{both.sync_to_answers_us(True):.0f} µs after "
        f"SYNC. With two channels the drives' answers are on the wire for "
        f"{worst_drain.sync_to_answers_us():.0f}-{worst_drain.sync_to_answers_us(True):.0f} "
        f"µs after SYNC, against a drain budget of {budget} µs (`can.master."
        "drain_budget_us`)"
        + (
            ": at worst-case stuffing the last TPDO can miss its cycle's drain and is "
            "read one cycle later, before a drive's own SYNC-to-TPDO delay is counted."
            if over
            else "."
        ),
    ]


def _row(name: str, p: Percentiles) -> str:
    return (
        f"| {name} | {p.count:,} | {p.p50_us:.1f} | {p.p99_us:.1f} | {p.p999_us:.1f} "
        f"| {p.max_us:.1f} |"
    )


def _names(b: Background) -> str:
    others = list(b.realtime_others)
    return ", ".join(others[:3]) + (f" and {len(others) - 3} more" if len(others) > 3 else "")


def _background(b: Background) -> str:
    other = "n/a" if b.other_cpu_s is None else f"{b.other_cpu_s:.1f}"
    steal = "n/a" if b.steal_s is None else f"{b.steal_s:.1f}"
    return f"{other} | {steal} | {_names(b) or 'none'}"


def disturbances(name: str, b: Background, duration_s: float) -> list[str]:
    """What kept one run from being quiet (as bench/report_realtime.py says it, with
    at most three of the other real-time processes named); empty if it was quiet."""
    limit_s = QUIET_SHARE * duration_s
    found = []
    if b.other_cpu_s is not None and b.other_cpu_s >= limit_s:
        found.append(f"other processes used {b.other_cpu_s:.1f} s of CPU during {name}")
    if b.steal_s is not None and b.steal_s >= limit_s:
        found.append(f"the hypervisor took {b.steal_s:.1f} s of CPU during {name}")
    if b.realtime_others:
        count = len(b.realtime_others)
        found.append(
            f"{count} other real-time process{'es' if count > 1 else ''} "
            f"({_names(b)}) ran during {name}"
        )
    return found


def _quiet(found: list[str]) -> str:
    if not found:
        return "The machine was quiet (other CPU time and steal under 2 % of one CPU)."
    return "**The machine was not quiet**: " + "; ".join(found) + "."


def _cycle_lines(c: BackendCycleResult) -> list[str]:
    rows = [
        _row("whole cycle: `sync` + 6 reads + 2 `command_current`, wall", c.whole),
        _row("... this thread's CPU time", c.whole_cpu),
        _row("`backend.sync(t_s)`: SYNC, heartbeat, drain", c.sync),
    ]
    if c.sync_complete is not None:
        rows.append(_row("... in cycles whose every frame came in time", c.sync_complete))
    rows += [
        _row("6 reads + 2 `command_current` (RPDO1 sent)", c.reads_writes),
        _row("this process's wake-up lateness", c.lateness),
    ]
    expected = c.cycles * c.expected_per_cycle
    fault = "The backend latched no fault."
    if c.fault:
        why = (
            " (EMCY 0x8130: the drive missed the master's heartbeat for longer than its "
            "0x1016 timeout)"
            if "0x8130" in c.fault
            else ""
        )
        fault = (
            f"The backend latched `{c.fault}` during the run{why}, after which every RPDO "
            "carried zero torque; the cycle's work stayed the same."
        )
    duration_s = c.cycles * PERIOD_S
    return [
        "### The backend's cycle against `biartic emulate`",
        "",
        "bench/can_backend_cycle.py: the CAN backend brought up as the loop does it (open, "
        f"configure, calibrate, enable: {c.bring_up_s:.2f} s) against `biartic emulate` "
        f"in other processes, then {c.cycles:,} cycles after 1,000 of warm-up, each at a "
        "1 ms deadline of the loop's `DeadlineClock`: `backend.sync(t_s)`, one `read()` "
        "of each of the six devices, `command_current(0.0)` of both drives. This process "
        "ran at normal priority with the garbage collector off. Microseconds:",
        "",
        "| what | cycles | p50 | p99 | p99.9 | max |",
        "| --- | ---: | ---: | ---: | ---: | ---: |",
        *rows,
        "",
        f"{c.incomplete_cycles:,} of {c.cycles:,} drains ended at the {c.drain_budget_us} µs "
        f"budget with some of the cycle's {c.expected_per_cycle} frames still out "
        f"({c.missing_frames:,} of {expected:,} frames, {100 * c.missing_frames / expected:.1f} %"
        "; a late frame is drained in a later cycle). The drain polls with `recv(0)` until "
        "the last expected frame is in, so its time is mostly the wait for the emulator's "
        f"answers, and it is CPU time too ({c.whole_cpu.p50_us:.0f} µs of CPU at the median "
        f"cycle, {c.whole.p50_us:.0f} µs of wall time): the codecs' own share is a few "
        "microseconds (§7), the six reads and two RPDOs "
        f"{c.reads_writes.p50_us:.0f} µs at the median. "
        f"{fault} The emulator: {c.emulator_summary or 'no summary'}. "
        + _quiet(disturbances("the cycle's run", c.background, duration_s)),
    ]


def _timing_row(name: str, t: LoopTiming, background: str) -> str:
    return (
        f"| {name} | {t.ticks:,} | {t.lateness_p50_us:.1f} | {t.lateness_p99_us:.1f} "
        f"| {t.lateness_max_us:.1f} | {t.overruns} | {t.compute_p99_us:.0f} | {background} |"
    )


def _rig_rows(run: RigRun, name: str) -> list[str]:
    s = run.server
    background = _background(run.background)
    return [
        _timing_row(f"{name}, idle", s.idle, background),
        _timing_row(f"{name}, idle then running", s.whole, background),
    ]


def _ages(run: RigRun) -> str:
    ages = run.server.sample_age_ms
    if not ages:
        return "no sample age reported"
    return (
        f"the oldest device's newest sample was {statistics.median(ages):.1f} ms old at the "
        f"median status and {max(ages):.1f} ms at most"
    )


def _faults(run: RigRun) -> str:
    faults = run.server.faults
    if not faults:
        return "no fault"
    shown = "; ".join(f"`{f}`" for f in faults[:3])
    more = f" and {len(faults) - 3} more" if len(faults) > 3 else ""
    return f"{len(faults)} fault{'s' if len(faults) > 1 else ''}: {shown}{more}"


def _rig_notes(run: RigRun, name: str) -> str:
    s = run.server
    walking = s.whole.overruns - s.idle.overruns
    return (
        f"{name}: first status {s.startup_s:.1f} s after launch; `calibrate` answered "
        f'"{s.calibrate}", `start` "{s.started}"; state `{s.state}` at the end; '
        f"{_faults(run)}; {walking} of its {s.whole.overruns} overruns came after `start`; "
        f"{_ages(run)}; the worst second woke {s.worst_second.lateness_max_us:.0f} µs late "
        f"at most; {s.telemetry_dropped} telemetry samples dropped."
    )


def _loop_lines(r: CanRigResult) -> list[str]:
    loop = r.loop
    can, sim = loop.can, loop.sim
    slowest = max(r.loads, key=lambda c: c.sync_to_answers_us(True))
    floor = loop.floor.report
    phase = loop.phase_s
    rt = can.server.realtime
    setup = f"{rt.get('scheduler', '?')}, CPU {rt.get('cpu', '?')}"
    found = disturbances("the CAN run", can.background, 2 * phase)
    found += disturbances("the simulated run", sim.background, 2 * phase)
    found += disturbances("the floor run", loop.floor_background, 2 * phase)
    delta = can.server.whole.compute_p99_us - sim.server.whole.compute_p99_us
    late, short, bad = can.server.bus_counts
    floor_row = _timing_row(
        "machine floor: the loop's clock with no work",
        LoopTiming(
            ticks=floor.ticks,
            lateness_p50_us=floor.lateness_p50_us,
            lateness_p99_us=floor.lateness_p99_us,
            lateness_max_us=floor.lateness_max_us,
            overruns=floor.overruns,
            compute_p99_us=0.0,
        ),
        _background(loop.floor_background),
    )
    return [
        "### The server's loop on the emulated rig",
        "",
        "bench/can_rig_loop.py: `biartic server --config` on a copy of "
        "examples/rig-emulated.toml with channels of its own, against `biartic emulate`, "
        "then `biartic server --sim`; each "
        f"{phase:g} s idle (zero current; the CAN rig's ticks still send SYNC, drain and "
        f"write both RPDOs), then `start` and {phase:g} s running; then bench/machine_floor.py "
        f"for {2 * phase:g} s. Loop {setup} as the server sets it up. The rows are the "
        "server's own `loop_since_start` at the end of the idle phase and at the end "
        "(percentiles are upper edges of 1 µs bins); compute is wake-up to commands written. "
        "The last three columns: CPU time of processes outside the bench, steal, and "
        "other real-time processes during the run (bench/background.py).",
        "",
        "| loop | ticks | lateness p50, µs | p99, µs | max, µs | overruns | compute p99, µs "
        "| other CPU, s | steal, s | other real-time processes |",
        "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | --- |",
        *_rig_rows(can, "emulated CAN rig"),
        *_rig_rows(sim, "simulated rig"),
        floor_row,
        "",
        "- " + _rig_notes(can, "Emulated CAN rig"),
        f"  The emulator: {can.emulator_summary or 'no summary'}.",
        "- " + _rig_notes(sim, "Simulated rig"),
        "",
        f"The CAN tick's compute p99 is {delta:+.0f} µs against the simulated rig's: the "
        "drain's wait for this cycle's frames, up to its budget of "
        f"{r.drain_budget_us} µs, is inside the tick, and on the real bus the {slowest.name}' "
        f"answers alone take {slowest.sync_to_answers_us():.0f}-"
        f"{slowest.sync_to_answers_us(True):.0f} µs of wire after SYNC (the bus-load table), "
        "so there too the CAN tick waits for about half of its millisecond. "
        f"At the end the CAN server's status (`drivers`) counted {late} frames not in by "
        f"the end of their cycle's drain, in {short} of its {can.server.whole.ticks:,} "
        f"cycles, and {bad} bad frames; a late frame is read a cycle later, and a device "
        "that gives none in 5 ticks is `stale_sensor`. "
        f"Load average {', '.join(f'{x:.2f}' for x in loop.load_before)} at the start, "
        f"{', '.join(f'{x:.2f}' for x in loop.load_after)} at the end. " + _quiet(found),
    ]


def can_rig_lines(r: CanRigResult) -> list[str]:
    return [
        HEADING,
        "",
        "The CAN rig of examples/rig-emulated.toml (docs/hardware.md): what its frames "
        "take of each bus, what the backend's cycle costs against the emulated rig, and "
        "the server's loop on it beside the simulated rig.",
        "",
        *_load_lines(r),
        "",
        *_cycle_lines(r.cycle),
        "",
        *_loop_lines(r),
    ]
