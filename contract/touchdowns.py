"""Detected touchdowns against the simulator's true heel strikes.

Only a simulated run has the truth, so this part of the stride metrics stands apart; the
definitions (window, pairing, offsets) are in `contract.metrics`. Dataflow position: after
the loop, beside `contract.metrics`.
"""

from __future__ import annotations

import msgspec
import numpy as np

from contract.columns import FloatArray, TruthColumns


class TouchdownSummary(msgspec.Struct, frozen=True, kw_only=True):
    """Detected touchdowns against the true heel strikes, as defined in contract.metrics.

    The number of detections is the telemetry's `TrackingSummary.detected_touchdowns`."""

    true_strides: int
    touchdown_offset_vs_true_ms_mean: float | None
    touchdown_offset_vs_true_ms_sd: float | None
    missed_touchdowns_vs_true: int
    extra_touchdowns_vs_true: int


def heel_strike_t_s(t_s: FloatArray, truth: TruthColumns) -> FloatArray:
    """t of phase 0 for each heel-strike tick k: t_k - phase_k / (phase rate after k)."""
    k = truth.heel_strike_ticks[truth.heel_strike_ticks < len(t_s) - 1]
    rate_per_s = (truth.phase[k + 1] - truth.phase[k]) / (t_s[k + 1] - t_s[k])
    return np.asarray(t_s[k] - truth.phase[k] / rate_per_s, dtype=np.float64)


def touchdown_summary(
    detected_t_s: FloatArray, true_t_s: FloatArray, tolerance_s: float
) -> TouchdownSummary:
    """Pair the window's detected touchdowns one to one with true heel strikes."""
    if len(detected_t_s):
        low, high = detected_t_s[0] - tolerance_s, detected_t_s[-1] + tolerance_s
        true = np.sort(true_t_s[(true_t_s >= low) & (true_t_s <= high)])
    else:
        true = true_t_s[:0]
    paired: dict[int, float] = {}
    if len(true):
        after = np.searchsorted(true, detected_t_s)
        before = np.clip(after - 1, 0, len(true) - 1)
        after = np.clip(after, 0, len(true) - 1)
        closer_after = np.abs(true[after] - detected_t_s) < np.abs(true[before] - detected_t_s)
        nearest = np.where(closer_after, after, before)
        offsets = detected_t_s - true[nearest]
        # Closest pairs first: a heel strike keeps the detection nearest to it.
        for k in np.argsort(np.abs(offsets), kind="stable"):
            if abs(offsets[k]) <= tolerance_s:
                paired.setdefault(int(nearest[k]), float(offsets[k]))
    offsets_ms = [1e3 * offset for offset in paired.values()]
    return TouchdownSummary(
        true_strides=len(true),
        touchdown_offset_vs_true_ms_mean=float(np.mean(offsets_ms)) if offsets_ms else None,
        touchdown_offset_vs_true_ms_sd=(
            float(np.std(offsets_ms, ddof=1)) if len(offsets_ms) > 1 else None
        ),
        missed_touchdowns_vs_true=len(true) - len(paired),
        extra_touchdowns_vs_true=len(detected_t_s) - len(paired),
    )
