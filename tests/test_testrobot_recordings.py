"""The test robot's sessions: written, read back, corrupted and reported.

Files are written with the recordings' own SessionWriter from the robot's own samples
(tests/robot_sessions.py); the report's metrics are checked against ones computed here
from the samples, loop by loop. Recorded and replayed over the bus:
tests/test_testrobot_recorder.py.
"""

from __future__ import annotations

import contextlib
import io
import json
import math
from pathlib import Path

import matplotlib.image
import msgspec
import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.writer import Writer

from biartic.cli import main
from contract.messages import (
    TelemetrySample,
)
from contract.rig_types import UnknownRigTypeError
from contract.schemas import json_schema
from contract.testrobot import RIG_TYPE, RobotSample
from identification.errors import IdentificationError
from identification.identify import identify_session
from recordings.format import SESSION_METADATA
from recordings.robot_plots import STRIDE_PNG, TIME_SERIES_PNG, envelope
from recordings.session_reader import SessionFileError, read_session
from recordings.session_writer import SessionWriter
from tests.robot_sessions import (
    PERIOD_S,
    PNG_SHAPE,
    START,
    TICKS,
    close_to,
    expected_metrics,
    robot_samples,
    robot_status,
    robot_writer,
    run_report,
    write_robot_session,
)
from tests.session_files import write_session


@pytest.fixture(scope="module")
def walked() -> list[RobotSample]:
    return robot_samples()


# writing and reading --------------------------------------------------------------------


def test_a_robot_session_reads_back_as_robot_samples(
    walked: list[RobotSample], tmp_path: Path
) -> None:
    path = write_robot_session(tmp_path / "hip.mcap", walked)
    session = read_session(path)
    assert session.complete
    assert session.problem == ""
    assert session.rig == "hip"
    assert session.rig_type == RIG_TYPE
    assert all(type(s) is RobotSample for s in session.samples)
    assert session.samples == walked  # every field of every tick, exactly
    assert session.samples_of(RobotSample) == walked
    assert session.statuses == [robot_status(s.seq) for s in walked[::500]]
    assert session.events == [START]
    assert session.metadata[SESSION_METADATA]["rig_type"] == RIG_TYPE
    with pytest.raises(ValueError, match=r"rig type 'testrobot'.*not TelemetrySample"):
        session.samples_of(TelemetrySample)


def test_the_bypass_rigs_identification_refuses_a_robot_session(
    walked: list[RobotSample], tmp_path: Path
) -> None:
    session = read_session(write_robot_session(tmp_path / "hip.mcap", walked))
    with pytest.raises(IdentificationError, match=r"rig type 'testrobot'.*--rig-type testrobot"):
        identify_session(session)


def test_the_telemetry_channel_carries_the_robot_samples_schema(
    walked: list[RobotSample], tmp_path: Path
) -> None:
    path = write_robot_session(tmp_path / "hip.mcap", walked[:100])
    with path.open("rb") as stream:
        summary = make_reader(stream).get_summary()
    assert summary is not None
    by_topic = {c.topic: summary.schemas[c.schema_id] for c in summary.channels.values()}
    schema = by_topic["biartic/hip/telemetry"]
    assert schema.name == "biartic.RobotSample"
    assert json.loads(schema.data) == json_schema(RobotSample, nullable_numbers=True)
    assert by_topic["biartic/hip/status"].name == "biartic.Status"


def test_a_bypass_session_names_no_rig_type_and_reads_as_the_bypass_rigs(tmp_path: Path) -> None:
    session = read_session(write_session(tmp_path / "walk.mcap", ticks=50))
    assert session.rig_type == "bypass"
    assert "rig_type" not in session.metadata[SESSION_METADATA]
    assert type(session.samples[0]).__name__ == "TelemetrySample"


def test_a_non_finite_reading_round_trips_as_nan(walked: list[RobotSample], tmp_path: Path) -> None:
    broken = [*walked[:10], msgspec.structs.replace(walked[10], ground_force_N=math.nan)]
    session = read_session(write_robot_session(tmp_path / "hip.mcap", broken))
    assert math.isnan(session.samples[10].ground_force_N)
    assert session.samples[:10] == walked[:10]


def test_a_writer_refuses_another_rig_types_samples_and_unknown_rig_types(
    walked: list[RobotSample], tmp_path: Path
) -> None:
    bypass = read_session(write_session(tmp_path / "walk.mcap", ticks=5)).samples
    writer = robot_writer(tmp_path / "hip.mcap")
    with pytest.raises(TypeError, match="a TelemetrySample in a session of rig type 'testrobot'"):
        writer.add_samples(bypass)
    writer.close("test")
    with pytest.raises(UnknownRigTypeError, match="rig type 'hexapod' is not one of"):
        SessionWriter(
            tmp_path / "six.mcap", "six", software_version="", server_version="", mode="manual",
            start_params={}, user_mass_kg=math.nan, rig_type="hexapod",
        )  # fmt: skip


# corrupt files ---------------------------------------------------------------------------


def test_a_robot_file_cut_short_reads_up_to_its_last_whole_chunk(
    walked: list[RobotSample], tmp_path: Path
) -> None:
    path = write_robot_session(tmp_path / "hip.mcap", walked, sync_every=500)
    data = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    session = read_session(cut)
    assert not session.complete
    assert session.problem
    assert session.rig_type == RIG_TYPE
    assert 0 < len(session.samples) < len(walked)
    assert session.samples == walked[: len(session.samples)]


def test_a_cut_robot_file_recovers_as_a_robot_session(
    walked: list[RobotSample], tmp_path: Path
) -> None:
    path = write_robot_session(tmp_path / "hip.mcap", walked, sync_every=500)
    data = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    kept = read_session(cut).samples
    fixed = tmp_path / "fixed.mcap"
    stdout = io.StringIO()
    with contextlib.redirect_stdout(stdout), contextlib.redirect_stderr(io.StringIO()):
        assert main(["recover", str(cut), "--out", str(fixed)]) == 0
    recovered = read_session(fixed)
    assert recovered.complete
    assert recovered.rig_type == RIG_TYPE
    assert recovered.samples == kept


def _hand_written(
    path: Path, schema: str, rows: list[bytes], metadata: dict[str, str] | None = None
) -> Path:
    """A biartic MCAP whose telemetry channel has the schema `schema` and these rows."""
    with path.open("wb") as stream:
        writer = Writer(stream)
        writer.start(profile="biartic", library="test")
        schema_id = writer.register_schema(schema, "jsonschema", b"{}")
        channel = writer.register_channel("biartic/hip/telemetry", "json", schema_id)
        if metadata is not None:
            writer.add_metadata(SESSION_METADATA, metadata)
        for seq, row in enumerate(rows):
            writer.add_message(channel, log_time=seq, data=row, publish_time=seq, sequence=seq)
        writer.finish()  # type: ignore[no-untyped-call]
    return path


def _row(sample: RobotSample) -> bytes:
    return msgspec.json.encode(sample)


def test_a_bad_telemetry_row_is_an_error_naming_its_seq_and_field(
    walked: list[RobotSample], tmp_path: Path
) -> None:
    bad = json.loads(_row(walked[2]))
    bad["carriage_m"] = "low"
    rows = [_row(walked[0]), _row(walked[1]), json.dumps(bad).encode()]
    path = _hand_written(tmp_path / "bad.mcap", "biartic.RobotSample", rows)
    with pytest.raises(SessionFileError) as error:
        read_session(path)
    assert str(error.value).startswith(f"{path}: a telemetry message (seq 2) does not decode")
    assert "carriage_m" in str(error.value)


def test_an_unknown_sample_schema_is_an_error_naming_it(
    walked: list[RobotSample], tmp_path: Path
) -> None:
    path = _hand_written(tmp_path / "six.mcap", "biartic.HexapodSample", [_row(walked[0])])
    with pytest.raises(SessionFileError) as error:
        read_session(path)
    assert str(error.value) == (
        f"{path}: the telemetry schema 'biartic.HexapodSample' is no known sample type "
        "(known: 'biartic.TelemetrySample', 'biartic.RobotSample')"
    )
    assert main(["report", str(path)]) == 2


def test_metadata_that_disagrees_with_the_telemetry_is_an_error(
    walked: list[RobotSample], tmp_path: Path
) -> None:
    rows = [_row(walked[0])]
    path = _hand_written(tmp_path / "a.mcap", "biartic.RobotSample", rows, {"rig": "hip"})
    with pytest.raises(SessionFileError, match="says rig type 'bypass', but the telemetry is"):
        read_session(path)  # no rig_type in the metadata: the bypass rig's
    named = {"rig": "hip", "rig_type": "hexapod"}
    path = _hand_written(tmp_path / "b.mcap", "biartic.RobotSample", rows, named)
    with pytest.raises(SessionFileError, match=r"biartic\.session: rig type 'hexapod' is not one"):
        read_session(path)


# the report ------------------------------------------------------------------------------


def test_the_report_of_a_robot_session_has_the_robots_metrics(
    walked: list[RobotSample], tmp_path: Path
) -> None:
    path = write_robot_session(tmp_path / "hip.mcap", walked)
    code, out, err = run_report(path, tmp_path / "report")
    assert code == 0, err
    assert err == ""
    document = json.loads((tmp_path / "report" / "metrics.json").read_text())
    expected = expected_metrics(walked)
    peaks, starts = expected.pop("peaks"), expected.pop("starts")
    summary = document["summary"]
    assert summary == close_to(expected)
    assert summary["strides"] == 4
    assert summary["stance_ticks"] > 500  # the foot was on the belt in every stride
    assert summary["ground_force_peak_N"] > 100.0
    rows = document["per_stride"]
    assert [r["ground_force_peak_N"] for r in rows] == pytest.approx(peaks)
    assert [r["start_t_s"] for r in rows] == pytest.approx(starts)
    assert all(r["stance_ticks"] > 0 for r in rows)
    assert document["file"]["rig_type"] == RIG_TYPE
    assert document["file"]["samples"] == TICKS
    assert document["notes"] == []
    assert "(rig type testrobot)" in out.splitlines()[0]
    assert f"{summary['hip_vertical_rmse_mm']:.2f} mm" in out
    csv_lines = (tmp_path / "report" / "strides.csv").read_text().splitlines()
    assert csv_lines[0].startswith("index,start_t_s,duration_s,ground_force_peak_N")
    assert len(csv_lines) == 1 + 4
    for name in (STRIDE_PNG, TIME_SERIES_PNG):
        assert matplotlib.image.imread(tmp_path / "report" / name).shape == PNG_SHAPE


def test_a_robot_session_without_a_stride_reports_with_a_warning(
    walked: list[RobotSample], tmp_path: Path
) -> None:
    path = write_robot_session(tmp_path / "short.mcap", walked[:800])
    code, _, err = run_report(path, tmp_path / "report")
    assert code == 0
    assert err == f"biartic report: warning: {path}: no complete stride to evaluate\n"
    document = json.loads((tmp_path / "report" / "metrics.json").read_text())
    assert document["summary"]["strides"] == 0
    assert document["summary"]["ground_force_peak_N"] is None
    assert document["per_stride"] == []
    assert any("no complete stride" in note for note in document["notes"])
    assert (tmp_path / "report" / TIME_SERIES_PNG).exists()
    assert not (tmp_path / "report" / STRIDE_PNG).exists()


def test_a_long_time_series_is_drawn_as_its_envelope_keeping_every_spike() -> None:
    rng = np.random.default_rng(7)
    t_s = np.arange(100_000, dtype=np.float64) * np.float64(PERIOD_S)
    values = rng.normal(size=len(t_s))
    values[54_321] = 40.0  # one tick's spike
    drawn_t_s, drawn = envelope(t_s, values, buckets=500)
    assert len(drawn) == len(drawn_t_s) == 1000
    assert drawn.max() == 40.0
    assert drawn.min() == values.min()
    assert np.all(np.diff(drawn_t_s) >= 0.0)
    short_t_s, short = envelope(t_s[:1000], values[:1000], buckets=500)
    assert np.array_equal(short, values[:1000])
    assert np.array_equal(short_t_s, t_s[:1000])
