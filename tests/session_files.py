"""Session files of known content for the replay tests: every value follows from the seq."""

from __future__ import annotations

import math
from pathlib import Path

from contract.messages import Event, LoopTiming, ParamInfo, Status, TelemetrySample
from contract.states import EventKind, RigState
from recordings.session_writer import SessionWriter

TIMING = LoopTiming(
    ticks=1000, lateness_p50_us=20.0, lateness_p99_us=80.0, lateness_max_us=150.0, overruns=0,
    compute_p99_us=60.0,
)  # fmt: skip
PARAMS = {
    "kappa": ParamInfo(value=0.3, unit="", min=0.0, max=1.0, applied=0.3),
    "ankle_stiffness_Nm_per_rad_kg": ParamInfo(value=4.0, unit="Nm/rad/kg", min=0.0, max=10.0),
    "user_mass_kg": ParamInfo(value=85.0, unit="kg", min=30.0, max=200.0),
    "gait_speed_m_s": ParamInfo(value=1.0, unit="m/s", min=0.3, max=2.0),
}


def sample(seq: int, torque_Nm: float | None = None) -> TelemetrySample:
    """A tick whose values depend on its seq (or a constant torque), so nothing mixes up."""
    x = math.sin(0.003 * seq) + 0.01 * (seq % 13)
    torque = 80.0 * x if torque_Nm is None else torque_Nm
    return TelemetrySample(
        seq=seq, t_s=seq * 0.001, gait_phase=(seq % 1100) / 1100, touchdown=seq % 1100 == 0,
        stride_time_s=1.1 + 1e-6 * seq, ankle_angle_rad=0.2 * x, ankle_angle_ref_rad=0.21 * x,
        normative_torque_Nm=torque + 1.0, ankle_torque_ref_Nm=torque + 0.5,
        ankle_torque_Nm=torque, prosthesis_torque_des_Nm=0.7 * torque,
        prosthesis_torque_Nm=0.69 * torque, bowden_force_des_N=2.0 * torque,
        bowden_force_N=1.99 * torque, knee_torque_Nm=0.1 * torque, knee_angle_rad=0.3 * x,
        shank_angular_velocity_rad_s=2.0 * x, prosthesis_current_A=5.0 * x,
        bowden_current_A=4.0 * x, kappa=0.3, tick_monotonic_ns=10**9 + seq * 10**6,
    )  # fmt: skip


def recorded_status(
    seq: int, state: RigState = RigState.RUNNING, params: dict[str, ParamInfo] | None = None
) -> Status:
    return Status(
        rig="lab", server_version="0.3.0", state=state, faults=[],
        params=PARAMS if params is None else params, seq=seq, uptime_s=seq * 0.001,
        loop_last_second=TIMING, loop_since_start=TIMING,
        realtime={"scheduler": "SCHED_FIFO"}, drivers={"kind": "simulated"},
        telemetry_dropped=0, consoles=1, deadman_timeout_s=None,
    )  # fmt: skip


def new_writer(path: Path, start_params: dict[str, float] | None = None) -> SessionWriter:
    return SessionWriter(
        path, "lab", software_version="0.1.0", server_version="0.3.0", mode="manual",
        start_params={"kappa": 0.3} if start_params is None else start_params,
        user_mass_kg=85.0,
    )  # fmt: skip


TICKS = 3000
"""The ticks of `write_session`'s file: 3 s at 1 kHz."""
MARKER = Event(
    seq=1500, kind=EventKind.MARKER, detail="trial 3", t_s=1.5, who="test", state=RigState.RUNNING
)
START = Event(
    seq=100,
    kind=EventKind.STATE,
    detail="idle -> running: start by test",
    t_s=0.1,
    state=RigState.RUNNING,
)


def bare_status(seq: int, state: RigState = RigState.RUNNING) -> Status:
    """A recorded status without parameters."""
    return recorded_status(seq, state, params={})


def write_session(path: Path, ticks: int = TICKS, *, sync_every: int = 0) -> Path:
    """A session of `ticks` samples with a start and a marker event and a status per 0.5 s.

    `sync_every` closes a chunk every so many samples, so a cut file keeps the earlier ones.
    """
    writer = new_writer(path)
    step = sync_every or ticks
    for first in range(0, ticks, step):
        writer.add_samples([sample(seq) for seq in range(first, min(first + step, ticks))])
        for seq in range(first, min(first + step, ticks), 500):
            writer.add_status(bare_status(seq))
        for event in (START, MARKER):
            if first <= event.seq < first + step:
                writer.add_event(event)
        if sync_every:
            writer.sync()
    writer.close("stopped")
    return path
