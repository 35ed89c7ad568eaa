"""Stride metrics (contract.metrics) on synthetic telemetry with known errors and touchdowns."""

from __future__ import annotations

import itertools
import json
import math
from collections.abc import Sequence
from dataclasses import replace

import numpy as np
import numpy.typing as npt
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from contract.messages import TelemetrySample
from contract.metrics import (
    TelemetryColumns,
    TruthColumns,
    columns_from_samples,
    stride_metrics,
)

FloatArray = npt.NDArray[np.float64]

TICK_S = 1e-3
STRIDE_TICKS = 1000
TOE_OFF = 0.6
ANKLE_LEVER_M = 0.05


def _phase(n: int, touchdowns: Sequence[int], stride_s: float = 1.0) -> FloatArray:
    """Eq. (23) on the ticks: (t - t_TD) / T, held at 1; 1 before the first touchdown."""
    phase = np.ones(n)
    bounds = [*touchdowns, n]
    for start, end in itertools.pairwise(bounds):
        phase[start:end] = np.minimum(np.arange(end - start) * TICK_S / stride_s, 1.0)
    return phase


def _reference_Nm(phase: FloatArray) -> FloatArray:
    """A plantarflexion hump in stance, a small dorsiflexion torque in swing."""
    stance = 120.0 * np.sin(np.pi * np.minimum(phase, TOE_OFF) / TOE_OFF)
    swing = -10.0 * np.sin(np.pi * (phase - TOE_OFF) / (1.0 - TOE_OFF))
    return np.where(phase < TOE_OFF, stance, swing)


def synthetic(
    touchdowns: Sequence[int],
    n: int,
    kappa: float | FloatArray = 0.3,
    *,
    ankle_error_Nm: float = 0.0,
    prosthesis_error_Nm: float = 0.0,
    bowden_error_N: float = 0.0,
) -> TelemetryColumns:
    """Telemetry of a tracker with constant errors; allocation as eq. (25)-(26)."""
    phase = _phase(n, touchdowns)
    ref = _reference_Nm(phase)
    k = np.broadcast_to(np.asarray(kappa, dtype=np.float64), (n,)).copy()
    positive = ref > 0.0
    prosthesis_des = np.where(positive, (1.0 - k) * ref, ref)
    bowden_des = np.where(positive, k * ref / ANKLE_LEVER_M, 0.0)
    touchdown = np.zeros(n, dtype=np.bool_)
    touchdown[list(touchdowns)] = True
    return TelemetryColumns(
        t_s=np.arange(n, dtype=np.float64) * TICK_S,
        gait_phase=phase,
        touchdown=touchdown,
        stride_time_s=np.ones(n),
        kappa=k,
        ankle_torque_ref_Nm=ref,
        ankle_torque_Nm=ref + ankle_error_Nm,
        prosthesis_torque_des_Nm=prosthesis_des,
        prosthesis_torque_Nm=prosthesis_des + prosthesis_error_Nm,
        bowden_force_des_N=bowden_des,
        bowden_force_N=bowden_des + bowden_error_N,
        knee_torque_Nm=np.where(phase < TOE_OFF, 50.0, np.where(phase < 0.7, 9.0, 7.0)),
    )


def regular(strides: int = 8, first: int = 100) -> tuple[list[int], int]:
    touchdowns = [first + STRIDE_TICKS * i for i in range(strides + 1)]
    return touchdowns, touchdowns[-1] + 300


def test_perfect_tracker_has_zero_errors() -> None:
    touchdowns, n = regular()
    m = stride_metrics(synthetic(touchdowns, n), toe_off_phase=TOE_OFF)
    s = m.summary
    assert s.strides == 6  # 8 complete strides, 2 of warm-up
    assert s.stride_time_s == pytest.approx(1.0)
    assert s.ankle_torque_rmse_Nm == 0.0
    assert s.prosthesis_torque_rmse_Nm == 0.0
    assert s.bowden_force_rmse_N == 0.0
    assert s.ankle_torque_peak_Nm == pytest.approx(120.0, rel=1e-4)
    assert s.bowden_force_peak_N == pytest.approx(0.3 * 120.0 / ANKLE_LEVER_M, rel=1e-4)
    assert [row.index for row in m.per_stride] == [2, 3, 4, 5, 6, 7]
    assert all(b.prosthesis_torque_rmse_Nm == 0.0 for b in m.phase_bins)
    assert sum(b.ticks for b in m.phase_bins) == 6 * STRIDE_TICKS
    assert s.detected_touchdowns == 7  # those that start or end an evaluated stride
    assert m.truth is None


def test_constant_offsets_give_their_rmse() -> None:
    touchdowns, n = regular()
    columns = synthetic(
        touchdowns, n, ankle_error_Nm=3.0, prosthesis_error_Nm=-2.0, bowden_error_N=5.0
    )
    s = stride_metrics(columns, toe_off_phase=TOE_OFF).summary
    assert s.ankle_torque_rmse_Nm == pytest.approx(3.0)
    assert s.prosthesis_torque_rmse_Nm == pytest.approx(2.0)
    assert s.bowden_force_rmse_N == pytest.approx(5.0)
    bins = stride_metrics(columns, toe_off_phase=TOE_OFF).phase_bins
    assert [b.prosthesis_torque_rmse_Nm for b in bins] == pytest.approx([2.0] * 10)


@settings(max_examples=25, deadline=None)
@given(
    offset=st.floats(-50.0, 50.0),
    strides=st.integers(3, 8),
    warmup=st.integers(0, 2),
    first=st.integers(1, 900),
)
def test_rmse_of_a_constant_offset_is_its_magnitude(
    offset: float, strides: int, warmup: int, first: int
) -> None:
    touchdowns, n = regular(strides, first)
    columns = synthetic(touchdowns, n, prosthesis_error_Nm=offset)
    m = stride_metrics(columns, toe_off_phase=TOE_OFF, warmup_strides=warmup)
    assert m.summary.strides == strides - warmup
    assert m.summary.prosthesis_torque_rmse_Nm == pytest.approx(abs(offset), abs=1e-9)


def test_bowden_rmse_only_counts_the_half_peak_window() -> None:
    touchdowns, n = regular()
    columns = synthetic(touchdowns, n)
    des = columns.bowden_force_des_N
    high = des >= 0.5 * 0.3 * 120.0 / ANKLE_LEVER_M * (1.0 - 1e-6)
    # 4 N error in the window, a large one outside it (also in swing, where F_B,des = 0).
    columns = replace(columns, bowden_force_N=des + np.where(high, 4.0, 80.0))
    assert stride_metrics(columns, toe_off_phase=TOE_OFF).summary.bowden_force_rmse_N == (
        pytest.approx(4.0)
    )


def test_no_bowden_demand_gives_zero_bowden_rmse() -> None:
    touchdowns, n = regular()
    columns = synthetic(touchdowns, n, kappa=0.0, bowden_error_N=3.0)
    m = stride_metrics(columns, toe_off_phase=TOE_OFF)
    assert m.summary.bowden_force_peak_N == 0.0
    assert m.summary.bowden_force_rmse_N == 0.0
    assert all(row.bowden_force_rmse_N is None for row in m.per_stride)


def test_warmup_strides_and_ticks_before_the_first_touchdown_are_skipped() -> None:
    touchdowns, n = regular()
    columns = synthetic(touchdowns, n)
    error = np.zeros(n)
    error[: touchdowns[2]] = 100.0  # before the first touchdown and in the 2 warm-up strides
    error[touchdowns[-1] :] = 100.0  # the incomplete stride at the end
    columns = replace(columns, prosthesis_torque_Nm=columns.prosthesis_torque_des_Nm + error)
    assert stride_metrics(columns, toe_off_phase=TOE_OFF).summary.prosthesis_torque_rmse_Nm == 0.0
    with_warmup = stride_metrics(columns, toe_off_phase=TOE_OFF, warmup_strides=0).summary
    assert with_warmup.strides == 8
    assert with_warmup.prosthesis_torque_rmse_Nm == pytest.approx(100.0 * math.sqrt(2 / 8))


def test_stride_time_is_the_mean_duration_between_touchdowns() -> None:
    touchdowns = [100, 1100, 2100, 3000, 4200, 5300]
    m = stride_metrics(synthetic(touchdowns, 5500), toe_off_phase=TOE_OFF)
    assert [row.duration_s for row in m.per_stride] == pytest.approx([0.9, 1.2, 1.1])
    assert m.summary.stride_time_s == pytest.approx(3.2 / 3)
    assert m.per_stride[0].start_t_s == pytest.approx(2.1)


def _truth(heel_strikes: Sequence[int], n: int, toe_off: float = 0.7) -> TruthColumns:
    phase = _phase(n, heel_strikes)
    return TruthColumns(
        phase=phase, stance=phase < toe_off, heel_strike_ticks=np.asarray(heel_strikes)
    )


def test_swing_is_from_the_toe_off_phase_and_the_truth_adds_true_stance_figures() -> None:
    touchdowns, n = regular()
    columns = synthetic(touchdowns, n)
    alone = stride_metrics(columns, toe_off_phase=TOE_OFF)
    assert alone.summary.swing_knee_torque_max_Nm == 9.0  # swing from phase 0.6 on
    truth = _truth(touchdowns, n, toe_off=0.7)
    with_truth = stride_metrics(columns, truth, toe_off_phase=TOE_OFF)
    assert with_truth.summary == alone.summary  # the truth changes no telemetry metric
    assert with_truth.kappa_blocks == alone.kappa_blocks
    assert with_truth.truth is not None
    assert with_truth.truth.swing_knee_torque_true_stance_max_Nm == 7.0  # true swing from 0.7
    assert with_truth.truth.swing_knee_torque_true_stance_rms_Nm == pytest.approx(7.0)


def test_touchdowns_pair_with_heel_strikes_missed_and_extra() -> None:
    heel_strikes = [80 + STRIDE_TICKS * i for i in range(10)]
    n = heel_strikes[-1] + 500
    detected = [hs + 20 for hs in heel_strikes]  # 20 ms late
    detected.remove(heel_strikes[5] + 20)  # missed
    detected = sorted([*detected, heel_strikes[6] + 520])  # extra, mid-stride
    m = stride_metrics(synthetic(detected, n), _truth(heel_strikes, n), toe_off_phase=TOE_OFF)
    assert m.truth is not None
    t = m.truth.touchdowns
    # Window: the third detection (2.1 s) to the last (9.1 s); heel strikes 2.08 ... 9.08 s.
    assert m.summary.detected_touchdowns == 8
    assert t.true_strides == 8
    assert t.missed_touchdowns_vs_true == 1
    assert t.extra_touchdowns_vs_true == 1
    assert t.touchdown_offset_vs_true_ms_mean == pytest.approx(20.0)
    assert t.touchdown_offset_vs_true_ms_sd == pytest.approx(0.0, abs=1e-9)


def test_a_heel_strike_keeps_only_its_closest_detection() -> None:
    heel_strikes = [80 + STRIDE_TICKS * i for i in range(8)]
    n = heel_strikes[-1] + 500
    offsets_ticks = [10, 30, 10, 30, 10, 30, 10, 30]
    detected = [hs + o for hs, o in zip(heel_strikes, offsets_ticks, strict=True)]
    detected = sorted([*detected, heel_strikes[4] + 150])  # a second, later one
    m = stride_metrics(synthetic(detected, n), _truth(heel_strikes, n), toe_off_phase=TOE_OFF)
    assert m.truth is not None
    t = m.truth.touchdowns
    assert (t.true_strides, m.summary.detected_touchdowns) == (6, 7)
    assert (t.missed_touchdowns_vs_true, t.extra_touchdowns_vs_true) == (0, 1)
    paired = [10.0, 30.0, 10.0, 30.0, 10.0, 30.0]
    assert t.touchdown_offset_vs_true_ms_mean == pytest.approx(20.0)
    assert t.touchdown_offset_vs_true_ms_sd == pytest.approx(float(np.std(paired, ddof=1)))


def test_kappa_blocks_group_strides_of_constant_kappa() -> None:
    touchdowns, n = regular(strides=9)
    kappa = np.full(n, 0.3)
    kappa[touchdowns[5] + 400 :] = 0.6  # changes during stride 5
    m = stride_metrics(synthetic(touchdowns, n, kappa), toe_off_phase=TOE_OFF)
    assert [row.kappa for row in m.per_stride] == [0.3, 0.3, 0.3, None, 0.6, 0.6, 0.6]
    blocks = m.kappa_blocks
    assert [(b.kappa, b.summary.strides) for b in blocks] == [(0.3, 3), (0.6, 3)]
    assert [b.summary.detected_touchdowns for b in blocks] == [4, 4]
    assert blocks[1].summary.bowden_force_peak_N == pytest.approx(0.6 * 120.0 / ANKLE_LEVER_M)
    assert blocks[0].start_t_s == pytest.approx(2.1)
    assert blocks[0].end_t_s == pytest.approx(5.1)


def test_to_dict_is_flat_json_without_nan() -> None:
    touchdowns, n = regular()
    d = stride_metrics(synthetic(touchdowns, n), toe_off_phase=TOE_OFF).to_dict()
    assert d["strides"] == 6
    assert type(d["prosthesis_torque_rmse_Nm"]) is float
    assert d["detected_touchdowns"] == 7
    assert "true_strides" not in d  # no truth, no truth keys
    assert not [key for key in d if "true" in key]
    assert len(d["per_stride"]) == 6  # type: ignore[arg-type]
    json.dumps(d, allow_nan=False)


def test_too_few_touchdowns_give_none_not_nan() -> None:
    columns = synthetic([100, 1100], 1500)  # one stride, all warm-up
    truth = _truth([80, 1080], 1500)
    d = stride_metrics(columns, truth, toe_off_phase=TOE_OFF).to_dict()
    assert d["strides"] == 0
    assert d["detected_touchdowns"] == 0
    assert d["stride_time_s"] is None
    assert d["bowden_force_rmse_N"] is None
    assert d["swing_knee_torque_max_Nm"] is None
    assert d["swing_knee_torque_true_stance_max_Nm"] is None
    assert d["swing_knee_torque_true_stance_rms_Nm"] is None
    assert d["touchdown_offset_vs_true_ms_mean"] is None
    json.dumps(d, allow_nan=False)


def _sample(seq: int, touchdown: bool) -> TelemetrySample:
    return TelemetrySample(
        seq=seq,
        t_s=seq * TICK_S,
        gait_phase=0.1 * seq,
        touchdown=touchdown,
        stride_time_s=1.1,
        ankle_angle_rad=0.0,
        ankle_angle_ref_rad=0.0,
        normative_torque_Nm=0.0,
        ankle_torque_ref_Nm=10.0 + seq,
        ankle_torque_Nm=9.0 + seq,
        prosthesis_torque_des_Nm=7.0,
        prosthesis_torque_Nm=6.5,
        bowden_force_des_N=60.0,
        bowden_force_N=58.0,
        knee_torque_Nm=2.0,
        knee_angle_rad=0.0,
        shank_angular_velocity_rad_s=0.0,
        prosthesis_current_A=0.0,
        bowden_current_A=0.0,
        kappa=0.3,
    )


def test_columns_from_samples() -> None:
    columns = columns_from_samples([_sample(0, False), _sample(1, True), _sample(2, False)])
    assert len(columns) == 3
    assert columns.touchdown.dtype == np.bool_
    assert columns.touchdown.tolist() == [False, True, False]
    assert columns.ankle_torque_ref_Nm.tolist() == [10.0, 11.0, 12.0]
    assert columns.t_s.tolist() == pytest.approx([0.0, 0.001, 0.002])
    assert len(columns_from_samples([])) == 0


def test_mismatched_column_lengths_are_rejected() -> None:
    touchdowns, n = regular()
    columns = synthetic(touchdowns, n)
    with pytest.raises(ValueError, match="length"):
        replace(columns, kappa=columns.kappa[:-1])
    with pytest.raises(ValueError, match="truth"):
        stride_metrics(columns, _truth(touchdowns, n - 1), toe_off_phase=TOE_OFF)
