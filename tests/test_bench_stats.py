"""The bench's pure helpers: the stdlib percentile of bench/osl_loop.py, seq gaps, verdicts.

bench/osl_loop.py runs in an environment without numpy's 2.x, so it has its own
percentile; it must agree with `bench.stats.Percentiles` (numpy's inverted CDF), or the
two loops of BENCHMARKS.md section 3 would be summarised differently. No timings here.
"""

from __future__ import annotations

import dataclasses

import msgspec
import pytest
from hypothesis import given
from hypothesis import strategies as st

from bench.background import Background
from bench.machine_floor import FloorReport, FloorResult
from bench.osl_loop import percentile, summarise
from bench.realtime_loops import RealtimeLoops
from bench.report_realtime import disturbances, realtime_lines, target_lines
from bench.server_loop import ServerLoopResult
from bench.stats import Percentiles
from bench.telemetry_watch import SeqGaps
from contract.messages import LoopTiming

lateness_lists_ns = st.lists(st.integers(min_value=-10_000, max_value=10**9), min_size=1)


@given(lateness_lists_ns)
def test_the_stdlib_percentiles_are_numpys_inverted_cdf(values_ns: list[int]) -> None:
    ours = summarise(values_ns, overrun_threshold_ns=500_000)
    numpys = Percentiles.of_ns(values_ns, limit_ns=500_000)
    assert ours["ticks"] == numpys.count
    assert ours["lateness_p50_us"] == numpys.p50_us
    assert ours["lateness_p99_us"] == numpys.p99_us
    assert ours["lateness_max_us"] == numpys.max_us
    assert ours["overruns"] == numpys.over_limit


def test_a_percentile_is_an_observed_value_not_an_interpolation() -> None:
    values = list(range(1, 101))  # 1..100
    assert percentile(values, 50.0) == 50
    assert percentile(values, 99.0) == 99
    assert percentile(values, 99.5) == 100
    assert percentile([7, 9], 50.0) == 7


def test_overruns_are_strictly_later_than_the_threshold() -> None:
    result = summarise([499_999, 500_000, 500_001, 2_000_000], overrun_threshold_ns=500_000)
    assert result["overruns"] == 2
    assert result["lateness_max_us"] == 2000.0


def test_no_values_is_an_error() -> None:
    with pytest.raises(ValueError, match="no values"):
        percentile([], 50.0)


def test_consecutive_seqs_have_no_gap() -> None:
    gaps = SeqGaps()
    for seq in range(1000, 1100):
        gaps.add(seq)
    assert (gaps.gaps, gaps.missing, gaps.out_of_order) == (0, 0, 0)


def test_gaps_count_the_breaks_and_the_seqs_they_skip() -> None:
    gaps = SeqGaps()
    for seq in (0, 1, 3, 4, 7, 8):
        gaps.add(seq)
    assert (gaps.gaps, gaps.missing, gaps.out_of_order) == (2, 3, 0)


def test_a_repeated_or_older_seq_is_out_of_order_not_a_gap() -> None:
    gaps = SeqGaps()
    for seq in (5, 6, 6, 4, 7):
        gaps.add(seq)
    assert (gaps.gaps, gaps.missing, gaps.out_of_order) == (0, 0, 2)


def _latency(p99_us: float) -> Percentiles:
    return Percentiles(
        count=1000,
        mean_us=p99_us / 2,
        p50_us=p99_us / 2,
        p99_us=p99_us,
        p999_us=p99_us,
        max_us=p99_us,
        limit_us=1000.0,
        over_limit=0,
    )


def _loops(
    duration_s: float, lateness_p99_us: float, overruns: int, latency_p99_us: float
) -> RealtimeLoops:
    timing = LoopTiming(
        ticks=round(duration_s * 1000) + 3000,
        lateness_p50_us=1.0,
        lateness_p99_us=lateness_p99_us,
        lateness_max_us=100.0,
        overruns=overruns,
        compute_p99_us=50.0,
    )
    server = ServerLoopResult(
        duration_s=duration_s,
        exited=None,
        startup_s=8.0,
        since_start=timing,
        window_overruns=overruns,
        worst_second=timing,
        worst_second_after_start_s=10.0,
        fault_after_start_s=None,
        realtime={"scheduler": "SCHED_FIFO 80", "cpu": "1", "memory_lock": "yes"},
        state="running",
        faults=(),
        telemetry_dropped=0,
        samples=1000,
        payloads=1000,
        largest_payload=1,
        seq_gaps=0,
        missing_ticks=0,
        out_of_order=0,
        latency_every=_latency(latency_p99_us),
        latency_newest=_latency(latency_p99_us),
    )
    return RealtimeLoops(duration_s, server, Background(0.0, 0.0, ()), [])


def test_a_five_minute_run_within_every_target_meets_them_all() -> None:
    lines = target_lines(_loops(300.0, lateness_p99_us=12.0, overruns=0, latency_p99_us=400.0))
    assert len(lines) == 3
    assert all("**met**" in line for line in lines)


def test_each_target_missed_is_said_plainly() -> None:
    lines = target_lines(_loops(300.0, lateness_p99_us=20.0, overruns=1, latency_p99_us=1000.0))
    assert all("**not met**" in line for line in lines)


def test_a_quick_run_cannot_meet_the_five_minute_overrun_target() -> None:
    quick = _loops(20.0, lateness_p99_us=12.0, overruns=0, latency_p99_us=400.0)
    lines = target_lines(quick)
    assert "**not tested**" in lines[1]
    assert "**met**" in lines[0]
    assert "**met**" in lines[2]
    timing = msgspec.structs.replace(quick.server.since_start, overruns=3)
    late = dataclasses.replace(quick, server=dataclasses.replace(quick.server, since_start=timing))
    lines = target_lines(late)
    assert "**not met**" in lines[1]


def test_a_run_is_quiet_below_two_percent_of_one_cpu() -> None:
    quiet = Background(other_cpu_s=5.9, steal_s=0.5, realtime_others=())
    assert disturbances("the run", quiet, duration_s=300.0) == []


def test_each_disturbance_of_a_run_is_named() -> None:
    busy = Background(other_cpu_s=6.0, steal_s=6.5, realtime_others=("python (4242)",))
    found = disturbances("the run", busy, duration_s=300.0)
    assert len(found) == 3
    assert "6.0 s of CPU" in found[0]
    assert "hypervisor took 6.5 s" in found[1]
    assert "python (4242)" in found[2]


def test_a_server_that_exits_early_misses_the_overrun_target() -> None:
    loops = _loops(300.0, lateness_p99_us=12.0, overruns=0, latency_p99_us=400.0)
    crashed = dataclasses.replace(
        loops.server, duration_s=120.0, exited="exit status 1, its last line: RuntimeError"
    )
    lines = target_lines(dataclasses.replace(loops, server=crashed))
    assert "**not met**" in lines[1]
    assert "exited 120 s after" in lines[1]


def _floor(overruns: int, idle_poll: bool) -> tuple[FloorResult, Background]:
    report = FloorReport(
        ticks=300_000,
        lateness_p50_us=0.1,
        lateness_p99_us=3.0,
        lateness_max_us=6000.0,
        overruns=overruns,
        realtime={"scheduler": "SCHED_FIFO 80"},
    )
    return FloorResult(idle_poll, report), Background(0.0, 0.0, ())


def test_overruns_are_set_beside_the_machines_own_floor() -> None:
    late = _loops(300.0, lateness_p99_us=2.0, overruns=40, latency_p99_us=400.0)
    alone = target_lines(late)[1]
    assert "**not met**" in alone
    assert "machine itself" not in alone
    floors = [_floor(37, idle_poll=True), _floor(900, idle_poll=False)]
    beside = target_lines(dataclasses.replace(late, machine_floors=floors))[1]
    assert "**not met**" in beside
    assert "overran 37 times" in beside
    rows = realtime_lines(dataclasses.replace(late, machine_floors=floors))
    assert sum(line.startswith("| machine floor") for line in rows) == 2


def test_the_recorder_target_needs_ten_minutes_and_every_tick() -> None:
    from bench.recorder_cost import RecorderCost, recorder_lines  # noqa: PLC0415

    ten = RecorderCost(
        session_s=600.2, cpu_percent=5.0, file_bytes=123_000_000, bytes_per_minute=12.3e6,
        samples=600_201, expected_samples=600_201, missing_ticks=0, complete=True,
    )  # fmt: skip
    assert "**met**" in recorder_lines(ten)[-1]
    short = dataclasses.replace(ten, samples=600_200)
    assert "**not met**" in recorder_lines(short)[-1]
    quick = dataclasses.replace(ten, session_s=30.0)
    assert "**not tested**" in recorder_lines(quick)[-1]
