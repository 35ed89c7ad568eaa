"""What the status block says, as plain functions of what the console knows.

A live rig shows its state in its colour; a replay (a status with `replay` set) shows
a REPLAY badge instead, with the file and the playhead, and the state the recording
had there only as a detail. A test robot (`Status.rig_type` testrobot) also says whether
it is homed (`Status.drivers["homed"]`): idle and not homed, the detail says to home it
before Start, and HOMING is a state of its own. Kept apart from viser so the wording and
the colours are tested without a browser.
Dataflow position: the console, between the rig client and the page.
"""

from __future__ import annotations

import html
from dataclasses import dataclass

from contract.messages import Event, RecorderStatus, ReplayInfo, Status, TelemetrySample
from contract.testrobot import (
    LOWER_LIMIT_SWITCH,
    ROTARY_LIMIT_SWITCH,
    UPPER_LIMIT_SWITCH,
    RobotSample,
)
from contract.testrobot import RIG_TYPE as TESTROBOT

STALE_AFTER_S = 0.5
"""No telemetry for this long: the page says the link is lost and the data stale (the
status view is redrawn several times a second, so the words show within a second)."""

_STATE_LOOK = {
    "running": ("RUNNING", "#1b8a3a"),
    "idle": ("STOPPED", "#5f6b7a"),
    "stopping": ("STOPPING", "#b7791f"),
    "estop": ("E-STOP", "#c62828"),
    "fault": ("FAULT", "#c62828"),
    "homing": ("HOMING", "#1f6fb2"),
}
REPLAY_LOOK = ("REPLAY", "#5b3a8c")
NOT_HOMED = "not homed: Home before Start"
"""The detail of an idle test robot that has not found its zero yet."""
_SWITCH_NAMES = (
    (UPPER_LIMIT_SWITCH, "upper"),
    (LOWER_LIMIT_SWITCH, "lower"),
    (ROTARY_LIMIT_SWITCH, "rotary home"),
)


@dataclass(frozen=True, slots=True)
class StatusView:
    headline: str
    colour: str
    detail: str
    """One line under the headline: the fault's reason, E-STOP requested, or the
    connection problem."""
    warning: str
    """Non-empty when the data on screen cannot be trusted (stale, server gone)."""


def position_line(info: ReplayInfo) -> str:
    """`walk.mcap · 12.3 / 40.0 s`: the file and the playhead from the file's start."""
    return f"{info.file} · {info.position_s - info.start_t_s:.1f} / {info.duration_s:.1f} s"


def replay_detail(status: Status, info: ReplayInfo) -> str:
    """The replay's line under the badge: file, playhead, playing or not, what was recorded."""
    playing = f"playing at {info.speed:g}×" if info.playing else "paused"
    recorded = _STATE_LOOK.get(status.state, (status.state.upper(), ""))[0]
    faults = f" ({'; '.join(status.faults)})" if status.faults else ""
    return f"{position_line(info)} · {playing} · recorded: {recorded}{faults}"


def status_view(
    status: Status | None,
    server_alive: bool,
    telemetry_age_s: float,
    estop_requested: bool,
    linked: bool = True,
) -> StatusView:
    """`linked`: this console's bus session holds a link (to the router or the server);
    without one, what is gone is the console's network, not the server."""
    replay = status.replay if status is not None else None
    paused_replay = replay is not None and not replay.playing
    warning = ""
    if not linked:
        warning = "LINK LOST: this console has no link to the bus; reconnecting"
    elif not server_alive:
        warning = "server not running (or its link lost): waiting for it to come back"
    elif telemetry_age_s > STALE_AFTER_S and not paused_replay:  # paused: nothing is sent
        # the loop publishes every tick, idle or not: silence is the link (or a stall)
        age = "never" if telemetry_age_s == float("inf") else f"for {telemetry_age_s:.1f} s"
        warning = f"LINK LOST: STALE DATA, no telemetry {age}"
    if status is None:
        headline, colour = ("NO SERVER", "#5f6b7a")
        detail = ""
    elif replay is not None:
        headline, colour = REPLAY_LOOK
        detail = replay_detail(status, replay)
    else:
        headline, colour = _STATE_LOOK.get(status.state, (status.state.upper(), "#5f6b7a"))
        detail = "; ".join(status.faults) if status.faults else ""
        if not detail and status.state == "idle" and needs_homing(status):
            detail = NOT_HOMED
    if estop_requested and (status is None or status.state != "estop"):
        headline, colour, detail = (
            "E-STOP requested",
            "#c62828",
            "waiting for the server to confirm",
        )
    return StatusView(headline, colour, detail, warning)


def is_testrobot(status: Status | None) -> bool:
    return status is not None and status.rig_type == TESTROBOT


def is_homed(status: Status | None) -> bool:
    """The test robot found its zero (`drivers["homed"]` is yes); any other rig: True."""
    return not is_testrobot(status) or (status is not None and status.drivers.get("homed") == "yes")


def needs_homing(status: Status | None) -> bool:
    """A test robot that has not found its zero: the server refuses Start."""
    return is_testrobot(status) and not is_homed(status)


def status_html(view: StatusView) -> str:
    """The big coloured state, its detail and any warning, as an HTML block."""
    parts = [
        f'<div style="font-size:2.0em;font-weight:700;color:#fff;background:{view.colour};'
        f'padding:0.25em 0.5em;border-radius:6px;text-align:center" data-state="'
        f'{html.escape(view.headline)}">{html.escape(view.headline)}</div>'
    ]
    if view.detail:
        parts.append(f'<div style="margin-top:0.3em">{html.escape(view.detail)}</div>')
    if view.warning:
        parts.append(
            '<div style="margin-top:0.3em;color:#fff;background:#b7791f;padding:0.2em 0.5em;'
            f'border-radius:4px;font-weight:600">{html.escape(view.warning)}</div>'
        )
    return "".join(parts)


def error_markdown(text: str) -> str:
    """A problem for the operator, in red; empty text, nothing."""
    return (
        f'<span style="color:#c62828">**{html.escape(text, quote=False)}**</span>' if text else ""
    )


def recorder_line(recorder: RecorderStatus | None) -> str:
    """The recorder's state: its file, duration, size and dropped ticks, or its error."""
    if recorder is None:
        return "**Recorder** not running (`biartic up --record` starts one)"
    name = recorder.file.rsplit("/", 1)[-1]
    size_MB = recorder.size_bytes / 1e6
    counts = (
        f"{recorder.duration_s:.1f} s · {size_MB:.1f} MB · {recorder.dropped} dropped"
        if name
        else ""
    )
    if recorder.state == "recording":
        return f'<span style="color:#c62828">**● Recording**</span> {name} · {counts}'
    if recorder.state == "error":
        return f'<span style="color:#c62828">**Recorder error:** {recorder.error}</span>'
    waiting = "waiting for start" if recorder.armed else "off"
    last = f" · last: {name} · {counts}" if name else ""
    return f"**Recorder** {waiting}{last}"


def details_markdown(
    status: Status | None,
    latest: TelemetrySample | RobotSample | None,
    recorder: RecorderStatus | None = None,
    rig: str = "",
) -> str:
    """Gait phase, stride time (the robot: stance or swing, F_GV, the closed switches),
    loop timing, the loop's set-up and the recorder."""
    lines = []
    if isinstance(latest, TelemetrySample):
        lines.append(
            f"**Gait phase** {latest.gait_phase:.2f} · **stride time** {latest.stride_time_s:.2f} s"
        )
    elif latest is not None:
        lines.append(robot_line(latest))
    if status is not None:
        loop = status.loop_last_second
        lines.append(
            f"**Loop** p99 lateness {loop.lateness_p99_us:.0f} µs · max "
            f"{loop.lateness_max_us:.0f} µs · overruns {status.loop_since_start.overruns}"
        )
        lines.append(
            f"**Rig** {status.rig} · server {status.server_version} · "
            f"{status.realtime.get('scheduler', '?')}"
        )
        lines.append(drivers_line(status.drivers))
    if status is not None or recorder is not None:
        lines.append(recorder_line(recorder))
    waiting = f"waiting for the server of rig **{rig}**…" if rig else "waiting for the server…"
    return "  \n".join(lines) or waiting


def robot_line(sample: RobotSample) -> str:
    """The test robot's gait: phase, stance or swing, the ground force, closed switches."""
    closed = [name for bit, name in _SWITCH_NAMES if sample.limit_switches & bit]
    switches = ", ".join(closed) if closed else "none"
    return (
        f"**Gait phase** {sample.gait_phase:.2f} · {'stance' if sample.stance else 'swing'} · "
        f"**F_GV** {sample.ground_force_N:.0f} N · **switches closed** {switches}"
    )


def drivers_line(drivers: dict[str, str]) -> str:
    """The drivers' kind and health, the newest sample's age, whether a test robot is
    homed and, on a bus, its counts."""
    line = (
        f"**Drivers** {drivers.get('kind', '?')} · {drivers.get('health', '?')} · "
        f"newest sample {drivers.get('newest_sample_age_ms', '?')} ms old"
    )
    if "homed" in drivers:
        line += f" · **homed** {drivers['homed']}"
    if drivers.get("kind") not in (None, "simulated") and "late_frames" in drivers:
        line += (
            f" · {drivers['late_frames']} late frames in {drivers.get('short_cycles', '?')} "
            f"cycles · {drivers.get('bad_frames', '?')} bad frames"
        )
    return line


def events_markdown(events: list[Event]) -> str:
    if not events:
        return "*no events yet*"
    return "  \n".join(
        f"`{e.seq}` {html.escape(e.kind)}: {html.escape(e.detail)}" for e in events[:8]
    )
