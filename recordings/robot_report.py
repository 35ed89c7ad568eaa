"""A test robot's session file as a report: its telemetry's metrics, tables and plots.

`analyse_robot` runs `robot_metrics` (contract/testrobot_metrics.py, the definitions the
offline run can share) on the RobotSample telemetry of a `Session` read by
`recordings.session_reader.read_session`; `write_robot_report` puts `metrics.json`,
`strides.csv` and the figures of `recordings.robot_plots` into one folder. The bypass
rig's report is recordings/report.py; `biartic report` picks by the file's rig type.
Dataflow position: after read_session, the last step of a robot recording's analysis.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import msgspec
import numpy as np

from contract.testrobot import RobotSample
from contract.testrobot_metrics import (
    SETTLED_STRIDES,
    RobotColumns,
    RobotMetrics,
    RobotStrideRow,
    robot_columns,
    robot_metrics,
)
from recordings.format import RESULT_METADATA, SESSION_METADATA
from recordings.report import METRICS_FILE, STRIDES_FILE, parse_int, parse_start_params, write_csv
from recordings.robot_plots import write_robot_plots
from recordings.session_reader import Session


class RobotFileInfo(msgspec.Struct, frozen=True, kw_only=True):
    """What the report says about the file itself, from its metadata and its telemetry."""

    path: str
    rig: str
    rig_type: str
    mode: str
    started_utc: str
    software_version: str
    server_version: str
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
    missing_ticks: int | None
    ended: str
    complete: bool
    problem: str
    settled_strides: int
    """The last strides whose force peaks make `ground_force_peak_N`."""


@dataclass(frozen=True, slots=True)
class RobotSessionReport:
    """A robot's file analysed: what it is, its metrics, and what a reader should be told."""

    session: Session
    columns: RobotColumns
    metrics: RobotMetrics
    info: RobotFileInfo
    notes: tuple[str, ...]


def analyse_robot(session: Session, settled_strides: int = SETTLED_STRIDES) -> RobotSessionReport:
    """The robot's metrics over the whole file and per stride; ValueError for another rig's."""
    samples = session.samples_of(RobotSample)
    start = session.metadata.get(SESSION_METADATA, {})
    result = session.metadata.get(RESULT_METADATA, {})
    columns = robot_columns(samples)
    metrics = robot_metrics(columns, settled_strides)
    seq = np.array([s.seq for s in samples], dtype=np.int64)
    info = RobotFileInfo(
        path=str(session.path),
        rig=start.get("rig", session.rig),
        rig_type=session.rig_type,
        mode=start.get("mode", ""),
        started_utc=start.get("started_utc", ""),
        software_version=start.get("software_version", ""),
        server_version=start.get("server_version", ""),
        start_params=parse_start_params(start.get("start_params", "")),
        samples=len(samples),
        first_t_s=float(columns.t_s[0]) if len(columns) else None,
        last_t_s=float(columns.t_s[-1]) if len(columns) else None,
        seq_gaps=int(np.count_nonzero(np.diff(seq) != 1)),
        result_samples=parse_int(result.get("samples", "")),
        gaps=parse_int(result.get("gaps", "")),
        missing_ticks=parse_int(result.get("missing_ticks", "")),
        ended=result.get("ended", ""),
        complete=session.complete,
        problem=session.problem,
        settled_strides=settled_strides,
    )
    notes: list[str] = []
    if not session.complete:
        notes.append(f"the file is cut short ({session.problem}): analysed what it holds")
    if info.seq_gaps:
        notes.append(
            f"the telemetry has {info.seq_gaps} gaps in seq: a stride across a gap "
            "lacks those ticks"
        )
    summary = metrics.summary
    if summary.strides == 0:
        notes.append(
            "no complete stride (the reference's gait phase wraps fewer than twice): "
            "no per-stride rows, no force peak per stride, no stride profiles"
        )
    if summary.ticks and summary.stance_ticks == 0:
        notes.append("the load cell never read a ground force: no stance metrics")
    if summary.nonfinite_ticks:
        notes.append(
            f"{summary.nonfinite_ticks} ticks have a non-finite reading, left out of the "
            "metrics it enters"
        )
    return RobotSessionReport(session, columns, metrics, info, tuple(notes))


def write_robot_report(report: RobotSessionReport, out_dir: Path) -> list[Path]:
    """Every output file in `out_dir` (created if need be); returns their paths.

    Files of an earlier report in the folder are replaced. Raises OSError.
    """
    out_dir.mkdir(parents=True, exist_ok=True)
    document = {"file": report.info, "notes": report.notes, **report.metrics.to_dict()}
    written = [out_dir / METRICS_FILE, out_dir / STRIDES_FILE]
    written[0].write_bytes(msgspec.json.format(msgspec.json.encode(document), indent=2) + b"\n")
    write_csv(
        written[1],
        list(RobotStrideRow.__struct_fields__),
        (msgspec.structs.astuple(row) for row in report.metrics.per_stride),
    )
    info = report.info
    started = f", started {info.started_utc}" if info.started_utc else ""
    label = f"{report.session.path.name} (rig {info.rig}, test robot{started})"
    return written + write_robot_plots(report.columns, report.metrics, out_dir, label)
