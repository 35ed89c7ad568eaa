"""The server's parts with fixed inputs: parameter validation, the telemetry ring, the
loop statistics, the deadline clock and the real-time set-up's PM QoS request."""

from __future__ import annotations

import math
import os
import struct
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from contract.messages import TelemetrySample
from server.loop_stats import LoopStats
from server.params import (
    PARAM_SPECS,
    ControlParams,
    ParamUpdateError,
    apply_update,
    decode_update,
)
from server.realtime import CPU_LATENCY_DEVICE, DeadlineClock
from server.telemetry_ring import (
    COMPUTE_COLUMN,
    ESTOP_REQUESTS,
    LATENESS_COLUMN,
    TelemetryRing,
    samples_of_rows,
)


def _sample(seq: int) -> TelemetrySample:
    values: dict[str, object] = dict.fromkeys(TelemetrySample.__struct_fields__, 0.5)
    values |= {"seq": seq, "touchdown": seq % 2 == 0, "tick_monotonic_ns": 10**12 + seq}
    return TelemetrySample(**values)  # type: ignore[arg-type]


def test_update_applies_every_field_or_none() -> None:
    params = ControlParams()
    new = apply_update(params, {"kappa": 0.5, "user_mass_kg": 60})
    assert (new.kappa, new.user_mass_kg) == (0.5, 60.0)
    with pytest.raises(ParamUpdateError) as caught:
        apply_update(params, {"kappa": 0.5, "user_mass_kg": 1000, "mode": 1})
    assert set(caught.value.problems) == {"user_mass_kg", "mode"}


@given(st.sampled_from(list(PARAM_SPECS)), st.floats(allow_nan=True, allow_infinity=True))
def test_update_accepts_exactly_the_finite_values_in_range(name: str, value: float) -> None:
    spec = PARAM_SPECS[name]
    inside = math.isfinite(value) and spec.min <= value <= spec.max
    if inside:
        assert getattr(apply_update(ControlParams(), {name: value}), name) == value
    else:
        with pytest.raises(ParamUpdateError) as caught:
            apply_update(ControlParams(), {name: value})
        assert name in caught.value.problems


def test_decode_names_the_payload_for_broken_json() -> None:
    with pytest.raises(ParamUpdateError) as caught:
        decode_update(b'{"kappa": ')
    assert "payload" in caught.value.problems
    with pytest.raises(ParamUpdateError) as caught:  # JSON has no NaN: named by its key
        decode_update(b'{"kappa": NaN}')
    assert caught.value.problems == {"kappa": "must be finite, got nan"}
    with pytest.raises(ParamUpdateError):
        apply_update(ControlParams(), {})


def test_ring_round_trips_samples_in_order_and_counts_drops() -> None:
    ring = TelemetryRing(capacity=16)
    reader = TelemetryRing(name=ring.name)
    try:
        for seq in range(10):
            ring.write(_sample(seq), lateness_ns=seq * 1000, compute_ns=7)
        rows = reader.read_new()
        assert [s.seq for s in samples_of_rows(rows)] == list(range(10))
        assert samples_of_rows(rows)[3] == _sample(3)
        assert rows[4, LATENESS_COLUMN] == 4000
        assert rows[4, COMPUTE_COLUMN] == 7
        assert len(reader.read_new()) == 0
        for seq in range(10, 50):  # more than a ring: the oldest are lost and counted
            ring.write(_sample(seq), 0, 0)
        rows = reader.read_new()
        seqs = [s.seq for s in samples_of_rows(rows)]
        assert seqs == list(range(50 - 15, 50))
        assert reader.dropped == 25
        ring.request(ESTOP_REQUESTS)
        assert reader.requests(ESTOP_REQUESTS) == 1
    finally:
        reader.close()
        ring.close()


def test_loop_stats_percentiles_and_overruns() -> None:
    stats = LoopStats(period_s=0.001, overrun_threshold_s=0.0005)
    lateness_ns = np.array([1_000.0] * 98 + [600_000.0, 900_000.0])
    stats.add(lateness_ns, np.full(100, 20_000.0))
    last = stats.last_second()
    assert last.ticks == 100
    assert last.lateness_p50_us == pytest.approx(1.0)
    assert last.lateness_max_us == pytest.approx(900.0)
    assert last.overruns == 2
    total = stats.since_start()
    assert total.ticks == 100
    assert total.lateness_p50_us == 2.0  # upper edge of the 1 us bin
    assert total.overruns == 2
    for _ in range(30):  # the window keeps one second
        stats.add(np.full(100, 1_000.0), np.full(100, 20_000.0))
    assert stats.last_second().overruns == 0
    assert stats.since_start().overruns == 2


def test_deadline_clock_returns_at_deadlines_and_skips_missed_ones() -> None:
    clock = DeadlineClock(period_s=0.001)
    for _ in range(5):
        assert clock.wait() >= 0
    time.sleep(0.0045)  # at least four deadlines pass
    clock.wait()
    woke_ns = time.monotonic_ns()
    assert clock.skipped >= 3
    # the tick serves the newest deadline passed: its time is the wall clock's
    assert clock.deadline_index == 5 + clock.skipped
    deadline_ns = clock.start_ns + clock.deadline_index * 1_000_000
    assert deadline_ns <= woke_ns
    before = time.monotonic_ns()
    clock.wait()
    assert time.monotonic_ns() >= before  # and it goes on from the next deadline
    assert clock.deadline_index == 6 + clock.skipped


_HOLD_LATENCY = """
import sys
from server.realtime import hold_cpu_latency_zero
hold_cpu_latency_zero()
print("held", flush=True)
sys.stdin.readline()
"""


@pytest.mark.skipif(not os.access(CPU_LATENCY_DEVICE, os.R_OK | os.W_OK), reason="needs root")
def test_the_loop_process_holds_idle_cpus_at_zero_wake_up_latency() -> None:
    """While the request is held the kernel's CPU latency target reads 0 us."""
    child = subprocess.Popen(
        [sys.executable, "-c", _HOLD_LATENCY],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        cwd=Path(__file__).resolve().parents[1],
    )
    try:
        assert child.stdout is not None
        assert child.stdout.readline() == b"held\n"
        with open(CPU_LATENCY_DEVICE, "rb") as device:
            (target_us,) = struct.unpack("=i", device.read(4))
        assert target_us == 0
    finally:
        child.communicate(b"\n", timeout=10)
    assert child.returncode == 0


def test_the_derivative_filters_divide_a_stall_by_the_time_it_took() -> None:
    from server.sensing import FilteredDerivative  # noqa: PLC0415

    true_time, nominal = FilteredDerivative(0.001), FilteredDerivative(0.001)
    angle_rad = 0.0
    for _ in range(500):  # a ramp at 1 rad/s, sampled every tick
        angle_rad += 0.001
        true_time.update(angle_rad)
        nominal.update(angle_rad)
    angle_rad += 0.050  # the loop stalls 50 ms while the joint moves on
    true_time.update(angle_rad, 0.050)
    nominal.update(angle_rad)  # as if one period had passed
    assert true_time.velocity == pytest.approx(1.0, rel=1e-6)
    assert abs(true_time.acceleration) < 0.5
    assert nominal.velocity > 10.0  # what the loop made of a stall before
