"""A session file's stride report: its telemetry's metrics, written as tables and plots.

`analyse` runs `stride_metrics` (contract/metrics.py, the one implementation that
`biartic simulate` uses too) on the telemetry of a `Session` read by
`recordings.session_reader.read_session`. Swing is gait_phase >= the `toe_off_phase` of
the file's `biartic.session` metadata, as in `biartic simulate`; a file has no ground
truth, so the report has none of the truth's metrics. `write_report` puts
`metrics.json`, `strides.csv`, `kappa_blocks.csv` and the stride profiles of
`recordings.stride_plots` into one folder. The text report and the messages are the
caller's (`biartic report`). This is the bypass rig's report; the test robot's is
recordings/robot_report.py.
Dataflow position: after read_session, the last step of a recording's analysis.
"""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import msgspec
import numpy as np

from contract.messages import TelemetrySample
from contract.metrics import (
    StrideMetrics,
    StrideRow,
    TelemetryColumns,
    TrackingSummary,
    columns_from_samples,
    stride_metrics,
)
from recordings.format import RESULT_METADATA, SESSION_METADATA
from recordings.session_reader import Session
from recordings.stride_plots import write_stride_plots

DEFAULT_TOE_OFF_PHASE = 0.62
"""Swing starts here when the file does not say (a typical normative toe-off at 1 m/s)."""
WARMUP_STRIDES = 2
METRICS_FILE = "metrics.json"
STRIDES_FILE = "strides.csv"
KAPPA_BLOCKS_FILE = "kappa_blocks.csv"


class FileInfo(msgspec.Struct, frozen=True, kw_only=True):
    """What the report says about the file itself, from its metadata and its telemetry."""

    path: str
    rig: str
    mode: str
    started_utc: str
    software_version: str
    server_version: str
    user_mass_kg: float | None
    start_params: dict[str, float]
    samples: int
    """Telemetry samples read."""
    first_t_s: float | None
    last_t_s: float | None
    seq_gaps: int
    """Gaps in seq among the samples read."""
    result_samples: int | None
    """Samples the writer wrote, from `biartic.result`; None without it (a file cut short)."""
    gaps: int | None
    """Gaps in seq the writer counted, from `biartic.result`; None without it."""
    missing_ticks: int | None
    ended: str
    complete: bool
    """The file ends with its footer."""
    problem: str
    """Why it is not complete, if it is not."""
    toe_off_phase: float
    toe_off_phase_from_file: bool
    """False when the file has no toe_off_phase and DEFAULT_TOE_OFF_PHASE was used."""
    warmup_strides: int
    touchdowns: int
    """Touchdowns detected in the telemetry (strides are between consecutive ones)."""


@dataclass(frozen=True, slots=True)
class SessionReport:
    """A file analysed: what it is, its metrics, and what a reader should be told."""

    session: Session
    columns: TelemetryColumns
    metrics: StrideMetrics
    info: FileInfo
    notes: tuple[str, ...]


def analyse(session: Session, warmup_strides: int = WARMUP_STRIDES) -> SessionReport:
    """The metrics over the whole file, per stride and per block of constant kappa."""
    start = session.metadata.get(SESSION_METADATA, {})
    result = session.metadata.get(RESULT_METADATA, {})
    notes: list[str] = []
    toe_off_phase, from_file = _toe_off_phase(start.get("toe_off_phase", ""), notes)
    columns = columns_from_samples(session.samples_of(TelemetrySample))
    metrics = stride_metrics(
        columns, None, toe_off_phase=toe_off_phase, warmup_strides=warmup_strides
    )
    seq = np.array([s.seq for s in session.samples], dtype=np.int64)
    info = FileInfo(
        path=str(session.path),
        rig=start.get("rig", session.rig),
        mode=start.get("mode", ""),
        started_utc=start.get("started_utc", ""),
        software_version=start.get("software_version", ""),
        server_version=start.get("server_version", ""),
        user_mass_kg=parse_float(start.get("user_mass_kg", "")),
        start_params=parse_start_params(start.get("start_params", "")),
        samples=len(session.samples),
        first_t_s=float(columns.t_s[0]) if len(columns) else None,
        last_t_s=float(columns.t_s[-1]) if len(columns) else None,
        seq_gaps=int(np.count_nonzero(np.diff(seq) != 1)),
        result_samples=parse_int(result.get("samples", "")),
        gaps=parse_int(result.get("gaps", "")),
        missing_ticks=parse_int(result.get("missing_ticks", "")),
        ended=result.get("ended", ""),
        complete=session.complete,
        problem=session.problem,
        toe_off_phase=toe_off_phase,
        toe_off_phase_from_file=from_file,
        warmup_strides=warmup_strides,
        touchdowns=int(np.count_nonzero(columns.touchdown)),
    )
    if not session.complete:
        notes.append(f"the file is cut short ({session.problem}): analysed what it holds")
    if info.seq_gaps:
        notes.append(
            f"the telemetry has {info.seq_gaps} gaps in seq: a stride across a gap "
            "lacks those ticks"
        )
    if metrics.summary.strides == 0:
        notes.append(
            f"too few strides: {info.touchdowns} touchdowns detected, but one evaluated stride "
            f"needs {warmup_strides + 2} ({warmup_strides} warm-up strides, then one stride "
            "between two touchdowns); no stride metrics, no plots"
        )
    return SessionReport(session, columns, metrics, info, tuple(notes))


def _toe_off_phase(text: str, notes: list[str]) -> tuple[float, bool]:
    value = parse_float(text)
    if value is not None and 0.0 < value < 1.0:
        return value, True
    why = "has no toe_off_phase" if not text else f"has toe_off_phase {text!r}, not in (0, 1)"
    notes.append(
        f"the file {why}: swing is taken as gait_phase >= {DEFAULT_TOE_OFF_PHASE:g} "
        "(this affects only the swing knee torque)"
    )
    return DEFAULT_TOE_OFF_PHASE, False


def parse_float(text: str) -> float | None:
    """A metadata value as a finite float; None for anything else."""
    try:
        value = float(text)
    except ValueError:
        return None
    return value if math.isfinite(value) else None


def parse_int(text: str) -> int | None:
    """A metadata value as a decimal integer; None for anything else."""
    try:
        return int(text, 10)
    except ValueError:
        return None


def parse_start_params(text: str) -> dict[str, float]:
    """The start parameters' JSON of `biartic.session`; {} if it is not an object."""
    try:
        value = json.loads(text) if text else {}
    except ValueError:
        return {}
    if not isinstance(value, dict):
        return {}
    return {str(k): float(v) for k, v in value.items() if isinstance(v, int | float)}


def default_out_dir(path: Path) -> Path:
    """`<file stem>_report/` next to the file."""
    return path.with_name(f"{path.stem}_report")


def write_report(report: SessionReport, out_dir: Path) -> list[Path]:
    """Every output file in `out_dir` (created if need be); returns their paths.

    Files of an earlier report in the folder are replaced. Raises OSError.
    """
    out_dir.mkdir(parents=True, exist_ok=True)
    metrics = report.metrics
    document = {"file": report.info, "notes": report.notes, **metrics.telemetry_dict()}
    written = [out_dir / METRICS_FILE, out_dir / STRIDES_FILE, out_dir / KAPPA_BLOCKS_FILE]
    written[0].write_bytes(msgspec.json.format(msgspec.json.encode(document), indent=2) + b"\n")
    write_csv(
        written[1],
        list(StrideRow.__struct_fields__),
        (msgspec.structs.astuple(row) for row in metrics.per_stride),
    )
    write_csv(
        written[2],
        ["kappa", "start_t_s", "end_t_s", *TrackingSummary.__struct_fields__],
        (
            (b.kappa, b.start_t_s, b.end_t_s, *msgspec.structs.astuple(b.summary))
            for b in metrics.kappa_blocks
        ),
    )
    if metrics.per_stride:
        written += write_stride_plots(
            report.session.samples, report.columns, metrics, out_dir, _plot_label(report)
        )
    return written


def write_csv(path: Path, header: list[str], rows: Iterable[tuple[object, ...]]) -> None:
    """Undefined values (None, NaN) as empty cells; floats at full precision."""
    with path.open("w", newline="", encoding="utf-8") as file:
        writer = csv.writer(file)
        writer.writerow(header)
        for row in rows:
            writer.writerow(["" if _undefined(v) else v for v in row])


def _undefined(value: object) -> bool:
    return value is None or (isinstance(value, float) and not math.isfinite(value))


def _plot_label(report: SessionReport) -> str:
    info = report.info
    started = f", started {info.started_utc}" if info.started_utc else ""
    return f"{report.session.path.name} (rig {info.rig}{started})"
