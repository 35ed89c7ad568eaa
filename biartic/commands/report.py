"""`biartic report`: the stride report of a session file, as text, tables and plots.

    biartic report FILE [--out DIR] [--warmup-strides N]

Reads the file with `recordings.session_reader.read_session` (progress on stderr),
analyses it with `recordings.report` (the metrics of `contract.metrics`, as `biartic
simulate` reports them) and writes metrics.json, strides.csv, kappa_blocks.csv and the
stride profiles into DIR (default `<FILE stem>_report/` next to FILE). stdout carries
the text report of `contract.report` and the paths written. A file cut short gets a
warning and is analysed up to the cut; a missing, foreign or corrupt file exits 2 with
one line naming the file and the problem. A test robot's session (its rig type says so)
gets the robot's report instead (`recordings.robot_report`: tracking of both stages,
knee, ground force, voltages; `contract.report.robot_report_lines` on stdout).
Dataflow position: entry point at the end of a recording's life.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from biartic.commands.arguments import Subparsers, whole_number
from biartic.commands.simulate import Progress
from contract.report import report_lines, robot_report_lines
from contract.testrobot import RIG_TYPE as TESTROBOT
from recordings.report import (
    WARMUP_STRIDES,
    SessionReport,
    analyse,
    default_out_dir,
    write_report,
)
from recordings.robot_report import RobotSessionReport, analyse_robot, write_robot_report
from recordings.session_reader import Session, SessionFileError, read_session

PROG = "biartic report"
PROGRESS_MIN_BYTES = 1_000_000
"""Smaller files read in a fraction of a second, without a progress line."""


def register(subparsers: Subparsers) -> None:
    parser = subparsers.add_parser(
        "report",
        help="stride report of a session file: metrics, tables, plots",
        description="Stride metrics, per-stride and per-kappa tables and stride-normalised "
        "plots of a session file (.mcap).",
    )
    parser.add_argument("file", type=Path, metavar="FILE", help="a session file (.mcap)")
    parser.add_argument(
        "--out",
        type=Path,
        metavar="DIR",
        help="folder for the outputs (default: <FILE stem>_report next to FILE)",
    )
    parser.add_argument(
        "--warmup-strides",
        type=whole_number,
        default=WARMUP_STRIDES,
        metavar="N",
        help="strides at the start that are not evaluated (default %(default)s)",
    )
    parser.set_defaults(run=lambda args: run(args, parser))


def run(args: argparse.Namespace, parser: argparse.ArgumentParser) -> int:
    path: Path = args.file
    if args.warmup_strides < 0:
        parser.error(f"argument --warmup-strides: {args.warmup_strides} is negative")
    try:
        size_B = os.path.getsize(path)
    except OSError:
        size_B = -1  # read_session names the problem
    if size_B == 0:
        print(f"{PROG}: error: {path}: the file is empty", file=sys.stderr)
        return 2
    progress = None
    if size_B >= PROGRESS_MIN_BYTES:
        total_MB = round(size_B / 1e6, 1)
        progress = Progress(sys.stderr, total_MB, label="reading", unit="MB", decimals=1)
    try:
        session = read_session(path, progress)
        if progress is not None:
            progress(1.0)  # the footer's last bytes are not reported by the reader
    except SessionFileError as error:
        print(f"{PROG}: error: {error}", file=sys.stderr)
        return 2
    finally:
        if progress is not None:
            progress.close()
    if not session.complete:
        print(
            f"{PROG}: warning: {path}: {session.problem}; "
            f"analysing the {len(session.samples)} samples before the cut",
            file=sys.stderr,
        )
    out_dir: Path = args.out if args.out is not None else default_out_dir(path)
    if session.rig_type == TESTROBOT:
        return _robot_report(session, out_dir)
    report = analyse(session, args.warmup_strides)
    if report.metrics.summary.strides == 0:
        print(
            f"{PROG}: warning: {path}: too few strides to evaluate "
            f"({report.info.touchdowns} touchdowns detected)",
            file=sys.stderr,
        )
    try:
        written = write_report(report, out_dir)
    except OSError as error:
        print(f"{PROG}: error: cannot write the report to {out_dir}: {error}", file=sys.stderr)
        return 1
    print("\n".join([*header_lines(report), "", *report_lines(report.metrics), ""]))
    print("wrote:")
    print("\n".join(f"  {p}" for p in written))
    return 0


def header_lines(report: SessionReport) -> list[str]:
    """What the file is, the toe-off used, and every note of the analysis."""
    i = report.info
    span = ""
    if i.first_t_s is not None and i.last_t_s is not None:
        span = f", t {i.first_t_s:.3f}-{i.last_t_s:.3f} s"
    state = "complete" if i.complete else "cut short"
    params = ", ".join(f"{k} {v:g}" for k, v in sorted(i.start_params.items()))
    gaps = "" if i.gaps is None else f", {i.gaps} gaps ({i.missing_ticks} ticks missing)"
    source = "from the file" if i.toe_off_phase_from_file else "default"
    lines = [
        f"session {i.path}: rig {i.rig}, mode {i.mode or '-'}, started {i.started_utc or '-'}",
        f"  {i.samples} samples{span}, {state}{gaps}" + (f", ended: {i.ended}" if i.ended else ""),
        f"  software {i.software_version or '-'}, server {i.server_version or '-'}",
    ]
    if params:
        lines.append(f"  start parameters: {params}")
    lines.append(
        f"  toe-off phase {i.toe_off_phase:.4g} ({source}), {i.warmup_strides} warm-up strides, "
        f"{i.touchdowns} touchdowns"
    )
    lines += [f"note: {note}" for note in report.notes]
    return lines


def _robot_report(session: Session, out_dir: Path) -> int:
    report = analyse_robot(session)
    if report.metrics.summary.strides == 0:
        print(f"{PROG}: warning: {session.path}: no complete stride to evaluate", file=sys.stderr)
    try:
        written = write_robot_report(report, out_dir)
    except OSError as error:
        print(f"{PROG}: error: cannot write the report to {out_dir}: {error}", file=sys.stderr)
        return 1
    print("\n".join([*robot_header_lines(report), "", *robot_report_lines(report.metrics), ""]))
    print("wrote:")
    print("\n".join(f"  {p}" for p in written))
    return 0


def robot_header_lines(report: RobotSessionReport) -> list[str]:
    """What the robot's file is, and every note of the analysis."""
    i = report.info
    span = ""
    if i.first_t_s is not None and i.last_t_s is not None:
        span = f", t {i.first_t_s:.3f}-{i.last_t_s:.3f} s"
    state = "complete" if i.complete else "cut short"
    params = ", ".join(f"{k} {v:g}" for k, v in sorted(i.start_params.items()))
    gaps = "" if i.gaps is None else f", {i.gaps} gaps ({i.missing_ticks} ticks missing)"
    lines = [
        f"session {i.path}: rig {i.rig} (rig type {i.rig_type}), mode {i.mode or '-'}, "
        f"started {i.started_utc or '-'}",
        f"  {i.samples} samples{span}, {state}{gaps}" + (f", ended: {i.ended}" if i.ended else ""),
        f"  software {i.software_version or '-'}, server {i.server_version or '-'}",
    ]
    if params:
        lines.append(f"  start parameters: {params}")
    lines.append(f"  force peak over the last {i.settled_strides} strides")
    lines += [f"note: {note}" for note in report.notes]
    return lines
