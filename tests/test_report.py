"""`biartic simulate --record` and `biartic report`: a simulated session file and its report.

A 30 s walk at kappa 0.4 is recorded through the command line and reported: the report's
metrics are `stride_metrics` of the file's telemetry, equal to those of the simulation's
own samples and, in every key the two share, to what `biartic simulate --json` printed;
the metrics of the simulator's truth are in the simulation's output alone. Tables and
plots are checked on disk; a file cut in the middle reports with a warning; a foreign,
corrupt or missing file exits 2.
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import matplotlib.image
import msgspec
import numpy as np
import pytest
from mcap.writer import Writer

from biartic.cli import main
from contract.messages import TelemetrySample
from contract.metrics import TrackingSummary, columns_from_samples, stride_metrics
from recordings.format import SESSION_METADATA
from recordings.report import DEFAULT_TOE_OFF_PHASE
from recordings.session_reader import read_session
from recordings.session_writer import SessionWriter
from recordings.stride_plots import FIGURE_DPI, FIGURE_SIZE_IN, WHOLE_FILE_PNG
from server.simulate import SimulationConfig, SimulationResult, run_simulation

DURATION_S = 30.0
KAPPA = 0.4
TABLES = ("per_stride", "phase_bins", "kappa_blocks")
TRUTH_KEYS = (
    "swing_knee_torque_true_stance_max_Nm",
    "swing_knee_torque_true_stance_rms_Nm",
    "true_strides",
    "touchdown_offset_vs_true_ms_mean",
    "touchdown_offset_vs_true_ms_sd",
    "missed_touchdowns_vs_true",
    "extra_touchdowns_vs_true",
)
"""The metrics of the simulator's truth: in `biartic simulate`'s output, never in a report."""
RUN_KEYS = (
    "config", "realtime_factor", "wall_time_s", "reference_source", "designs", "plant_truth",
    "device_params",
)  # fmt: skip
"""What `biartic simulate --json` says about the run rather than the walk's metrics."""
PNG_SHAPE = (round(FIGURE_SIZE_IN[1] * FIGURE_DPI), round(FIGURE_SIZE_IN[0] * FIGURE_DPI), 4)


@dataclass(frozen=True)
class Run:
    code: int
    out: str
    err: str


def _biartic(*args: str | Path) -> Run:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main([str(a) for a in args])
    return Run(code, out.getvalue(), err.getvalue())


@dataclass(frozen=True)
class Recorded:
    path: Path
    printed: Any
    """What `biartic simulate --json` printed."""
    result: SimulationResult
    """The same walk run through the functions, for its samples."""


@pytest.fixture(scope="module")
def recorded(tmp_path_factory: pytest.TempPathFactory) -> Recorded:
    path = tmp_path_factory.mktemp("session") / "walk.mcap"
    run = _biartic(
        "simulate",
        "--duration",
        f"{DURATION_S:g}",
        "--kappa",
        f"{KAPPA:g}",
        "--record",
        path,
        "--json",
    )
    assert run.code == 0, run.err
    assert f"recorded {round(DURATION_S * 1000)} samples to {path}" in run.err
    result = run_simulation(SimulationConfig(duration_s=DURATION_S, kappa=KAPPA))
    return Recorded(path, json.loads(run.out), result)


def _metrics_json(out_dir: Path) -> Any:
    return json.loads((out_dir / "metrics.json").read_text())


def _keys(value: Any) -> set[str]:
    """Every key of every object in a JSON document, at any depth."""
    if isinstance(value, dict):
        return set(value).union(*(_keys(v) for v in value.values()))
    if isinstance(value, list):
        return set().union(*(_keys(v) for v in value))
    return set()


def _csv_rows(path: Path) -> tuple[list[str], list[list[str]]]:
    with path.open(newline="") as file:
        header, *rows = list(csv.reader(file))
    return header, rows


def _check_png(path: Path) -> None:
    image = matplotlib.image.imread(path)
    assert image.shape == PNG_SHAPE
    assert float(np.std(image[..., :3])) > 0.05  # lines and text, not a blank canvas


@pytest.mark.slow
def test_report_metrics_are_stride_metrics_of_the_simulated_samples(
    recorded: Recorded, tmp_path: Path
) -> None:
    run = _biartic("report", recorded.path, "--out", tmp_path)
    assert run.code == 0, run.err
    assert "warning" not in run.err
    document = _metrics_json(tmp_path)
    info = document["file"]
    session = read_session(recorded.path)
    toe_off_phase = float(session.metadata[SESSION_METADATA]["toe_off_phase"])
    assert toe_off_phase == recorded.result.toe_off_phase  # written in full
    assert info["toe_off_phase"] == toe_off_phase
    assert info["toe_off_phase_from_file"] is True
    assert session.samples == recorded.result.samples  # every tick, value for value
    assert info["rig"] == "sim"
    assert info["mode"] == "simulated"
    assert info["complete"] is True
    assert info["samples"] == info["result_samples"] == len(recorded.result.samples)
    assert info["gaps"] == 0
    assert info["ended"] == "simulation finished"

    expected = stride_metrics(
        columns_from_samples(recorded.result.samples), None, toe_off_phase=toe_off_phase
    )
    as_json = json.loads(msgspec.json.encode(expected))
    for key in ("summary", *TABLES):
        assert document[key] == as_json[key], key
    assert "truth" not in document  # a file has no truth
    assert expected.summary.strides >= 10

    assert "summary:" in run.out
    assert "prosthesis torque RMSE (M_P - M_P,des)" in run.out
    for name in ("metrics.json", "strides.csv", "kappa_blocks.csv", WHOLE_FILE_PNG):
        assert str(tmp_path / name) in run.out


@pytest.mark.slow
def test_report_of_a_simulated_walk_equals_the_simulation_in_every_shared_key(
    recorded: Recorded, tmp_path: Path
) -> None:
    """Exactly equal, not approximately: the file holds every sample exactly and its toe-off
    phase in full, the report runs the same code on the same numbers, and both encoders
    (`json.dumps` for simulate, msgspec for metrics.json) write each float as the shortest
    text that reads back as the same float."""
    run = _biartic("report", recorded.path, "--out", tmp_path)
    assert run.code == 0, run.err
    document = _metrics_json(tmp_path)
    summary, printed = document["summary"], recorded.printed
    shared = set(summary) & set(printed)
    # A key renamed or dropped on one side only would leave the shared set.
    assert shared == set(TrackingSummary.__struct_fields__)
    assert len(shared) >= 10
    assert {"swing_knee_torque_max_Nm", "swing_knee_torque_rms_Nm"} <= shared
    for key in sorted(shared):
        assert summary[key] == printed[key], key
    assert summary["swing_knee_torque_max_Nm"] is not None
    assert summary["strides"] >= 15
    for key in TABLES:
        assert document[key] == printed[key], key

    # Everything else simulate prints about the walk is the truth's, and the report has none.
    only_simulated = set(printed) - shared - set(TABLES) - set(RUN_KEYS)
    assert only_simulated == set(TRUTH_KEYS)
    assert all(printed[key] is not None for key in TRUTH_KEYS)
    assert not _keys(document) & set(TRUTH_KEYS)
    assert "true swing" not in run.out


@pytest.mark.slow
def test_report_writes_the_tables_and_a_plot_next_to_the_file(recorded: Recorded) -> None:
    run = _biartic("report", recorded.path)
    assert run.code == 0, run.err
    out_dir = recorded.path.parent / "walk_report"
    strides = _metrics_json(out_dir)["summary"]["strides"]
    header, rows = _csv_rows(out_dir / "strides.csv")
    assert header[:3] == ["index", "start_t_s", "duration_s"]
    assert "prosthesis_torque_rmse_Nm" in header
    assert len(rows) == strides
    assert all(len(row) == len(header) for row in rows)
    durations = [float(row[2]) for row in rows]
    assert np.mean(durations) == pytest.approx(recorded.printed["stride_time_s"], rel=1e-9)
    header, rows = _csv_rows(out_dir / "kappa_blocks.csv")
    assert header[:3] == ["kappa", "start_t_s", "end_t_s"]
    assert len(rows) == 1
    assert float(rows[0][0]) == KAPPA
    assert int(rows[0][header.index("strides")]) == strides
    _check_png(out_dir / WHOLE_FILE_PNG)
    assert sorted(p.name for p in out_dir.glob("*.png")) == [WHOLE_FILE_PNG]


@pytest.mark.slow
def test_a_file_cut_in_the_middle_reports_with_a_warning(
    recorded: Recorded, tmp_path: Path
) -> None:
    data = recorded.path.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    run = _biartic("report", cut, "--out", tmp_path / "out")
    assert run.code == 0, run.err
    warnings = [line for line in run.err.splitlines() if "warning" in line]
    assert len(warnings) == 1
    assert warnings[0].startswith(f"biartic report: warning: {cut}: ")
    info = _metrics_json(tmp_path / "out")["file"]
    assert info["complete"] is False
    assert info["problem"]
    assert info["result_samples"] is None
    assert 0 < info["samples"] < len(recorded.result.samples)
    assert "cut short" in run.out
    assert (tmp_path / "out" / "strides.csv").is_file()


@pytest.mark.slow
def test_each_block_of_constant_kappa_gets_a_plot(recorded: Recorded, tmp_path: Path) -> None:
    # The same walk with kappa 0.5 from 10 s on, in a file that does not give the toe-off.
    samples = [
        msgspec.structs.replace(s, kappa=0.5) if s.t_s >= 10.0 else s
        for s in recorded.result.samples
    ]
    path = tmp_path / "two_kappas.mcap"
    writer = SessionWriter(
        path,
        "sim",
        software_version="test",
        server_version="test",
        mode="simulated",
        start_params={"kappa": KAPPA},
        user_mass_kg=85.0,
    )
    writer.add_samples(samples)
    writer.close(ended="test")
    run = _biartic("report", path, "--out", tmp_path / "out")
    assert run.code == 0, run.err
    document = _metrics_json(tmp_path / "out")
    assert [b["kappa"] for b in document["kappa_blocks"]] == [KAPPA, 0.5]
    assert document["file"]["toe_off_phase"] == DEFAULT_TOE_OFF_PHASE
    assert document["file"]["toe_off_phase_from_file"] is False
    assert f"gait_phase >= {DEFAULT_TOE_OFF_PHASE:g}" in run.out
    _, rows = _csv_rows(tmp_path / "out" / "kappa_blocks.csv")
    assert [float(row[0]) for row in rows] == [KAPPA, 0.5]
    pngs = sorted((tmp_path / "out").glob("*.png"))
    assert [p.name for p in pngs] == [
        "stride_profiles.png",
        "stride_profiles_block1_kappa0.40.png",
        "stride_profiles_block2_kappa0.50.png",
    ]
    for png in pngs:
        _check_png(png)
        assert str(png) in run.out


def _sample(seq: int) -> TelemetrySample:
    fields: dict[str, object] = dict.fromkeys(TelemetrySample.__struct_fields__, 0.0)
    fields.update(seq=seq, t_s=seq * 1e-3, touchdown=False, tick_monotonic_ns=0, kappa=0.3)
    return msgspec.convert(fields, TelemetrySample)


def test_too_few_strides_is_said_and_the_tables_are_still_written(tmp_path: Path) -> None:
    path = tmp_path / "short.mcap"
    writer = SessionWriter(
        path,
        "demo",
        software_version="test",
        server_version="test",
        mode="manual",
        start_params={},
        user_mass_kg=85.0,
        toe_off_phase=0.65,
    )
    writer.add_samples([_sample(seq) for seq in range(500)])
    writer.close(ended="stopped")
    run = _biartic("report", path, "--out", tmp_path / "out")
    assert run.code == 0, run.err
    assert "too few strides" in run.err
    assert "too few strides: 0 touchdowns detected" in run.out
    document = _metrics_json(tmp_path / "out")
    assert document["summary"]["strides"] == 0
    assert document["file"]["samples"] == 500
    header, rows = _csv_rows(tmp_path / "out" / "strides.csv")
    assert "ankle_torque_rmse_Nm" in header
    assert rows == []
    assert not list((tmp_path / "out").glob("*.png"))


def _error_line(run: Run) -> str:
    assert run.code == 2
    assert run.out == ""
    lines = run.err.splitlines()
    assert len(lines) == 1, run.err
    return lines[0]


def test_random_bytes_exit_2_naming_the_file_and_the_problem(tmp_path: Path) -> None:
    path = tmp_path / "noise.mcap"
    path.write_bytes(np.random.default_rng(7).bytes(50_000))
    line = _error_line(_biartic("report", path))
    assert line.startswith(f"biartic report: error: {path}: ")
    assert "not an MCAP file" in line
    assert not (tmp_path / "noise_report").exists()


def test_a_foreign_mcap_file_exits_2(tmp_path: Path) -> None:
    path = tmp_path / "ros.mcap"
    with path.open("wb") as file:
        writer = Writer(file)
        writer.start(profile="ros2", library="test")
        writer.finish()  # type: ignore[no-untyped-call]
    line = _error_line(_biartic("report", path))
    assert line == f"biartic report: error: {path}: not a biartic session (MCAP profile 'ros2')"


@pytest.mark.parametrize("name", ["missing.mcap", "empty.mcap"])
def test_a_missing_or_empty_file_exits_2(tmp_path: Path, name: str) -> None:
    path = tmp_path / name
    if name == "empty.mcap":
        path.touch()
    line = _error_line(_biartic("report", path))
    assert line.startswith(f"biartic report: error: {path}: ")
    problem = "the file is empty" if name == "empty.mcap" else "No such file or directory"
    assert line.endswith(problem)


def test_simulate_record_refuses_an_existing_file_before_walking(tmp_path: Path) -> None:
    path = tmp_path / "taken.mcap"
    path.write_bytes(b"an earlier session")
    run = _biartic("simulate", "--duration", "1", "--record", path)
    line = _error_line(run)
    assert "argument --record:" in line
    assert str(path) in line
    assert "simulating" not in run.err  # refused before the run
    assert path.read_bytes() == b"an earlier session"
