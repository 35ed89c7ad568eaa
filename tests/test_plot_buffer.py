"""The console's rolling window and its min/max decimation."""

from __future__ import annotations

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from console.plot_buffer import minmax_decimate


def test_a_one_tick_spike_survives_decimation() -> None:
    x = np.arange(5000, dtype=np.float64) * 0.001
    y = np.zeros((5000, 2))
    y[3141, 0] = 100.0
    y[777, 1] = -40.0
    dx, dy = minmax_decimate(x, y, buckets=150)
    assert len(dx) == 300
    assert dy[:, 0].max() == 100.0
    assert dy[:, 1].min() == -40.0
    assert np.all(np.diff(dx) >= 0)


def test_short_windows_pass_unchanged() -> None:
    x = np.arange(10.0)
    y = np.arange(20.0).reshape(10, 2)
    dx, dy = minmax_decimate(x, y, buckets=150)
    assert np.array_equal(dx, x)
    assert np.array_equal(dy, y)


def test_nan_is_ignored_unless_a_bucket_is_all_nan() -> None:
    x = np.arange(1000.0)
    y = np.ones((1000, 1))
    y[0:5, 0] = np.nan
    y[500:510, 0] = np.nan  # one whole bucket of 10
    dx, dy = minmax_decimate(x, y, buckets=100)
    assert np.isnan(dy[100:102, 0]).all()
    assert np.nanmax(dy) == 1.0
    assert dx[0] == 0.0


@given(st.lists(st.floats(-1e6, 1e6), min_size=301, max_size=3000), st.integers(5, 150))
def test_decimation_keeps_the_extremes(values: list[float], buckets: int) -> None:
    y = np.array(values)[:, None]
    x = np.arange(len(values), dtype=float)
    _, dy = minmax_decimate(x, y, buckets)
    kept = y[len(values) - (len(values) // buckets) * buckets :] if len(values) > 2 * buckets else y
    assert dy.max() == kept.max()
    assert dy.min() == kept.min()


def test_rolling_columns_keep_the_newest_samples_in_order_across_the_wrap() -> None:
    import msgspec  # noqa: PLC0415

    from console.plot_buffer import RollingColumns  # noqa: PLC0415
    from contract.messages import TelemetrySample  # noqa: PLC0415

    base = dict.fromkeys(TelemetrySample.__struct_fields__, 0.0) | {"touchdown": False}
    template = msgspec.convert(base | {"seq": 0, "tick_monotonic_ns": 0}, TelemetrySample)
    columns = RollingColumns(capacity=100)
    for start in range(0, 250, 30):  # batches that straddle the ring's end
        batch = [
            msgspec.structs.replace(template, seq=k, t_s=k * 0.001, gait_phase=k)
            for k in range(start, min(start + 30, 250))
        ]
        columns.extend(batch)
    rows = columns.window(1.0)
    phases = rows[:, columns.index["gait_phase"]]
    assert list(phases) == list(range(150, 250))
    assert len(columns.window(0.0105)) == 11  # the last 10.5 ms: 11 ticks
