"""Tracking metrics of a test-robot run, from its RobotSample telemetry alone.

One definition for every reader of the robot's telemetry: `biartic report` on a session
file, and the offline run (server/testrobot/simulate.py) when it reports from samples.
The robot is the one of Richter et al. 2014, its coordinates those of contract/testrobot.py.
Dataflow position: after the loop, on a run's RobotSample stream (live or recorded).

Definitions:

- Tracking errors: e_1 = q1_d - q1 (`carriage_ref_m - carriage_m`, the error the
  sliding surface of eq. (22) is built on) in mm, and e_2 = q2_d - q2 in deg.
- `hip_vertical_rmse_mm`, `thigh_angle_rmse_deg`: RMS of e_1 and e_2 over every tick;
  `..._stance`: over the ticks whose load cell reads a ground force (`stance`, the phase
  index i_g = 0 of sec. 3.5); None without such ticks.
- Strides: from a tick where the reference's `gait_phase` wraps (drops below the phase of
  the tick before) to the next such tick; the ticks before the first wrap and after the
  last one are no complete stride and are in no row.
- Per stride: its largest ground force F_GV, the RMS of e_1 and e_2, its stance ticks,
  and the operator's bias on q1_d at its start.
- `ground_force_peak_N`: the mean of the per-stride peaks over the last
  `settled_strides` strides (the landing has settled there, as in the offline run);
  `ground_force_max_N` the largest reading of the whole run.
- `knee_angle_min_deg`, `knee_angle_max_deg`: the extremes of q3 (flexion positive).
- `vertical_voltage_max_V`, `rotary_voltage_max_V`: the largest |u1| and |u2| commanded.
- A non-finite reading (a broken sensor, the tick a fault latched) is left out of every
  metric it would enter; `nonfinite_ticks` counts the ticks with one.
Undefined values (no ticks, no strides, no stance) are None, never NaN.
"""

from __future__ import annotations

import itertools
import math
import operator
from collections.abc import Sequence
from dataclasses import dataclass

import msgspec
import numpy as np
from numpy.typing import NDArray

from contract.testrobot import RobotSample

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

SETTLED_STRIDES = 3
"""The last strides whose force peaks make `ground_force_peak_N`."""
_M_TO_MM = 1000.0
_FIELDS = (
    "t_s",
    "gait_phase",
    "stance",
    "carriage_ref_m",
    "carriage_m",
    "thigh_angle_ref_rad",
    "thigh_angle_rad",
    "knee_angle_rad",
    "ground_force_N",
    "vertical_voltage_V",
    "rotary_voltage_V",
    "vertical_bias_m",
)


@dataclass(frozen=True, slots=True)
class RobotColumns:
    """The RobotSample fields the metrics need, one array per field, one row per tick."""

    t_s: FloatArray
    gait_phase: FloatArray
    stance: BoolArray
    carriage_ref_m: FloatArray
    carriage_m: FloatArray
    thigh_angle_ref_rad: FloatArray
    thigh_angle_rad: FloatArray
    knee_angle_rad: FloatArray
    ground_force_N: FloatArray
    vertical_voltage_V: FloatArray
    rotary_voltage_V: FloatArray
    vertical_bias_m: FloatArray

    def __post_init__(self) -> None:
        lengths = {name: len(getattr(self, name)) for name in _FIELDS}
        if len(set(lengths.values())) > 1:
            raise ValueError(f"robot columns differ in length: {lengths}")

    def __len__(self) -> int:
        return len(self.t_s)

    @property
    def hip_vertical_error_mm(self) -> FloatArray:
        """e_1 = q1_d - q1 in mm."""
        return _M_TO_MM * (self.carriage_ref_m - self.carriage_m)

    @property
    def thigh_angle_error_deg(self) -> FloatArray:
        """e_2 = q2_d - q2 in deg."""
        return np.degrees(self.thigh_angle_ref_rad - self.thigh_angle_rad)


def robot_columns(samples: Sequence[RobotSample]) -> RobotColumns:
    """Columns of a sample sequence (one pass over the samples, then numpy)."""
    row = operator.attrgetter(*_FIELDS)
    table = np.array([row(s) for s in samples], dtype=np.float64).reshape(-1, len(_FIELDS))

    def column(name: str) -> FloatArray:
        return np.ascontiguousarray(table[:, _FIELDS.index(name)])

    return RobotColumns(
        t_s=column("t_s"),
        gait_phase=column("gait_phase"),
        stance=column("stance") != 0.0,
        carriage_ref_m=column("carriage_ref_m"),
        carriage_m=column("carriage_m"),
        thigh_angle_ref_rad=column("thigh_angle_ref_rad"),
        thigh_angle_rad=column("thigh_angle_rad"),
        knee_angle_rad=column("knee_angle_rad"),
        ground_force_N=column("ground_force_N"),
        vertical_voltage_V=column("vertical_voltage_V"),
        rotary_voltage_V=column("rotary_voltage_V"),
        vertical_bias_m=column("vertical_bias_m"),
    )


class RobotStrideRow(msgspec.Struct, frozen=True, kw_only=True):
    """One complete stride of the reference, a line of the per-stride table."""

    index: int
    """0 the first complete stride."""
    start_t_s: float
    duration_s: float
    ground_force_peak_N: float | None
    hip_vertical_rmse_mm: float | None
    thigh_angle_rmse_deg: float | None
    stance_ticks: int
    vertical_bias_mm: float | None
    """The operator's bias on q1_d at the stride's first tick."""


class RobotSummary(msgspec.Struct, frozen=True, kw_only=True):
    """The whole run's metrics; see the module docstring."""

    ticks: int
    stance_ticks: int
    strides: int
    hip_vertical_rmse_mm: float | None
    hip_vertical_rmse_mm_stance: float | None
    thigh_angle_rmse_deg: float | None
    thigh_angle_rmse_deg_stance: float | None
    knee_angle_min_deg: float | None
    knee_angle_max_deg: float | None
    ground_force_peak_N: float | None
    ground_force_max_N: float | None
    vertical_voltage_max_V: float | None
    rotary_voltage_max_V: float | None
    nonfinite_ticks: int


class RobotMetrics(msgspec.Struct, frozen=True, kw_only=True):
    """Everything a test robot's report shows."""

    summary: RobotSummary
    per_stride: tuple[RobotStrideRow, ...]

    def to_dict(self) -> dict[str, object]:
        return {
            "summary": msgspec.to_builtins(self.summary),
            "per_stride": msgspec.to_builtins(self.per_stride),
        }


def stride_bounds(columns: RobotColumns) -> list[tuple[int, int]]:
    """(first tick, first tick of the next stride) of every complete stride."""
    phase = columns.gait_phase
    wraps = np.flatnonzero(phase[1:] < phase[:-1]) + 1
    return [(int(a), int(b)) for a, b in itertools.pairwise(wraps)]


def _rms(values: FloatArray) -> float | None:
    finite = values[np.isfinite(values)]
    return float(np.sqrt(np.mean(np.square(finite)))) if len(finite) else None


def _extreme(values: FloatArray, largest: bool) -> float | None:
    finite = values[np.isfinite(values)]
    if not len(finite):
        return None
    return float(np.max(finite) if largest else np.min(finite))


def _nonfinite_ticks(c: RobotColumns) -> int:
    bad = np.zeros(len(c), dtype=bool)
    for name in _FIELDS:
        if name != "stance":
            bad |= ~np.isfinite(getattr(c, name))
    return int(np.count_nonzero(bad))


def robot_metrics(columns: RobotColumns, settled_strides: int = SETTLED_STRIDES) -> RobotMetrics:
    """The metrics of the module docstring."""
    c = columns
    e1_mm, e2_deg = c.hip_vertical_error_mm, c.thigh_angle_error_deg
    knee_deg = np.degrees(c.knee_angle_rad)
    rows = []
    for index, (start, end) in enumerate(stride_bounds(c)):
        s = slice(start, end)
        bias_m = float(c.vertical_bias_m[start])
        rows.append(
            RobotStrideRow(
                index=index,
                start_t_s=float(c.t_s[start]),
                duration_s=float(c.t_s[end] - c.t_s[start]),
                ground_force_peak_N=_extreme(c.ground_force_N[s], largest=True),
                hip_vertical_rmse_mm=_rms(e1_mm[s]),
                thigh_angle_rmse_deg=_rms(e2_deg[s]),
                stance_ticks=int(np.count_nonzero(c.stance[s])),
                vertical_bias_mm=_M_TO_MM * bias_m if math.isfinite(bias_m) else None,
            )
        )
    peaks = [r.ground_force_peak_N for r in rows[-max(settled_strides, 1) :]]
    settled = [p for p in peaks if p is not None]
    stance = c.stance
    summary = RobotSummary(
        ticks=len(c),
        stance_ticks=int(np.count_nonzero(stance)),
        strides=len(rows),
        hip_vertical_rmse_mm=_rms(e1_mm),
        hip_vertical_rmse_mm_stance=_rms(e1_mm[stance]),
        thigh_angle_rmse_deg=_rms(e2_deg),
        thigh_angle_rmse_deg_stance=_rms(e2_deg[stance]),
        knee_angle_min_deg=_extreme(knee_deg, largest=False),
        knee_angle_max_deg=_extreme(knee_deg, largest=True),
        ground_force_peak_N=float(np.mean(settled)) if settled else None,
        ground_force_max_N=_extreme(c.ground_force_N, largest=True),
        vertical_voltage_max_V=_extreme(np.abs(c.vertical_voltage_V), largest=True),
        rotary_voltage_max_V=_extreme(np.abs(c.rotary_voltage_V), largest=True),
        nonfinite_ticks=_nonfinite_ticks(c),
    )
    return RobotMetrics(summary=summary, per_stride=tuple(rows))
