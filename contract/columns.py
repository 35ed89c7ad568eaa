"""A run's telemetry as columns: one numpy array per TelemetrySample field, one row per tick.

Built once after a run (live samples or a decoded recording) so that metrics are array
operations rather than per-sample loops; the simulator's ground truth comes in the same
shape. Dataflow position: after the loop, between the sample stream and `contract.metrics`.
"""

from __future__ import annotations

import operator
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from contract.messages import TelemetrySample

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
IntArray = NDArray[np.int64]

_FIELDS = (
    "t_s",
    "gait_phase",
    "touchdown",
    "stride_time_s",
    "kappa",
    "ankle_torque_ref_Nm",
    "ankle_torque_Nm",
    "prosthesis_torque_des_Nm",
    "prosthesis_torque_Nm",
    "bowden_force_des_N",
    "bowden_force_N",
    "knee_torque_Nm",
)


@dataclass(frozen=True, slots=True)
class TelemetryColumns:
    """The TelemetrySample fields the metrics need, one array per field, one row per tick."""

    t_s: FloatArray
    gait_phase: FloatArray
    touchdown: BoolArray
    stride_time_s: FloatArray
    kappa: FloatArray
    ankle_torque_ref_Nm: FloatArray
    ankle_torque_Nm: FloatArray
    prosthesis_torque_des_Nm: FloatArray
    prosthesis_torque_Nm: FloatArray
    bowden_force_des_N: FloatArray
    bowden_force_N: FloatArray
    knee_torque_Nm: FloatArray

    def __post_init__(self) -> None:
        lengths = {name: len(getattr(self, name)) for name in _FIELDS}
        if len(set(lengths.values())) > 1:
            raise ValueError(f"telemetry columns differ in length: {lengths}")

    def __len__(self) -> int:
        return len(self.t_s)


@dataclass(frozen=True, slots=True)
class TruthColumns:
    """The simulator's ground truth on the same ticks as the telemetry."""

    phase: FloatArray
    """True gait phase, 0 at heel strike."""
    stance: BoolArray
    heel_strike_ticks: IntArray
    """Indices of the ticks at which a new true stride had begun."""


def columns_from_samples(samples: Sequence[TelemetrySample]) -> TelemetryColumns:
    """Columns of a sample sequence (one pass over the samples, then numpy)."""
    row = operator.attrgetter(*_FIELDS)
    table = np.array([row(s) for s in samples], dtype=np.float64).reshape(-1, len(_FIELDS))

    def column(name: str) -> FloatArray:
        return np.ascontiguousarray(table[:, _FIELDS.index(name)])

    return TelemetryColumns(
        t_s=column("t_s"),
        gait_phase=column("gait_phase"),
        touchdown=column("touchdown") != 0.0,
        stride_time_s=column("stride_time_s"),
        kappa=column("kappa"),
        ankle_torque_ref_Nm=column("ankle_torque_ref_Nm"),
        ankle_torque_Nm=column("ankle_torque_Nm"),
        prosthesis_torque_des_Nm=column("prosthesis_torque_des_Nm"),
        prosthesis_torque_Nm=column("prosthesis_torque_Nm"),
        bowden_force_des_N=column("bowden_force_des_N"),
        bowden_force_N=column("bowden_force_N"),
        knee_torque_Nm=column("knee_torque_Nm"),
    )
