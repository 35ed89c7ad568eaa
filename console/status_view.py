"""What the status block says, as plain functions of what the console knows.

Kept apart from viser so the wording and the colours are tested without a browser.
Dataflow position: the console, between the rig client and the page.
"""

from __future__ import annotations

import html
from dataclasses import dataclass

from biartic.messages import Event, RecorderStatus, Status, TelemetrySample

STALE_AFTER_S = 0.5
"""No telemetry for this long: the page says the data is stale."""

_STATE_LOOK = {
    "running": ("RUNNING", "#1b8a3a"),
    "idle": ("STOPPED", "#5f6b7a"),
    "stopping": ("STOPPING", "#b7791f"),
    "estop": ("E-STOP", "#c62828"),
    "fault": ("FAULT", "#c62828"),
}


@dataclass(frozen=True, slots=True)
class StatusView:
    headline: str
    colour: str
    detail: str
    """One line under the headline: the fault's reason, E-STOP requested, or the
    connection problem."""
    warning: str
    """Non-empty when the data on screen cannot be trusted (stale, server gone)."""


def status_view(
    status: Status | None,
    server_alive: bool,
    telemetry_age_s: float,
    estop_requested: bool,
) -> StatusView:
    warning = ""
    if not server_alive:
        warning = "server not running: waiting for it to come back"
    elif telemetry_age_s > STALE_AFTER_S:
        age = "never" if telemetry_age_s == float("inf") else f"{telemetry_age_s:.1f} s ago"
        warning = f"STALE DATA: last telemetry {age}"
    if status is None:
        headline, colour = ("NO SERVER", "#5f6b7a")
        detail = ""
    else:
        headline, colour = _STATE_LOOK.get(status.state, (status.state.upper(), "#5f6b7a"))
        detail = "; ".join(status.faults) if status.faults else ""
    if estop_requested and (status is None or status.state != "estop"):
        headline, colour, detail = (
            "E-STOP requested",
            "#c62828",
            "waiting for the server to confirm",
        )
    return StatusView(headline, colour, detail, warning)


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
    latest: TelemetrySample | None,
    recorder: RecorderStatus | None = None,
) -> str:
    """Gait phase, stride time, loop timing, the loop's set-up and the recorder."""
    lines = []
    if latest is not None:
        lines.append(
            f"**Gait phase** {latest.gait_phase:.2f} · **stride time** {latest.stride_time_s:.2f} s"
        )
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
    if status is not None or recorder is not None:
        lines.append(recorder_line(recorder))
    return "  \n".join(lines) or "waiting for the server…"


def events_markdown(events: list[Event]) -> str:
    if not events:
        return "*no events yet*"
    return "  \n".join(
        f"`{e.seq}` {html.escape(e.kind)}: {html.escape(e.detail)}" for e in events[:8]
    )
