"""Gait phase estimator (eq. (23) of Zeiss et al. 2020) on synthetic and recorded gyro signals."""

from __future__ import annotations

import csv
import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np
import numpy.typing as npt
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from server.phase import GaitPhaseEstimator, PhaseEstimatorConfig

FloatArray = npt.NDArray[np.float64]

TICK_S = 1.0e-3
NOISE_SD_RAD_S = 0.1
BOVI_CSV = (
    Path(__file__).resolve().parents[1].parent
    / "shared"
    / "data"
    / "gait"
    / "bovi2011_adult_gait_curves_by_speed.csv"
)

# Synthetic stride shape over the phase p in [0, 1), p = 0 at heel strike: a stance plateau,
# a heel-strike hump and a push-off hump, minus a swing lobe. It crosses zero upward near
# p = 0.98 with a slope close to that of recorded shank gyros. Strides are joined at
# mid-stance (p = 0.35), where the swing lobe has vanished, so that strides of different
# length and swing amplitude join without a jump.
_JOIN_PHASE = 0.35


def _periodic_gaussian(p: FloatArray, centre: float, width: float) -> FloatArray:
    return sum(
        (np.exp(-0.5 * ((p + k - centre) / width) ** 2) for k in (-1.0, 0.0, 1.0)),
        np.zeros_like(p),
    )


def _stride_shape_rad_s(p: FloatArray, swing_rad_s: FloatArray, dip_rad_s: float) -> FloatArray:
    p = np.mod(p, 1.0)
    return (
        1.0 * _periodic_gaussian(p, 0.35, 0.2)
        + 1.5 * _periodic_gaussian(p, 0.02, 0.04)
        + 1.0 * _periodic_gaussian(p, 0.55, 0.07)
        - swing_rad_s * _periodic_gaussian(p, 0.855, 0.07)
        # A short impact dip about 50 ms after the touchdown crossing.
        - dip_rad_s * _periodic_gaussian(p, 0.03, 0.008)
    )


def _touchdown_phase(swing_rad_s: float, dip_rad_s: float) -> float:
    """The end-of-swing upward zero crossing of the stride shape, by bisection."""
    low, high = 0.93, 0.999
    for _ in range(60):
        mid = 0.5 * (low + high)
        value = _stride_shape_rad_s(np.array([mid]), np.array([swing_rad_s]), dip_rad_s)[0]
        low, high = (mid, high) if value < 0.0 else (low, mid)
    return 0.5 * (low + high)


@dataclass(frozen=True)
class GyroSignal:
    t_s: FloatArray
    angular_velocity_rad_s: FloatArray
    touchdowns_s: FloatArray
    """The true (noise-free, unfiltered) end-of-swing zero crossings."""


def _synthetic_gait(
    stride_times_s: Sequence[float],
    swing_amplitudes_rad_s: Sequence[float],
    dip_rad_s: float = 0.0,
    stop_s: float = 0.0,
) -> GyroSignal:
    """Strides from mid-stance to mid-stance, then `stop_s` of standing still (zero)."""
    stride_s = np.asarray(stride_times_s, dtype=np.float64)
    swing_rad_s = np.asarray(swing_amplitudes_rad_s, dtype=np.float64)
    starts_s = np.concatenate(([0.0], np.cumsum(stride_s)))
    n_walk = round(starts_s[-1] / TICK_S)
    n_total = n_walk + round(stop_s / TICK_S)
    t_s = TICK_S * np.arange(n_total, dtype=np.float64)
    w = np.zeros(n_total)
    stride = np.searchsorted(starts_s, t_s[:n_walk], side="right") - 1
    p = _JOIN_PHASE + (t_s[:n_walk] - starts_s[stride]) / stride_s[stride]
    w[:n_walk] = _stride_shape_rad_s(p, swing_rad_s[stride], dip_rad_s)
    touchdowns_s = np.array(
        [
            start + (_touchdown_phase(a, dip_rad_s) - _JOIN_PHASE) * length
            for start, length, a in zip(starts_s[:-1], stride_s, swing_rad_s, strict=True)
        ]
    )
    return GyroSignal(t_s, w, touchdowns_s)


def _noisy(signal: GyroSignal, seed: int, bias_rad_s: float) -> GyroSignal:
    rng = np.random.default_rng(seed)
    noise = rng.normal(0.0, NOISE_SD_RAD_S, signal.t_s.size) + bias_rad_s
    return GyroSignal(signal.t_s, signal.angular_velocity_rad_s + noise, signal.touchdowns_s)


@dataclass(frozen=True)
class Trace:
    phase: FloatArray
    walking: npt.NDArray[np.bool_]
    touchdown_ticks: list[int]
    touchdowns_s: FloatArray
    """last_touchdown_s at each detection: the delay-compensated t_TD,i."""
    stride_time_s: FloatArray
    """stride_time_s after each tick."""


def _run(estimator: GaitPhaseEstimator, t_s: Sequence[float], w_rad_s: Sequence[float]) -> Trace:
    phase: list[float] = []
    walking: list[bool] = []
    stride_time_s: list[float] = []
    ticks: list[int] = []
    stamps: list[float] = []
    for tick, (t, w) in enumerate(zip(t_s, w_rad_s, strict=True)):
        phase.append(estimator.step(t, w))
        walking.append(estimator.walking)
        stride_time_s.append(estimator.stride_time_s)
        if estimator.touchdown_this_tick:
            ticks.append(tick)
            stamps.append(estimator.last_touchdown_s)
    return Trace(
        np.array(phase), np.array(walking), ticks, np.array(stamps), np.array(stride_time_s)
    )


def _run_signal(estimator: GaitPhaseEstimator, signal: GyroSignal) -> Trace:
    return _run(estimator, signal.t_s.tolist(), signal.angular_velocity_rad_s.tolist())


def _offsets_s(trace: Trace, signal: GyroSignal) -> FloatArray:
    """Detection minus truth, after checking each true touchdown was detected exactly once."""
    assert trace.touchdowns_s.size == signal.touchdowns_s.size
    offsets_s = trace.touchdowns_s - signal.touchdowns_s
    assert np.all(np.abs(offsets_s) < 0.02), offsets_s
    return offsets_s


def _random_gait(seed: int, dip_rad_s: float, stop_s: float) -> GyroSignal:
    rng = np.random.default_rng(seed)
    strides = 30
    return _synthetic_gait(
        rng.uniform(0.85, 1.45, strides).tolist(),
        rng.uniform(4.0, 8.0, strides).tolist(),
        dip_rad_s=dip_rad_s,
        stop_s=stop_s,
    )


SHALLOW_DIP_RAD_S = 2.0
"""Takes the signal to about -0.5 rad/s: noise crosses zero but the detector is not armed."""
DEEP_DIP_RAD_S = 4.0
"""Takes the signal to about -2.5 rad/s: arms the detector, so only the refractory time helps."""


@pytest.mark.parametrize("dip_rad_s", [0.0, SHALLOW_DIP_RAD_S, DEEP_DIP_RAD_S])
@pytest.mark.parametrize("bias_rad_s", [-0.05, 0.0, 0.05])
def test_synthetic_gyro_every_touchdown_detected_once(dip_rad_s: float, bias_rad_s: float) -> None:
    seed = 11 + int(dip_rad_s) + int(100 * bias_rad_s)
    signal = _noisy(_random_gait(seed, dip_rad_s, stop_s=5.0), seed, bias_rad_s)
    trace = _run_signal(GaitPhaseEstimator(PhaseEstimatorConfig(), 1.1), signal)

    offsets_s = _offsets_s(trace, signal)
    # Bound with the filter delay (4.0 ms) compensated; without it the mean would be ~+4 ms.
    assert abs(float(np.mean(offsets_s))) < 2.5e-3
    assert float(np.std(offsets_s)) < 1.5e-3
    assert float(np.max(np.abs(offsets_s))) < 6.0e-3


@pytest.mark.parametrize("dip_rad_s", [0.0, DEEP_DIP_RAD_S])
def test_synthetic_phase_in_range_monotonic_and_held_when_stopped(dip_rad_s: float) -> None:
    stop_s = 5.0
    signal = _noisy(_random_gait(23, dip_rad_s, stop_s), 23, 0.05)
    trace = _run_signal(GaitPhaseEstimator(PhaseEstimatorConfig(), 1.1), signal)

    assert np.all((trace.phase >= 0.0) & (trace.phase <= 1.0))
    bounds = [*trace.touchdown_ticks, trace.phase.size]
    for begin, end in itertools.pairwise(bounds):
        assert np.all(np.diff(trace.phase[begin:end]) >= 0.0)
    assert np.all(trace.phase[: trace.touchdown_ticks[0]] == 1.0)

    # Standing still: no touchdown, the phase reaches 1 after T_prev and stays there.
    stop_tick = signal.t_s.size - round(stop_s / TICK_S)
    assert trace.touchdown_ticks[-1] < stop_tick
    last_touchdown_s = float(trace.touchdowns_s[-1])
    held = signal.t_s > last_touchdown_s + trace.stride_time_s[-1]
    assert np.all(trace.phase[held] == 1.0)
    assert held[-1]
    walking_after_s = signal.t_s - last_touchdown_s
    assert not trace.walking[walking_after_s > 3.0].any()
    assert np.all(trace.walking[trace.touchdown_ticks[0] : stop_tick])


@pytest.mark.parametrize("tick_s", [1.0e-3, 7.0e-3])
def test_touchdown_on_a_ramp_is_stamped_at_the_unfiltered_crossing(tick_s: float) -> None:
    """The low-pass delays a ramp by exactly tau at any tick rate; the stamp undoes it."""
    crossing_s = 0.5 + 0.3 * tick_s  # between two ticks
    slope_rad_s2 = 20.0
    estimator = GaitPhaseEstimator(PhaseEstimatorConfig(), 1.0)
    for tick in range(round(0.7 / tick_s)):
        t_s = tick * tick_s
        estimator.step(t_s, slope_rad_s2 * (t_s - crossing_s))
        if estimator.touchdown_this_tick:
            break
    assert estimator.strides == 1
    assert estimator.last_touchdown_s == pytest.approx(crossing_s, abs=1e-9)


def test_refractory_time_is_what_rejects_a_deep_heel_strike_dip() -> None:
    """The deep dip re-arms the detector; with a negligible refractory time it double-triggers."""
    signal = _noisy(_random_gait(5, DEEP_DIP_RAD_S, stop_s=0.0), 5, 0.0)
    config = PhaseEstimatorConfig(min_stride_fraction=0.01)
    trace = _run_signal(GaitPhaseEstimator(config, 1.1), signal)
    assert trace.touchdowns_s.size > 1.5 * signal.touchdowns_s.size


def test_arming_hysteresis_alone_ignores_noise_around_zero() -> None:
    """With a negligible refractory time, only the arming threshold rejects the shallow dip."""
    signal = _noisy(_random_gait(7, SHALLOW_DIP_RAD_S, stop_s=0.0), 7, 0.05)
    hysteresis = PhaseEstimatorConfig(min_stride_fraction=0.01)
    _offsets_s(_run_signal(GaitPhaseEstimator(hysteresis, 1.1), signal), signal)

    no_hysteresis = PhaseEstimatorConfig(min_stride_fraction=0.01, swing_arm_threshold_rad_s=0.01)
    trace = _run_signal(GaitPhaseEstimator(no_hysteresis, 1.1), signal)
    assert trace.touchdowns_s.size > signal.touchdowns_s.size


# --- recorded gyro (Bovi et al. 2011 group means, test use only) ---------------------------

BOVI_CONDITIONS = ["XS", "S", "Natural", "M", "L"]


def _bovi_curve(condition: str) -> tuple[FloatArray, float]:
    """Shank angular velocity in our sign convention at 0..100 % of the stride, stride time."""
    if not BOVI_CSV.is_file():
        pytest.skip(f"reference gait data not present at {BOVI_CSV}")
    with BOVI_CSV.open(newline="") as f:
        rows = [r for r in csv.DictReader(f) if r["condition"] == condition]
    if len(rows) != 101:
        pytest.skip(f"condition {condition} not in {BOVI_CSV.name}")
    rows.sort(key=lambda r: float(r["gait_cycle_pct"]))
    # The file's sign is positive for forward shank rotation: the opposite of ours.
    w_rad_s = -np.deg2rad([float(r["shank_angvel_deg_s_derived"]) for r in rows])
    return w_rad_s, float(rows[0]["stride_time_s"])


def _end_of_swing_crossing(curve_rad_s: FloatArray) -> float:
    """Fraction of the stride at which the linearly interpolated curve last crosses zero upward."""
    k = int(np.flatnonzero((curve_rad_s[:-1] < 0.0) & (curve_rad_s[1:] >= 0.0))[-1])
    return float(k - curve_rad_s[k] / (curve_rad_s[k + 1] - curve_rad_s[k])) / 100.0


def _bovi_gait(condition: str, seed: int, strides: int = 30) -> GyroSignal:
    curve_rad_s, stride_time_s = _bovi_curve(condition)
    crossing = _end_of_swing_crossing(curve_rad_s)
    rng = np.random.default_rng(seed)
    stride_s = stride_time_s * (1.0 + rng.uniform(-0.03, 0.03, strides))
    starts_s = np.concatenate(([0.0], np.cumsum(stride_s)))
    t_s = TICK_S * np.arange(int(starts_s[-1] / TICK_S), dtype=np.float64)
    stride = np.searchsorted(starts_s, t_s, side="right") - 1
    pct = 100.0 * (t_s - starts_s[stride]) / stride_s[stride]
    w = np.interp(pct, np.arange(101.0), curve_rad_s)
    return GyroSignal(t_s, w, starts_s[:-1] + crossing * stride_s)


@pytest.mark.parametrize("condition", BOVI_CONDITIONS)
def test_recorded_gyro_every_touchdown_detected_once_and_phase_tracks(condition: str) -> None:
    seed = 100 + BOVI_CONDITIONS.index(condition)
    curve_rad_s, stride_time_s = _bovi_curve(condition)
    # Touchdown as the paper defines it: at the end of swing, shortly before heel strike.
    assert 0.9 < _end_of_swing_crossing(curve_rad_s) < 1.0
    bias_rad_s = float(np.random.default_rng(seed).uniform(-0.05, 0.05))
    signal = _noisy(_bovi_gait(condition, seed), seed, bias_rad_s)
    trace = _run_signal(GaitPhaseEstimator(PhaseEstimatorConfig(), stride_time_s), signal)

    offsets_s = _offsets_s(trace, signal)
    assert abs(float(np.mean(offsets_s))) < 2.5e-3
    assert float(np.std(offsets_s)) < 1.5e-3

    # Against the true phase of each stride (touchdown to touchdown), on the circle 0 == 1.
    true_s = signal.touchdowns_s
    inside = (signal.t_s >= true_s[1]) & (signal.t_s < true_s[-1])
    k = np.searchsorted(true_s, signal.t_s[inside], side="right") - 1
    true_phase = (signal.t_s[inside] - true_s[k]) / (true_s[k + 1] - true_s[k])
    error = np.abs(trace.phase[inside] - true_phase)
    assert float(np.max(np.minimum(error, 1.0 - error))) < 0.08
    before_touchdown = np.array(trace.touchdown_ticks[2:]) - 1
    assert np.all(trace.phase[before_touchdown] > 0.9)


# --- first stride, nominal stride time, stops, faults -------------------------------------


def test_first_stride_uses_nominal_then_the_measured_stride() -> None:
    signal = _synthetic_gait([1.2] * 4, [5.0] * 4)
    estimator = GaitPhaseEstimator(PhaseEstimatorConfig(), nominal_stride_time_s=1.0)
    assert estimator.phase == 1.0
    assert math.isnan(estimator.last_touchdown_s)
    t_s = signal.t_s.tolist()
    w = signal.angular_velocity_rad_s.tolist()
    first = int(np.searchsorted(signal.t_s, signal.touchdowns_s[0]))
    before = _run(estimator, t_s[:first], w[:first])
    assert np.all(before.phase == 1.0)
    assert not before.walking.any()
    assert before.touchdown_ticks == []
    assert estimator.strides == 0
    assert estimator.stride_time_s == 1.0

    # Detected a few ms after the crossing; T_prev is the nominal during the first stride.
    half = first + 500
    _run(estimator, t_s[first:half], w[first:half])
    assert estimator.strides == 1
    assert estimator.walking
    assert estimator.last_touchdown_s == pytest.approx(signal.touchdowns_s[0], abs=2e-3)
    assert estimator.phase == pytest.approx((t_s[half - 1] - estimator.last_touchdown_s) / 1.0)

    # A new speed before any measured stride: the new nominal is T_prev at once.
    estimator.set_nominal_stride_time(2.0)
    assert estimator.stride_time_s == 2.0
    second = int(np.searchsorted(signal.t_s, signal.touchdowns_s[1]))
    _run(estimator, t_s[half:second], w[half:second])
    assert estimator.phase == pytest.approx((t_s[second - 1] - estimator.last_touchdown_s) / 2.0)

    # After the second touchdown the measured stride replaces the nominal, for good.
    _run(estimator, t_s[second : second + 100], w[second : second + 100])
    assert estimator.strides == 2
    assert estimator.stride_time_s == pytest.approx(1.2, abs=2e-3)
    estimator.set_nominal_stride_time(0.8)
    assert estimator.stride_time_s == pytest.approx(1.2, abs=2e-3)


def test_phase_is_eq_23_of_time_since_touchdown() -> None:
    signal = _synthetic_gait([1.0] * 6, [6.0] * 6)
    estimator = GaitPhaseEstimator(PhaseEstimatorConfig(), 1.0)
    trace = _run_signal(estimator, signal)
    since_s = signal.t_s[trace.touchdown_ticks[-1] :] - trace.touchdowns_s[-1]
    expected = np.minimum(since_s / trace.stride_time_s[-1], 1.0)
    np.testing.assert_allclose(trace.phase[trace.touchdown_ticks[-1] :], expected, atol=1e-12)


def test_out_of_range_strides_are_not_used_as_t_prev() -> None:
    # Stride-to-stride intervals of the crossings: 1.0, 1.0, 0.874 (< min), 0.926, 1.0 s.
    config = PhaseEstimatorConfig(min_stride_time_s=0.9)
    signal = _synthetic_gait([1.0, 1.0, 1.0, 0.8, 1.0, 1.0], [5.0] * 6)
    trace = _run_signal(GaitPhaseEstimator(config, 1.0), signal)
    t_prev_s = trace.stride_time_s[trace.touchdown_ticks]
    np.testing.assert_allclose(t_prev_s, [1.0, 1.0, 1.0, 1.0, 0.926, 1.0], atol=3e-3)

    # Stopping for 5 s: walking ends after max_stride_time_s, and the first stride back
    # (a 5.x s "stride") keeps the previous T_prev.
    stop = _synthetic_gait([1.1] * 4, [5.0] * 4, stop_s=5.0)
    again = _synthetic_gait([1.1] * 4, [5.0] * 4)
    restart_s = stop.t_s[-1] + TICK_S
    t_s = np.concatenate((stop.t_s, again.t_s + restart_s))
    w = np.concatenate((stop.angular_velocity_rad_s, again.angular_velocity_rad_s))
    estimator = GaitPhaseEstimator(PhaseEstimatorConfig(), 1.0)
    trace = _run(estimator, t_s.tolist(), w.tolist())
    assert estimator.strides == 8
    assert not trace.walking[stop.t_s.size - 1]
    back = trace.touchdown_ticks[4]
    assert trace.touchdowns_s[4] - trace.touchdowns_s[3] > 3.0
    assert trace.stride_time_s[back] == pytest.approx(1.1, abs=3e-3)
    assert trace.walking[back]
    assert trace.phase[back] < 0.01


def test_non_finite_readings_are_as_if_not_taken() -> None:
    signal = _noisy(_synthetic_gait([1.1] * 5, [5.0] * 5), 3, 0.02)
    t_s = signal.t_s.tolist()
    w = signal.angular_velocity_rad_s.tolist()
    rng = np.random.default_rng(3)
    bad_ticks = sorted({int(i) for i in rng.integers(1, len(t_s), 300)})
    bad_values = [math.nan, math.inf, -math.inf, 1.0e9]
    corrupted = list(w)
    for n, tick in enumerate(bad_ticks):
        corrupted[tick] = bad_values[n % len(bad_values)]
    bad = set(bad_ticks)
    kept = [tick for tick in range(len(t_s)) if tick not in bad]

    faulty = _run(GaitPhaseEstimator(PhaseEstimatorConfig(), 1.1), t_s, corrupted)
    clean = _run(
        GaitPhaseEstimator(PhaseEstimatorConfig(), 1.1),
        [t_s[tick] for tick in kept],
        [w[tick] for tick in kept],
    )
    np.testing.assert_array_equal(faulty.phase[kept], clean.phase)
    np.testing.assert_array_equal(faulty.touchdowns_s, clean.touchdowns_s)
    assert faulty.touchdowns_s.size == signal.touchdowns_s.size
    # The phase still advances with time on the ticks whose reading was dropped.
    assert np.all(np.diff(faulty.phase[faulty.touchdown_ticks[-1] :]) >= 0.0)


def test_non_finite_time_holds_the_phase() -> None:
    estimator = GaitPhaseEstimator(PhaseEstimatorConfig(), 1.1)
    signal = _synthetic_gait([1.1] * 2, [5.0] * 2)
    trace = _run_signal(estimator, signal)
    assert estimator.step(math.nan, 1.0) == trace.phase[-1]
    assert estimator.step(math.inf, -5.0) == trace.phase[-1]
    assert not estimator.touchdown_this_tick


def test_reset_returns_to_the_initial_state() -> None:
    signal = _noisy(_synthetic_gait([1.0, 1.1, 1.2, 1.0], [5.0] * 4), 9, 0.0)
    used = GaitPhaseEstimator(PhaseEstimatorConfig(), 1.0)
    _run_signal(used, signal)
    used.set_nominal_stride_time(2.5)
    used.reset()
    assert (used.phase, used.strides, used.walking, used.stride_time_s) == (1.0, 0, False, 1.0)
    assert math.isnan(used.last_touchdown_s)
    again = _run_signal(used, signal)
    fresh = _run_signal(GaitPhaseEstimator(PhaseEstimatorConfig(), 1.0), signal)
    np.testing.assert_array_equal(again.phase, fresh.phase)
    np.testing.assert_array_equal(again.touchdowns_s, fresh.touchdowns_s)


# --- properties and configuration ----------------------------------------------------------

_readings = st.one_of(
    st.floats(-12.0, 12.0),
    st.floats(allow_nan=False, allow_infinity=False),
    st.sampled_from([math.nan, math.inf, -math.inf]),
)


@settings(max_examples=150, deadline=None, derandomize=True)
@given(
    segments=st.lists(st.tuples(_readings, st.integers(1, 60)), max_size=80),
    tick_s=st.floats(1.0e-4, 0.05),
    nominal_s=st.floats(0.4, 3.0),
    fraction=st.floats(0.05, 0.95),
    cutoff_Hz=st.floats(1.0, 400.0),
)
def test_phase_in_range_and_touchdowns_apart_for_any_input(
    segments: list[tuple[float, int]],
    tick_s: float,
    nominal_s: float,
    fraction: float,
    cutoff_Hz: float,
) -> None:
    config = PhaseEstimatorConfig(min_stride_fraction=fraction, lowpass_cutoff_Hz=cutoff_Hz)
    estimator = GaitPhaseEstimator(config, nominal_s)
    tick = 0
    for value, repeat in segments:
        for _ in range(repeat):
            previous_s = estimator.last_touchdown_s
            t_prev_s = estimator.stride_time_s
            phase = estimator.step(tick * tick_s, value)
            tick += 1
            assert 0.0 <= phase <= 1.0
            assert phase == estimator.phase
            assert config.min_stride_time_s <= estimator.stride_time_s <= config.max_stride_time_s
            if estimator.touchdown_this_tick and not math.isnan(previous_s):
                assert estimator.last_touchdown_s - previous_s >= fraction * t_prev_s


_FIELDS = [f.name for f in fields(PhaseEstimatorConfig)]


@settings(max_examples=60, derandomize=True)
@given(name=st.sampled_from(_FIELDS), value=st.sampled_from([math.nan, math.inf, -math.inf]))
def test_config_rejects_non_finite_values_naming_the_field(name: str, value: float) -> None:
    with pytest.raises(ValueError, match=name):
        PhaseEstimatorConfig(**{name: value})


@pytest.mark.parametrize(
    ("name", "value"),
    [
        ("swing_arm_threshold_rad_s", 0.0),
        ("swing_arm_threshold_rad_s", -1.0),
        ("crossing_threshold_rad_s", -1.0),
        ("crossing_threshold_rad_s", 1.5),
        ("lowpass_cutoff_Hz", 0.0),
        ("min_stride_fraction", 0.0),
        ("min_stride_fraction", 1.0),
        ("min_stride_time_s", 0.0),
        ("max_stride_time_s", 0.4),
    ],
)
def test_config_rejects_out_of_range_values_naming_the_field(name: str, value: float) -> None:
    with pytest.raises(ValueError, match=name):
        PhaseEstimatorConfig(**{name: value})


def test_stride_times_must_be_in_the_configured_range() -> None:
    with pytest.raises(ValueError, match="nominal_stride_time_s"):
        GaitPhaseEstimator(PhaseEstimatorConfig(), 0.1)
    estimator = GaitPhaseEstimator(PhaseEstimatorConfig(), 1.0)
    for bad_s in (math.nan, 3.5, 0.0):
        with pytest.raises(ValueError, match="stride_time_s"):
            estimator.set_nominal_stride_time(bad_s)
    assert estimator.stride_time_s == 1.0
