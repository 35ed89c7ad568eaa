"""The bus contract: one declaration per message, and the telemetry decoder.

Each struct here is the payload of one message kind; the same declaration gives the JSON
on the bus, the JSON schema in recordings and the console's decoder. Every field carries
its SI unit in its name. Conventions (docs/conventions.md): ankle dorsiflexion positive,
plantarflexion torque positive, knee flexion positive, gait phase 0 at touchdown.
"""

from __future__ import annotations

import msgspec

from contract.states import EventKind, RigState


class TelemetrySample(msgspec.Struct, frozen=True, kw_only=True):
    """One control tick: what the controllers saw, wanted and commanded."""

    seq: int
    """Consecutive tick number."""
    t_s: float
    """Tick time since the loop started."""
    gait_phase: float
    """t_g of eq. (23), 0 at the detected touchdown, held at 1."""
    touchdown: bool
    """A touchdown was detected at this tick."""
    stride_time_s: float
    """T_prev of eq. (23)."""
    ankle_angle_rad: float
    """alpha, measured."""
    ankle_angle_ref_rad: float
    """alpha_H(t_g), the normative angle."""
    normative_torque_Nm: float
    """M_H(t_g) for this user's mass."""
    ankle_torque_ref_Nm: float
    """M_ref of eq. (24)."""
    ankle_torque_Nm: float
    """M_ankle of eq. (27), from the measured M_P and F_B."""
    prosthesis_torque_des_Nm: float
    """M_P,des of eq. (25)."""
    prosthesis_torque_Nm: float
    """M_P estimated from the series spring's deflection."""
    bowden_force_des_N: float
    """F_B,des of eq. (26)."""
    bowden_force_N: float
    """F_B from the load cell."""
    knee_torque_Nm: float
    """M_knee of eq. (28), knee flexion."""
    knee_angle_rad: float
    shank_angular_velocity_rad_s: float
    prosthesis_current_A: float
    bowden_current_A: float
    kappa: float
    """kappa as applied this tick (slewed towards the requested value)."""
    prosthesis_motor_angle_rad: float = 0.0
    """The prosthesis drive's encoder, motor side (before the gear), as the drive read it."""
    prosthesis_motor_velocity_rad_s: float = 0.0
    """The prosthesis drive's own velocity estimate, motor side."""
    prosthesis_current_measured_A: float = 0.0
    """The prosthesis drive's measured current (`prosthesis_current_A` is the command)."""
    bowden_motor_angle_rad: float = 0.0
    """The Bowden drive's encoder, motor side (before the cable drum)."""
    bowden_motor_velocity_rad_s: float = 0.0
    bowden_current_measured_A: float = 0.0
    """The Bowden drive's measured current (`bowden_current_A` is the command)."""
    tick_monotonic_ns: int = 0
    """CLOCK_MONOTONIC at the tick's wake-up (0 in offline simulation); comparable across
    processes of one machine, for latency measurements."""


class LoopTiming(msgspec.Struct, frozen=True, kw_only=True):
    """Wake-up lateness of the control loop against its absolute deadlines."""

    ticks: int
    lateness_p50_us: float
    lateness_p99_us: float
    lateness_max_us: float
    overruns: int
    """Ticks that woke later than the overrun threshold."""
    compute_p99_us: float
    """Time from wake-up to the commands written."""


class ParamInfo(msgspec.Struct, frozen=True, kw_only=True):
    """One operator parameter: its value, unit and allowed range, and how to show it.

    The server's parameter table says all of it; a console builds its controls from it.
    The fields after `applied` came later: a message without them decodes to these
    defaults.
    """

    value: float
    unit: str
    min: float
    max: float
    applied: float | None = None
    """The value the loop runs with now, where it is slewed towards `value`."""
    label: str = ""
    """What a console calls it (with its unit); empty: unknown, use the name."""
    step: float = 0.0
    """A console control's step; 0: unknown."""
    default: float | None = None
    """The parameter table's default."""
    slew_per_s: float | None = None
    """Largest change the loop applies per second; None: at once (or unknown)."""
    widget: str = "slider"
    """`slider` over [min, max], or `number`: typed, and not clamped by the page."""


class ReplayInfo(msgspec.Struct, frozen=True, kw_only=True):
    """Where a replay of a session file stands; only a replay's `Status` carries it.

    Every time is on the recording's own axis, the `t_s` of its telemetry and events.
    """

    file: str
    """The session file's name (without its directory)."""
    position_s: float
    """The playhead: the `t_s` the replay has reached."""
    start_t_s: float
    """`t_s` of the file's first sample."""
    end_t_s: float
    """`t_s` of the file's last sample."""
    duration_s: float
    """`end_t_s - start_t_s`."""
    speed: float
    """Times real time, 0.1 to 10."""
    playing: bool
    """False while paused (also at the end of the file)."""
    markers: list[tuple[float, str]]
    """The recorded `marker` events as `[t_s, text]`, in order."""


class Status(msgspec.Struct, frozen=True, kw_only=True):
    """The server's state, published at least once a second on biartic/<rig>/status."""

    rig: str
    server_version: str
    state: RigState
    faults: list[str]
    """Latched faults, each `code: detail`; empty unless state is fault (or estop after
    a fault)."""
    params: dict[str, ParamInfo]
    seq: int
    """The newest tick published."""
    uptime_s: float
    loop_last_second: LoopTiming
    loop_since_start: LoopTiming
    realtime: dict[str, str]
    """How the loop process was set up: scheduler, cpu, memory lock, with any warning."""
    drivers: dict[str, str]
    """Driver health: `kind` (simulated or can), `health` (ok or fault),
    `newest_sample_age_ms` (age of the oldest device's newest sample), and from servers
    that calibrate, `calibrated` (yes, no, or not needed) and `calibration` (where the
    offsets came from, or why there are none), and newer ones the bus's counts
    `late_frames`, `short_cycles` and `bad_frames` (decimal, "0" without a bus); a
    client must accept their absence."""
    telemetry_dropped: int
    """Samples the publisher could not keep up with (0 in normal operation)."""
    consoles: int
    """Operator consoles whose heartbeat is current (within the deadman timeout, or 2 s
    without a deadman)."""
    deadman_timeout_s: float | None
    replay: ReplayInfo | None = None
    """Set only by `biartic replay`: this rig is a recording played back, not a live rig."""
    experiment: str = ""
    """In the experiment state: the running experiment's latest event (`step ankle-steps
    3 of 6: ...`, or the pose it waits for); empty otherwise."""
    rig_type: str = "bypass"
    """What kind of rig this is (contract/rig_types.py); older servers: the bypass rig."""


class Event(msgspec.Struct, frozen=True, kw_only=True):
    """One thing that happened, on biartic/<rig>/events, with the tick it happened at."""

    seq: int
    kind: EventKind
    detail: str
    t_s: float
    old: dict[str, float] | None = None
    new: dict[str, float] | None = None
    who: str = ""
    state: RigState | None = None
    """The rig's state after the event (the server always sets it)."""


class RecorderStatus(msgspec.Struct, frozen=True, kw_only=True):
    """The rig's recorder, on biartic/<rig>/recorder/status twice a second."""

    rig: str
    state: str
    """waiting (armed, no session open), recording, off (not armed) or error."""
    armed: bool
    """Sessions are recorded: each start opens a file (or one file spans the run)."""
    mode: str
    """auto (a file from each start to its stop or E-STOP) or continuous (one file)."""
    directory: str
    file: str
    """The file being written, or the last one written; empty before the first."""
    duration_s: float
    """Of the session being written (or the last one), in tick time."""
    size_bytes: int
    samples: int
    dropped: int
    """Ticks missing from the session's telemetry (gaps in seq)."""
    error: str
    """Why the last session could not be written; empty when all is well."""
    notes: str


class Reply(msgspec.Struct, frozen=True, kw_only=True):
    """The reply of a command query: ok, or an error that says why."""

    ok: bool
    state: RigState
    error: str = ""
    seq: int = 0


class ParamsError(msgspec.Struct, frozen=True, kw_only=True):
    """The error reply (reply_err) of a parameter set: every problem, by field."""

    error: str
    """Every problem, `field: why`, joined with `; `."""
    fields: dict[str, str] = {}
    """Each bad field (or `payload`) and why; empty when the set itself was fine."""


class ErrorReply(msgspec.Struct, frozen=True, kw_only=True):
    """The error reply (reply_err) of a query whose answer has no error of its own: a
    recorder command, the design."""

    error: str


class ReplayReply(msgspec.Struct, frozen=True, kw_only=True):
    """The reply of a replay's control query: ok or why not, and where the replay stands."""

    ok: bool
    error: str = ""
    position_s: float
    """The playhead after the command (the recording's `t_s`)."""
    seq: int
    """The newest tick published (-1 before the first)."""
    playing: bool
    speed: float


def decode_telemetry(payload: bytes) -> list[TelemetrySample]:
    """The samples of one telemetry message (a JSON array of consecutive samples).

    JSON has no NaN: a non-finite reading (a broken sensor, the tick it faults) is sent
    as null, and comes back here as NaN. Raises msgspec.ValidationError or DecodeError
    for anything that is not telemetry.
    """
    try:  # the common case, at C speed; a null (NaN) sends it the slow way
        return msgspec.json.decode(payload, type=list[TelemetrySample])
    except msgspec.ValidationError:
        pass
    rows = msgspec.json.decode(payload)
    if not isinstance(rows, list):
        raise msgspec.ValidationError("telemetry must be a JSON array of samples")
    return [
        msgspec.convert(
            {k: _NAN if v is None else v for k, v in row.items()} if isinstance(row, dict) else row,
            TelemetrySample,
        )
        for row in rows
    ]


_NAN = float("nan")
