"""Stride-by-stride tracking metrics of one walking run, from telemetry columns.

One implementation serves `biartic simulate` and reports over recorded files, and every
metric that telemetry gives has one definition, from telemetry alone, so a recorded walk
and a simulated one read alike (a lab can only ever measure these). The simulator's ground
truth (`TruthColumns`) is optional and adds `TruthSummary`, whose metrics a recording
cannot have and whose names say so. Dataflow position: after the loop, on a run's
TelemetrySample stream (live or recorded).

Definitions (M_ref, M_P, F_B as in eq. (24)-(28) of Zeiss et al. 2020):

- Touchdown time: a tick flagged `touchdown` is where the detector fired; the phase-zero
  time it stamped, t_TD = t_s - gait_phase * stride_time_s (eq. 23 solved at that tick),
  is the touchdown time used below.
- Evaluated strides: the complete strides between consecutive detected touchdowns, except
  the first `warmup_strides`; evaluated ticks are the ticks of those strides.
- `strides`, `stride_time_s`: their count and mean duration (between touchdown times).
- `ankle_torque_peak_Nm`: mean over strides of the stride's largest M_ref.
- `ankle_torque_rmse_Nm`, `prosthesis_torque_rmse_Nm`: RMS of M_ankle - M_ref and of
  M_P - M_P,des over the evaluated ticks.
- `bowden_force_peak_N`: mean over strides of the stride's largest F_B,des.
- `bowden_force_rmse_N`: RMS of F_B - F_B,des over the ticks where F_B,des is at least
  half of its stride's peak; a stride whose peak is below 1 N adds no ticks, and with no
  ticks at all the value is 0.0 (there was nothing to track).
- `swing_knee_torque_max_Nm`, `swing_knee_torque_rms_Nm`: largest |M_knee| and its RMS over
  the swing ticks of the evaluated strides, swing being gait_phase >= `toe_off_phase` (the
  normative toe-off at the walk's speed, which a session file carries).
- `detected_touchdowns`: the detected touchdowns that start or end an evaluated stride
  (strides + 1; 0 without strides).
- With truth only (`TruthSummary`, in `biartic simulate` alone):
  `swing_knee_torque_true_stance_max_Nm`, `swing_knee_torque_true_stance_rms_Nm`, the same
  over the ticks of the evaluated strides at which the wearer's true stance is False; and,
  in the window from the first to the last of the `detected_touchdowns`, widened by
  `touchdown_tolerance_s` for the true heel strikes, `true_strides` (true heel strikes,
  each starting a stride; equal to `detected_touchdowns` when every heel strike is
  detected once). Each detected touchdown is paired with the nearest true heel strike
  within the tolerance, one detection per heel strike (the closest wins);
  `touchdown_offset_vs_true_ms_mean`/`_sd` (sample SD) are over the pairs, offset =
  detected - true. Unpaired heel strikes are `missed_touchdowns_vs_true`, unpaired
  detections `extra_touchdowns_vs_true`. A true heel strike's time is interpolated back
  from the true phase at its tick (the phase grows linearly within a stride).
- Per-phase bins: `phase_bins` equal bins of gait_phase over the evaluated ticks (phase 1
  in the last), RMS of M_P and F_B errors over every tick of the bin.
- Kappa blocks: runs of consecutive evaluated strides with the same constant kappa (a
  stride during which kappa changed belongs to none), each with the summary above.
Undefined values (no strides, an empty bin) are None, never NaN.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import msgspec
import numpy as np

from contract.columns import (
    BoolArray,
    FloatArray,
    TelemetryColumns,
    TruthColumns,
    columns_from_samples,
)
from contract.touchdowns import TouchdownSummary, heel_strike_t_s, touchdown_summary

BOWDEN_WINDOW_FRACTION = 0.5
BOWDEN_MIN_PEAK_N = 1.0

__all__ = [
    "KappaBlock",
    "PhaseBin",
    "StrideMetrics",
    "StrideRow",
    "TelemetryColumns",
    "TouchdownSummary",
    "TrackingSummary",
    "TruthColumns",
    "TruthSummary",
    "columns_from_samples",
    "stride_metrics",
]


class TrackingSummary(msgspec.Struct, frozen=True, kw_only=True):
    """Summary over a set of evaluated strides; see the module docstring."""

    strides: int
    stride_time_s: float | None
    ankle_torque_peak_Nm: float | None
    ankle_torque_rmse_Nm: float | None
    prosthesis_torque_rmse_Nm: float | None
    bowden_force_peak_N: float | None
    bowden_force_rmse_N: float | None
    swing_knee_torque_max_Nm: float | None
    swing_knee_torque_rms_Nm: float | None
    detected_touchdowns: int


class TruthSummary(msgspec.Struct, frozen=True, kw_only=True):
    """The metrics that need the simulator's ground truth; no recording has them."""

    swing_knee_torque_true_stance_max_Nm: float | None
    swing_knee_torque_true_stance_rms_Nm: float | None
    touchdowns: TouchdownSummary


class StrideRow(msgspec.Struct, frozen=True, kw_only=True):
    """One evaluated stride, a line of the per-stride table."""

    index: int
    """Detected stride number, 0 the first (warm-up strides included in the count)."""
    start_t_s: float
    duration_s: float
    kappa: float | None
    """None when kappa changed during the stride."""
    ankle_torque_ref_peak_Nm: float
    ankle_torque_rmse_Nm: float
    prosthesis_torque_rmse_Nm: float
    bowden_force_peak_N: float
    bowden_force_rmse_N: float | None
    """Over the half-peak window; None when the stride asked for less than 1 N."""


class PhaseBin(msgspec.Struct, frozen=True, kw_only=True):
    """Errors over the evaluated ticks whose gait_phase is in [phase_start, phase_end)."""

    phase_start: float
    phase_end: float
    ticks: int
    ankle_torque_ref_mean_Nm: float | None
    prosthesis_torque_rmse_Nm: float | None
    bowden_force_rmse_N: float | None


class KappaBlock(msgspec.Struct, frozen=True, kw_only=True):
    """Consecutive evaluated strides walked with one kappa."""

    kappa: float
    start_t_s: float
    end_t_s: float
    summary: TrackingSummary


class StrideMetrics(msgspec.Struct, frozen=True, kw_only=True):
    """Everything a stride report shows."""

    summary: TrackingSummary
    truth: TruthSummary | None
    """None without truth."""
    per_stride: tuple[StrideRow, ...]
    phase_bins: tuple[PhaseBin, ...]
    kappa_blocks: tuple[KappaBlock, ...]

    def to_dict(self) -> dict[str, object]:
        """Flat summary keys, the truth's keys only when there is truth, then the tables."""
        out: dict[str, object] = msgspec.to_builtins(self.summary)
        if self.truth is not None:
            out["swing_knee_torque_true_stance_max_Nm"] = (
                self.truth.swing_knee_torque_true_stance_max_Nm
            )
            out["swing_knee_torque_true_stance_rms_Nm"] = (
                self.truth.swing_knee_torque_true_stance_rms_Nm
            )
            out.update(msgspec.to_builtins(self.truth.touchdowns))
        for name in ("per_stride", "phase_bins", "kappa_blocks"):
            out[name] = msgspec.to_builtins(getattr(self, name))
        return out

    def telemetry_dict(self) -> dict[str, object]:
        """What telemetry alone gives: `summary` and the tables, as a report writes them."""
        return {
            name: msgspec.to_builtins(getattr(self, name))
            for name in ("summary", "per_stride", "phase_bins", "kappa_blocks")
        }


@dataclass(frozen=True, slots=True)
class _Stride:
    """Sums of one stride, so that any group of strides can be summarised without rework."""

    row: StrideRow
    ticks: int
    ankle_sq_Nm2: float
    prosthesis_sq_Nm2: float
    bowden_ticks: int
    bowden_sq_N2: float
    swing_ticks: int
    swing_knee_max_Nm: float
    swing_knee_sq_Nm2: float


def _float_or_none(value: float) -> float | None:
    return float(value) if math.isfinite(value) else None


def _rms(sum_sq: float, count: int) -> float | None:
    return math.sqrt(sum_sq / count) if count else None


def _mean(values: Sequence[float]) -> float | None:
    return float(np.mean(values)) if values else None


def stride_metrics(
    columns: TelemetryColumns,
    truth: TruthColumns | None = None,
    *,
    toe_off_phase: float,
    warmup_strides: int = 2,
    phase_bins: int = 10,
    touchdown_tolerance_s: float = 0.2,
) -> StrideMetrics:
    """The metrics of the module docstring; the truth adds only `StrideMetrics.truth`."""
    c = columns
    if truth is not None and not len(truth.phase) == len(truth.stance) == len(c):
        raise ValueError(f"truth columns do not match the {len(c)} telemetry ticks")
    ticks = np.flatnonzero(c.touchdown)
    td_t_s = c.t_s[ticks] - c.gait_phase[ticks] * c.stride_time_s[ticks]
    swing = c.gait_phase >= toe_off_phase
    first = max(warmup_strides, 0)
    strides = [
        _stride(c, swing, i, int(ticks[i]), int(ticks[i + 1]), float(td_t_s[i]), td_t_s[i + 1])
        for i in range(first, len(ticks) - 1)
    ]
    evaluated = slice(int(ticks[first]), int(ticks[-1])) if strides else slice(0, 0)
    truth_summary = None
    if truth is not None:
        knee = np.abs(c.knee_torque_Nm[evaluated][~truth.stance[evaluated]])
        true_t_s = heel_strike_t_s(c.t_s, truth)
        detected_t_s = td_t_s[first:] if strides else td_t_s[:0]
        truth_summary = TruthSummary(
            swing_knee_torque_true_stance_max_Nm=float(np.max(knee)) if len(knee) else None,
            swing_knee_torque_true_stance_rms_Nm=_rms(float(np.sum(knee**2)), len(knee)),
            touchdowns=touchdown_summary(detected_t_s, true_t_s, touchdown_tolerance_s),
        )
    return StrideMetrics(
        summary=_summary(strides),
        truth=truth_summary,
        per_stride=tuple(s.row for s in strides),
        phase_bins=_phase_bins(c, evaluated, phase_bins),
        kappa_blocks=_kappa_blocks(strides),
    )


def _stride(
    c: TelemetryColumns, swing: BoolArray, index: int, start: int, end: int, t0: float, t1: float
) -> _Stride:
    s = slice(start, end)
    ref = c.ankle_torque_ref_Nm[s]
    force_des = c.bowden_force_des_N[s]
    ankle_sq = float(np.sum((c.ankle_torque_Nm[s] - ref) ** 2))
    prosthesis_sq = float(np.sum((c.prosthesis_torque_Nm[s] - c.prosthesis_torque_des_Nm[s]) ** 2))
    force_peak = float(np.max(force_des))
    bowden_err = c.bowden_force_N[s] - force_des
    if force_peak >= BOWDEN_MIN_PEAK_N:
        bowden_err = bowden_err[force_des >= BOWDEN_WINDOW_FRACTION * force_peak]
    else:
        bowden_err = bowden_err[:0]
    bowden_sq = float(np.sum(bowden_err**2))
    knee = np.abs(c.knee_torque_Nm[s][swing[s]])
    kappa = c.kappa[s]
    n = end - start
    row = StrideRow(
        index=index,
        start_t_s=t0,
        duration_s=float(t1 - t0),
        kappa=float(kappa[0]) if np.all(kappa == kappa[0]) else None,
        ankle_torque_ref_peak_Nm=float(np.max(ref)),
        ankle_torque_rmse_Nm=math.sqrt(ankle_sq / n),
        prosthesis_torque_rmse_Nm=math.sqrt(prosthesis_sq / n),
        bowden_force_peak_N=force_peak,
        bowden_force_rmse_N=_rms(bowden_sq, len(bowden_err)),
    )
    return _Stride(
        row=row,
        ticks=n,
        ankle_sq_Nm2=ankle_sq,
        prosthesis_sq_Nm2=prosthesis_sq,
        bowden_ticks=len(bowden_err),
        bowden_sq_N2=bowden_sq,
        swing_ticks=len(knee),
        swing_knee_max_Nm=float(np.max(knee)) if len(knee) else -math.inf,
        swing_knee_sq_Nm2=float(np.sum(knee**2)),
    )


def _summary(strides: Sequence[_Stride]) -> TrackingSummary:
    ticks = sum(s.ticks for s in strides)
    bowden_ticks = sum(s.bowden_ticks for s in strides)
    swing_ticks = sum(s.swing_ticks for s in strides)
    bowden_rmse = _rms(sum(s.bowden_sq_N2 for s in strides), bowden_ticks)
    return TrackingSummary(
        strides=len(strides),
        stride_time_s=_mean([s.row.duration_s for s in strides]),
        ankle_torque_peak_Nm=_mean([s.row.ankle_torque_ref_peak_Nm for s in strides]),
        ankle_torque_rmse_Nm=_rms(sum(s.ankle_sq_Nm2 for s in strides), ticks),
        prosthesis_torque_rmse_Nm=_rms(sum(s.prosthesis_sq_Nm2 for s in strides), ticks),
        bowden_force_peak_N=_mean([s.row.bowden_force_peak_N for s in strides]),
        bowden_force_rmse_N=(bowden_rmse or 0.0) if strides else None,
        swing_knee_torque_max_Nm=_float_or_none(
            max((s.swing_knee_max_Nm for s in strides), default=-math.inf)
        ),
        swing_knee_torque_rms_Nm=_rms(sum(s.swing_knee_sq_Nm2 for s in strides), swing_ticks),
        detected_touchdowns=len(strides) + 1 if strides else 0,
    )


def _phase_bins(c: TelemetryColumns, evaluated: slice, bins: int) -> tuple[PhaseBin, ...]:
    phase = c.gait_phase[evaluated]
    index = np.clip((phase * bins).astype(np.int64), 0, bins - 1)

    def per_bin(values: FloatArray) -> FloatArray:
        return np.bincount(index, weights=values, minlength=bins).astype(np.float64)

    count = np.bincount(index, minlength=bins)
    ref = per_bin(c.ankle_torque_ref_Nm[evaluated])
    prosthesis = per_bin(
        (c.prosthesis_torque_Nm[evaluated] - c.prosthesis_torque_des_Nm[evaluated]) ** 2
    )
    bowden = per_bin((c.bowden_force_N[evaluated] - c.bowden_force_des_N[evaluated]) ** 2)
    return tuple(
        PhaseBin(
            phase_start=k / bins,
            phase_end=(k + 1) / bins,
            ticks=int(count[k]),
            ankle_torque_ref_mean_Nm=float(ref[k] / count[k]) if count[k] else None,
            prosthesis_torque_rmse_Nm=_rms(float(prosthesis[k]), int(count[k])),
            bowden_force_rmse_N=_rms(float(bowden[k]), int(count[k])),
        )
        for k in range(bins)
    )


def _kappa_blocks(strides: Sequence[_Stride]) -> tuple[KappaBlock, ...]:
    runs: list[tuple[float, list[_Stride]]] = []
    for s in strides:
        kappa = s.row.kappa
        if kappa is None:
            runs.append((math.nan, []))  # kappa changed mid-stride: it ends the run
        elif runs and runs[-1][0] == kappa:
            runs[-1][1].append(s)
        else:
            runs.append((kappa, [s]))
    return tuple(
        KappaBlock(
            kappa=kappa,
            start_t_s=run[0].row.start_t_s,
            end_t_s=run[-1].row.start_t_s + run[-1].row.duration_s,
            summary=_summary(run),
        )
        for kappa, run in runs
        if run
    )
