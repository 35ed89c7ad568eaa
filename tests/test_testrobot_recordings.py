"""The test robot's sessions: written, read back, corrupted, recorded, replayed and reported.

The samples come from the robot itself: the plant of drivers/sim/testrobot under the
sliding-mode control of server/testrobot, tick by tick at 1 kHz with the foot on the
belt, so that the files hold stance and swing, force peaks and the voltages the control
commanded. Files are written with the recordings' own SessionWriter; the recorder and
the replay run over real Zenoh sessions on loopback; the report's metrics are checked
against ones computed here from the samples, loop by loop. The robot's classes are
reached through their module, so that pytest does not take TestRobotModel for a test.
"""

from __future__ import annotations

import contextlib
import dataclasses
import io
import itertools
import json
import math
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import matplotlib.image
import msgspec
import numpy as np
import pytest
import zenoh
from mcap.reader import make_reader
from mcap.writer import Writer

from biartic.cli import main
from contract.bus import RigKeys, zenoh_config
from contract.messages import (
    Event,
    LoopTiming,
    ParamInfo,
    RecorderStatus,
    Status,
    TelemetrySample,
)
from contract.rig_types import UnknownRigTypeError, decode_samples
from contract.schemas import json_schema
from contract.states import EventKind, RigState
from contract.testrobot import RIG_TYPE, RobotSample
from drivers import backends
from identification.errors import IdentificationError
from identification.identify import identify_session
from recordings.format import SESSION_METADATA, ParamSet
from recordings.recorder import Recorder, RecorderOptions
from recordings.replay import Replay, ReplayOptions
from recordings.replay_recording import Recording
from recordings.robot_plots import FIGURE_SIZE_IN, STRIDE_PNG, TIME_SERIES_PNG, envelope
from recordings.session_reader import SessionFileError, read_session
from recordings.session_writer import SessionWriter
from recordings.stride_plots import FIGURE_DPI
from server.testrobot.sliding_mode import (
    SlidingModeController,
    SlidingModeGains,
    SlidingModeInputs,
)
from server.testrobot.trajectory import TestRobotTrajectory
from tests.bus_helpers import Collector, free_port, running_server
from tests.session_files import write_session

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "testrobot.toml"
PERIOD_S = 0.001
SPEED_M_S = 1.0
CLEARANCE_M = 0.01
"""The stance foot's reference 10 mm above the belt: the hip's error presses it on."""
TICKS = 7000
"""7 s of the robot: five wraps of its 1.24 s stride, four complete strides between them."""
WAIT_S = 20.0
PNG_SHAPE = (round(FIGURE_SIZE_IN[1] * FIGURE_DPI), round(FIGURE_SIZE_IN[0] * FIGURE_DPI), 4)
TIMING = LoopTiming(
    ticks=1000, lateness_p50_us=20.0, lateness_p99_us=80.0, lateness_max_us=150.0, overruns=0,
    compute_p99_us=60.0,
)  # fmt: skip
PARAMS = {
    "gait_speed_m_s": ParamInfo(value=SPEED_M_S, unit="m/s", min=0.3, max=2.0),
    "vertical_bias_m": ParamInfo(value=0.0, unit="m", min=-0.05, max=0.05),
    "force_peak_N": ParamInfo(value=0.0, unit="N", min=0.0, max=1500.0),
    "treadmill_speed_m_s": ParamInfo(value=SPEED_M_S, unit="m/s", min=0.0, max=2.0),
}


def robot_samples(ticks: int = TICKS, first_seq: int = 0) -> list[RobotSample]:
    """The robot walking on the belt, one RobotSample per tick, in dataflow order."""
    params = dataclasses.replace(
        backends.TestRobotParams(), treadmill_speed_m_per_s=SPEED_M_S, knee_extension_stop=True
    )
    trajectory = TestRobotTrajectory(
        SPEED_M_S,
        params.thigh_length_m,
        params.load_cell_x_m + params.shank_com_m,
        params.standoff_m,
        CLEARANCE_M,
    )
    plant, control = backends.TestRobotModel(params), SlidingModeController(SlidingModeGains())
    ref = trajectory.arrays(np.arange(ticks, dtype=np.float64) * PERIOD_S)
    state = backends.RobotState(
        float(ref.q1_m[0]), float(ref.q2_rad[0]), 0.0,
        float(ref.q1_rate_m_per_s[0]), float(ref.q2_rate_rad_per_s[0]),
    )  # fmt: skip
    samples = []
    for k in range(ticks):
        force_N = plant.contact_force_N(state)
        out = control.step(
            SlidingModeInputs(
                q1_reference_m=float(ref.q1_m[k]),
                q1_reference_rate_m_per_s=float(ref.q1_rate_m_per_s[k]),
                q1_reference_acceleration_m_per_s2=float(ref.q1_acceleration_m_per_s2[k]),
                q2_reference_rad=float(ref.q2_rad[k]),
                q2_reference_rate_rad_per_s=float(ref.q2_rate_rad_per_s[k]),
                q2_reference_acceleration_rad_per_s2=float(ref.q2_acceleration_rad_per_s2[k]),
                q1_m=state.q1_m,
                q1_rate_m_per_s=state.q1_rate_m_per_s,
                q2_rad=state.q2_rad,
                q2_rate_rad_per_s=state.q2_rate_rad_per_s,
            ),
            PERIOD_S,
        )
        seq = first_seq + k
        samples.append(
            RobotSample(
                seq=seq, t_s=seq * PERIOD_S, gait_phase=float(ref.phase[k]),
                stance=force_N > 0.0, carriage_ref_m=float(ref.q1_m[k]), carriage_m=state.q1_m,
                thigh_angle_ref_rad=float(ref.q2_rad[k]), thigh_angle_rad=state.q2_rad,
                knee_angle_rad=state.q3_rad, ground_force_N=force_N,
                vertical_voltage_V=out.vertical_V, rotary_voltage_V=out.rotary_V,
                vertical_bias_m=0.0, treadmill_speed_m_s=SPEED_M_S,
            )
        )  # fmt: skip
        state = plant.step(state, (out.vertical_V, out.rotary_V), PERIOD_S)
    return samples


@pytest.fixture(scope="module")
def walked() -> list[RobotSample]:
    return robot_samples()


def robot_status(seq: int, state: RigState = RigState.RUNNING) -> Status:
    return Status(
        rig="hip", server_version="0.3.0", state=state, faults=[], params=PARAMS, seq=seq,
        uptime_s=seq * PERIOD_S, loop_last_second=TIMING, loop_since_start=TIMING,
        realtime={}, drivers={"kind": "simulated"}, telemetry_dropped=0, consoles=0,
        deadman_timeout_s=None, rig_type=RIG_TYPE,
    )  # fmt: skip


def state_event(seq: int, state: RigState, detail: str) -> Event:
    return Event(
        seq=seq, kind=EventKind.STATE, detail=detail, t_s=seq * PERIOD_S, who="test", state=state
    )


START = state_event(0, RigState.RUNNING, "idle -> running: start by test")


def robot_writer(path: Path) -> SessionWriter:
    return SessionWriter(
        path, "hip", software_version="0.1.0", server_version="0.3.0", mode="manual",
        start_params={name: info.value for name, info in PARAMS.items()},
        user_mass_kg=math.nan, rig_type=RIG_TYPE,
    )  # fmt: skip


def write_robot_session(
    path: Path, samples: list[RobotSample], *, statuses: bool = True, sync_every: int = 0
) -> Path:
    """The samples, a start event, a parameter set and (if asked) a status per 0.5 s."""
    writer = robot_writer(path)
    writer.add_params(ParamSet(seq=samples[0].seq, params=PARAMS))
    writer.add_event(START)
    step = sync_every or len(samples)
    for first in range(0, len(samples), step):
        writer.add_samples(samples[first : first + step])
        if statuses:
            for sample in samples[first : first + step : 500]:
                writer.add_status(robot_status(sample.seq))
        if sync_every:
            writer.sync()
    writer.close("stopped")
    return path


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


# replay ----------------------------------------------------------------------------------


@dataclass
class Heard:
    """What a plain subscriber to a robot rig's keys received, decoded, in order."""

    telemetry: list[RobotSample] = field(default_factory=list)
    batches: list[RobotSample] = field(default_factory=list)
    statuses: list[Status] = field(default_factory=list)
    changed: threading.Condition = field(default_factory=threading.Condition)

    def keep(self, add: Callable[[], None]) -> None:
        with self.changed:
            add()
            self.changed.notify_all()

    def wait_for(self, predicate: Callable[[], bool]) -> None:
        with self.changed:
            assert self.changed.wait_for(predicate, WAIT_S), "not reached in time"


@contextmanager
def robot_listener(endpoint: str, rig: str) -> Iterator[Heard]:
    keys, heard = RigKeys(rig), Heard()
    session = zenoh.open(zenoh_config(connect=[endpoint]))

    def on_telemetry(sample: zenoh.Sample) -> None:
        decoded = decode_samples(sample.payload.to_bytes(), RIG_TYPE)
        heard.keep(lambda: heard.telemetry.extend(decoded))

    def on_batch(sample: zenoh.Sample) -> None:
        decoded = decode_samples(sample.payload.to_bytes(), RIG_TYPE)
        heard.keep(lambda: heard.batches.extend(decoded))

    def on_status(sample: zenoh.Sample) -> None:
        status = msgspec.json.decode(sample.payload.to_bytes(), type=Status)
        heard.keep(lambda: heard.statuses.append(status))

    declared = [
        session.declare_subscriber(keys.telemetry, on_telemetry),
        session.declare_subscriber(keys.telemetry_batch, on_batch),
        session.declare_subscriber(keys.status, on_status),
    ]
    try:
        yield heard
    finally:
        for subscriber in declared:
            subscriber.undeclare()  # type: ignore[no-untyped-call]
        session.close()  # type: ignore[no-untyped-call]


def _control(endpoint: str, rig: str, request: dict[str, object]) -> dict[str, object]:
    session = zenoh.open(zenoh_config(connect=[endpoint]))
    try:
        payload = json.dumps(request).encode()
        for reply in session.get(RigKeys(rig).replay, payload=payload, timeout=10.0):
            assert reply.ok is not None
            answer: dict[str, object] = json.loads(reply.ok.payload.to_bytes())
            return answer
    finally:
        session.close()  # type: ignore[no-untyped-call]
    raise AssertionError("no reply")


@pytest.mark.parametrize("statuses", [True, False], ids=["recorded-status", "no-status"])
def test_a_replay_publishes_robot_samples_without_a_gap_and_a_robot_status(
    walked: list[RobotSample], tmp_path: Path, statuses: bool
) -> None:
    samples = walked[:3000]
    path = write_robot_session(tmp_path / "hip.mcap", samples, statuses=statuses)
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    options = ReplayOptions(rig="hip-replay", speed=10.0, listen=(endpoint,), paused=True)
    with Replay(Recording(read_session(path)), options) as replay:
        thread = threading.Thread(target=replay.run, daemon=True)
        thread.start()
        try:
            with robot_listener(endpoint, "hip-replay") as heard:
                heard.wait_for(lambda: bool(heard.statuses))  # subscribed, and paused
                assert _control(endpoint, "hip-replay", {"command": "play"})["playing"] is True
                heard.wait_for(
                    lambda: (
                        len(heard.telemetry) == len(samples) == len(heard.batches)
                        and any(
                            s.replay is not None and not s.replay.playing for s in heard.statuses
                        )
                    )
                )
                with heard.changed:
                    assert [s.seq for s in heard.telemetry] == list(range(len(samples)))
                    assert heard.telemetry == samples
                    assert heard.batches == samples
                    played = list(heard.statuses)
        finally:
            replay.stop()
            thread.join(WAIT_S)
    assert {s.rig_type for s in played} == {RIG_TYPE}
    assert {s.rig for s in played} == {"hip-replay"}
    assert played[-1].state == RigState.RUNNING
    assert played[-1].params == PARAMS


# the report ------------------------------------------------------------------------------


def _rms(values: list[float]) -> float | None:
    return math.sqrt(sum(v * v for v in values) / len(values)) if values else None


def _expected(samples: list[RobotSample]) -> dict[str, object]:
    """The metrics of contract/testrobot_metrics.py, computed sample by sample."""
    e1 = [1000.0 * (s.carriage_ref_m - s.carriage_m) for s in samples]
    e2 = [math.degrees(s.thigh_angle_ref_rad - s.thigh_angle_rad) for s in samples]
    stance = [k for k, s in enumerate(samples) if s.stance]
    starts = [
        k for k in range(1, len(samples)) if samples[k].gait_phase < samples[k - 1].gait_phase
    ]
    peaks = [max(s.ground_force_N for s in samples[a:b]) for a, b in itertools.pairwise(starts)]
    knee = [math.degrees(s.knee_angle_rad) for s in samples]
    return {
        "ticks": len(samples),
        "stance_ticks": len(stance),
        "strides": len(peaks),
        "hip_vertical_rmse_mm": _rms(e1),
        "hip_vertical_rmse_mm_stance": _rms([e1[k] for k in stance]),
        "thigh_angle_rmse_deg": _rms(e2),
        "thigh_angle_rmse_deg_stance": _rms([e2[k] for k in stance]),
        "knee_angle_min_deg": min(knee),
        "knee_angle_max_deg": max(knee),
        "ground_force_peak_N": sum(peaks[-3:]) / len(peaks[-3:]),
        "ground_force_max_N": max(s.ground_force_N for s in samples),
        "vertical_voltage_max_V": max(abs(s.vertical_voltage_V) for s in samples),
        "rotary_voltage_max_V": max(abs(s.rotary_voltage_V) for s in samples),
        "nonfinite_ticks": 0,
        "peaks": peaks,
        "starts": [samples[k].t_s for k in starts[:-1]],
    }


def _close_to(expected: dict[str, object]) -> dict[str, object]:
    """Numbers to within rounding (the report sums in another order), None as None."""
    return {
        name: None if value is None else pytest.approx(value, rel=1e-9, abs=1e-12)
        for name, value in expected.items()
    }


def _report(path: Path, out: Path) -> tuple[int, str, str]:
    stdout, stderr = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(stdout), contextlib.redirect_stderr(stderr):
        code = main(["report", str(path), "--out", str(out)])
    return code, stdout.getvalue(), stderr.getvalue()


def test_the_report_of_a_robot_session_has_the_robots_metrics(
    walked: list[RobotSample], tmp_path: Path
) -> None:
    path = write_robot_session(tmp_path / "hip.mcap", walked)
    code, out, err = _report(path, tmp_path / "report")
    assert code == 0, err
    assert err == ""
    document = json.loads((tmp_path / "report" / "metrics.json").read_text())
    expected = _expected(walked)
    peaks, starts = expected.pop("peaks"), expected.pop("starts")
    summary = document["summary"]
    assert summary == _close_to(expected)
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
    code, _, err = _report(path, tmp_path / "report")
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


# the recorder ----------------------------------------------------------------------------


def paced(batches: range) -> Iterator[int]:
    """The first seq of each batch when a rig at twice real time would publish it.

    A server publishes events and telemetry as its ticks come, and the bus does not keep
    the order between its keys; a burst of seconds of both would reach the recorder in
    an order no rig sends.
    """
    deadline_s = time.monotonic()
    for first in batches:
        deadline_s += 0.5 * batches.step * PERIOD_S
        time.sleep(max(deadline_s - time.monotonic(), 0.0))
        yield first


@contextmanager
def robot_rig(rig: str) -> Iterator[tuple[str, zenoh.Session]]:
    """A session listening on a free port, where the test publishes as a robot's server."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    session = zenoh.open(zenoh_config(listen=[endpoint]))
    try:
        yield endpoint, session
    finally:
        session.close()  # type: ignore[no-untyped-call]


def test_the_recorder_writes_a_robots_homing_and_its_walk_as_robot_sessions(
    walked: list[RobotSample], tmp_path: Path
) -> None:
    keys = RigKeys("hip")
    block = zenoh.CongestionControl.BLOCK
    with robot_rig("hip") as (endpoint, rig):
        recorder = Recorder(RecorderOptions(rig="hip", directory=tmp_path, connect=(endpoint,)))
        statuses: list[RecorderStatus] = []
        seen = threading.Condition()

        def on_recorder(sample: zenoh.Sample) -> None:
            with seen:
                statuses.append(msgspec.json.decode(sample.payload.to_bytes(), type=RecorderStatus))
                seen.notify_all()

        watch = rig.declare_subscriber(keys.recorder_status, on_recorder)
        thread = threading.Thread(target=recorder.run, daemon=True)
        thread.start()
        try:
            with seen:
                assert seen.wait_for(lambda: bool(statuses), WAIT_S)  # connected
            batches = rig.declare_publisher(keys.telemetry_batch, congestion_control=block)
            events = rig.declare_publisher(keys.events, congestion_control=block)
            status = rig.declare_publisher(keys.status, congestion_control=block)
            homing = [
                (100, state_event(100, RigState.HOMING, "idle -> homing: home by test")),
                (900, state_event(900, RigState.IDLE, "homing -> idle: homed")),
                (1500, state_event(1500, RigState.RUNNING, "idle -> running: start by test")),
                (2500, state_event(2500, RigState.STOPPING, "running -> stopping: stop by test")),
                (3000, state_event(3000, RigState.IDLE, "stopping -> idle: stopped")),
            ]
            # no status before the homing starts: its session waits for the rig's type, and
            # the telemetry until then is kept, undecoded, for its pre-roll
            for first in paced(range(0, 3200, 10)):
                if first == 300:
                    status.put(msgspec.json.encode(robot_status(first, RigState.HOMING)))
                for seq, event in homing:
                    if first <= seq < first + 10:
                        events.put(msgspec.json.encode(event))
                batches.put(msgspec.json.encode(walked[first : first + 10]))
            with seen:
                assert seen.wait_for(
                    lambda: statuses[-1].state == "waiting" and statuses[-1].samples > 1500,
                    WAIT_S,
                ), statuses[-1]
        finally:
            recorder.stop()
            thread.join(WAIT_S)
            recorder.close()
            watch.undeclare()  # type: ignore[no-untyped-call]
    files = sorted(tmp_path.glob("hip_*.mcap"), key=lambda p: p.stat().st_mtime_ns)
    assert len(files) == 2
    homed, walk = (read_session(path) for path in files)
    for session in (homed, walk):
        assert session.complete
        assert session.rig_type == RIG_TYPE
        assert session.metadata[SESSION_METADATA]["rig_type"] == RIG_TYPE
        assert session.metadata["biartic.result"]["ended"] == "stopped"
    # from the start's tick to the end's; the batch that holds the end's tick may come
    # before its event, and then the session keeps that batch whole
    for session, start, end in ((homed, 100, 900), (walk, 1500, 3000)):
        ticks = len(session.samples)
        assert end - start < ticks <= end - start + 10
        assert session.samples == walked[start : start + ticks]
    assert [e.state for e in walk.events] == [RigState.STOPPING, RigState.IDLE]
    assert [s.state for s in homed.statuses] == [RigState.HOMING]


# a real robot server -----------------------------------------------------------------------


def _latest(statuses: Collector) -> Status:
    return msgspec.convert(statuses.snapshot()[-1], Status)


def test_the_recorder_records_a_robot_servers_homing_and_walk_and_the_report_reads_it(
    tmp_path: Path,
) -> None:
    out = tmp_path / "sessions"
    statuses, recorded = Collector(), Collector()
    with running_server("testrobot", "--config", str(EXAMPLE)) as server:
        keys = server.keys
        argv = server.process.args
        assert isinstance(argv, list)
        endpoint = str(argv[argv.index("--listen") + 1])
        server.session.declare_subscriber(keys.status, statuses.add_json)
        server.session.declare_subscriber(keys.recorder_status, recorded.add_json)
        recorder = Recorder(RecorderOptions(rig="testrobot", directory=out, connect=(endpoint,)))
        thread = threading.Thread(target=recorder.run, daemon=True)
        thread.start()
        try:
            server.wait_for(lambda: recorded.snapshot() and statuses.snapshot())
            assert server.command("home")["ok"] is True
            server.wait_for(lambda: _latest(statuses).drivers.get("homed") == "yes", 60.0)
            server.wait_for(lambda: _latest(statuses).state == "idle")
            assert server.command("start")["ok"] is True
            started = _latest(statuses).seq
            server.wait_for(lambda: _latest(statuses).seq > started + 4000)  # three wraps
            assert server.command("stop")["ok"] is True
            server.wait_for(lambda: _latest(statuses).state == "idle")

            def walk_recorded() -> bool:
                shown = msgspec.convert(recorded.snapshot()[-1], RecorderStatus)
                return shown.state == "waiting" and shown.samples > 4000

            server.wait_for(walk_recorded)  # the second session closed
        finally:
            recorder.stop()
            thread.join(WAIT_S)
            recorder.close()
    homing, walk = (
        read_session(path)
        for path in sorted(out.glob("*.mcap"), key=lambda p: p.stat().st_mtime_ns)
    )
    for session in (homing, walk):
        assert session.complete
        assert session.rig_type == RIG_TYPE
        assert {s.rig_type for s in session.statuses} == {RIG_TYPE}
        seqs = [s.seq for s in session.samples]
        assert seqs == list(range(seqs[0], seqs[0] + len(seqs)))  # every tick once
    assert homing.samples[-1].seq < walk.samples[0].seq
    assert homing.events[-1].state == RigState.IDLE  # homed: the homing's session ends
    assert homing.metadata["biartic.result"]["ended"] == "stopped"
    assert [e.state for e in walk.events if e.kind == "state"][-2:] == [
        RigState.STOPPING,
        RigState.IDLE,
    ]
    assert len(walk.samples) > 4000
    code, text, err = _report(walk.path, tmp_path / "report")
    assert code == 0, err
    summary = json.loads((tmp_path / "report" / "metrics.json").read_text())["summary"]
    expected = _expected(walk.samples_of(RobotSample))
    del expected["peaks"], expected["starts"]
    assert summary == _close_to(expected)
    assert summary["strides"] >= 2
    assert "(rig type testrobot)" in text.splitlines()[0]
