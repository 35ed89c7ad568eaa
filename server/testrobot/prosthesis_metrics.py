"""What the run of the prosthesis on the robot records, and the knee's motion per stride.

The robot's metrics are those of `run_testrobot` (server/testrobot/simulate.py); the
prosthesis's are `contract.metrics.stride_metrics` on the stack's telemetry, with the
robot's truth: its heel strikes are the belt's first touch of the foot after a swing, its
stance the ticks the belt carries the foot. The knee's motion is cut at the same heel
strikes: stance from a heel strike to the foot's last touch, swing from there on.
Dataflow position: after the loop of server/testrobot/prosthesis_run.py.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from contract.metrics import TruthColumns

MIN_SWING_s = 0.1
"""A touch counts as a heel strike only after this long without contact: the foot's
bounces at contact are not strides."""
LOADING_RESPONSE_FRACTION = 0.5
"""The stance knee's flexion peak is the largest knee angle in this first part of stance
(loading response, before the knee extends in mid-stance)."""


@dataclass(frozen=True, slots=True)
class KneeStride:
    """The knee's motion in one stride between true heel strikes, in degrees (flexion +)."""

    start_t_s: float
    stance_s: float
    stance_min_deg: float
    stance_max_deg: float
    stance_flexion_peak_deg: float
    swing_min_deg: float
    swing_max_deg: float


KNEE_FIELDS = (
    "stance_min_deg", "stance_max_deg", "stance_flexion_peak_deg", "swing_min_deg",
    "swing_max_deg", "stance_s",
)  # fmt: skip
"""Of each `KneeStride`, what `knee_summary` averages."""


def heel_strike_ticks(contact: NDArray[np.bool_], period_s: float) -> NDArray[np.int64]:
    """The ticks at which the belt touches the foot after at least MIN_SWING_s off it."""
    gap = round(MIN_SWING_s / period_s)
    starts = np.flatnonzero(contact[1:] & ~contact[:-1]) + 1
    ends = np.flatnonzero(~contact[1:] & contact[:-1]) + 1  # first tick off the belt
    keep = []
    for start in starts.tolist():
        before = ends[ends <= start]
        if not len(before) or start - int(before[-1]) >= gap:
            keep.append(start)
    return np.asarray(keep, dtype=np.int64)


def truth_columns(
    contact: NDArray[np.bool_], period_s: float, stride_time_s: float
) -> TruthColumns:
    """The robot's truth for `stride_metrics`: phase 0 at each heel strike, growing at
    the references' stride rate (before the first, counted back from it)."""
    strikes = heel_strike_ticks(contact, period_s)
    n = len(contact)
    ticks = np.arange(n)
    if len(strikes):
        last = np.searchsorted(strikes, ticks, side="right") - 1
        since = (ticks - strikes[np.maximum(last, 0)]) * period_s / stride_time_s
        phase = np.where(last >= 0, since, np.mod(since, 1.0))
    else:
        phase = np.mod(ticks * period_s / stride_time_s, 1.0)
    return TruthColumns(
        phase=phase.astype(np.float64),
        stance=contact.astype(np.bool_),
        heel_strike_ticks=strikes,
    )


def knee_strides(
    knee_rad: NDArray[np.float64],
    contact: NDArray[np.bool_],
    strikes: NDArray[np.int64],
    period_s: float,
    first: int = 0,
) -> tuple[KneeStride, ...]:
    """The knee per complete stride between consecutive heel strikes, from `first` on."""
    out = []
    deg = np.degrees(knee_rad)
    for i in range(first, len(strikes) - 1):
        start, end = int(strikes[i]), int(strikes[i + 1])
        off = np.flatnonzero(contact[start:end])
        toe_off = start + int(off[-1]) + 1 if len(off) else start + 1
        stance, swing = deg[start:toe_off], deg[toe_off:end]
        if not len(swing):
            continue
        early = stance[: max(1, round(LOADING_RESPONSE_FRACTION * len(stance)))]
        out.append(
            KneeStride(
                start_t_s=start * period_s,
                stance_s=len(stance) * period_s,
                stance_min_deg=float(stance.min()),
                stance_max_deg=float(stance.max()),
                stance_flexion_peak_deg=float(early.max()),
                swing_min_deg=float(swing.min()),
                swing_max_deg=float(swing.max()),
            )
        )
    return tuple(out)


def knee_summary(strides: tuple[KneeStride, ...]) -> dict[str, float | None]:
    """Each field's mean over the strides (None without strides), keyed `knee_<field>`."""
    out: dict[str, float | None] = {}
    for name in KNEE_FIELDS:
        values = [getattr(s, name) for s in strides]
        mean = float(np.mean(values)) if values else math.nan
        out[f"knee_{name}"] = mean if math.isfinite(mean) else None
    return out


def rms(values: NDArray[np.float64]) -> float:
    return float(np.sqrt(np.mean(np.square(values))))
