"""The test robot's sessions for the recordings' tests: its samples, statuses, events and
files (tests/test_testrobot_recordings.py, tests/test_testrobot_recorder.py).

The samples come from the robot itself: the plant of drivers/sim/testrobot under the
sliding-mode control of server/testrobot, tick by tick at 1 kHz with the foot on the
belt, so that the files hold stance and swing, force peaks and the voltages the control
commanded. The robot's classes are reached through their module, so that pytest does not
take TestRobotModel for a test.
"""

from __future__ import annotations

import contextlib
import dataclasses
import io
import itertools
import math
from pathlib import Path

import numpy as np
import pytest

from biartic.cli import main
from contract.messages import (
    Event,
    LoopTiming,
    ParamInfo,
    Status,
)
from contract.states import EventKind, RigState
from contract.testrobot import RIG_TYPE, RobotSample
from drivers import backends
from recordings.format import ParamSet
from recordings.robot_plots import FIGURE_SIZE_IN
from recordings.session_writer import SessionWriter
from recordings.stride_plots import FIGURE_DPI
from server.testrobot.sliding_mode import (
    SlidingModeController,
    SlidingModeGains,
    SlidingModeInputs,
)
from server.testrobot.trajectory import TestRobotTrajectory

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


def rms(values: list[float]) -> float | None:
    return math.sqrt(sum(v * v for v in values) / len(values)) if values else None


def expected_metrics(samples: list[RobotSample]) -> dict[str, object]:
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
        "hip_vertical_rmse_mm": rms(e1),
        "hip_vertical_rmse_mm_stance": rms([e1[k] for k in stance]),
        "thigh_angle_rmse_deg": rms(e2),
        "thigh_angle_rmse_deg_stance": rms([e2[k] for k in stance]),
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


def close_to(expected: dict[str, object]) -> dict[str, object]:
    """Numbers to within rounding (the report sums in another order), None as None."""
    return {
        name: None if value is None else pytest.approx(value, rel=1e-9, abs=1e-12)
        for name, value in expected.items()
    }


def run_report(path: Path, out: Path) -> tuple[int, str, str]:
    stdout, stderr = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(stdout), contextlib.redirect_stderr(stderr):
        code = main(["report", str(path), "--out", str(out)])
    return code, stdout.getvalue(), stderr.getvalue()
