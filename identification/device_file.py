"""The device-parameter file (TOML) that an identification writes.

    # Device parameters identified by biartic identify from <file>
    [identification]
    recording = "session.mcap"
    identified_at = "2026-12-18T12:00:00Z"
    experiments = ["ankle-steps", "bowden-steps", "cable-spring"]

    [ankle]
    motor_inertia_kg_m2 = { value = 4.1e-06, standard_error = 3e-08, source = "fitted",
                            experiment = "ankle-steps", nrmse = 0.012 }   (one line)
    torque_constant_Nm_per_A = { value = 0.0335, source = "data sheet" }
    ...

Each table holds fields of drivers/params (AnkleProsthesisParams, BowdenActuatorParams)
by their names; only the tables of the experiments fitted are written, and in them only
the values fitted and the data-sheet values they rest on. Floats are written in repr
precision (they read back as the same float); drivers/params/device_params_file.py
reads the file. Written by hand: the format is small and tomllib reads it back in tests.
Dataflow position: the last step of an identification; the file feeds the rig's config.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path

FITTED = "fitted"
DATA_SHEET = "data sheet"


@dataclass(frozen=True, slots=True)
class Entry:
    """One parameter's value and where it comes from."""

    value: float
    source: str
    standard_error: float | None = None
    experiment: str | None = None
    nrmse: float | None = None


@dataclass(frozen=True, slots=True)
class Table:
    entries: Mapping[str, Entry]
    comments: Sequence[str] = ()
    """Lines written as TOML comments under the table's header."""


def toml_string(text: str) -> str:
    """A TOML basic string: quotes, backslashes and control characters escaped."""
    out = []
    for ch in text:
        if ch in {'"', "\\"}:
            out.append("\\" + ch)
        elif ch == "\n":
            out.append("\\n")
        elif ch == "\t":
            out.append("\\t")
        elif ord(ch) < 0x20 or ord(ch) == 0x7F:
            out.append(f"\\u{ord(ch):04x}")
        else:
            out.append(ch)
    return '"' + "".join(out) + '"'


def toml_float(value: float) -> str:
    if not math.isfinite(value):
        raise ValueError(f"{value!r} cannot be a device parameter")
    return repr(float(value))


def _entry(entry: Entry) -> str:
    parts = [f"value = {toml_float(entry.value)}"]
    if entry.standard_error is not None:
        parts.append(f"standard_error = {toml_float(entry.standard_error)}")
    parts.append(f"source = {toml_string(entry.source)}")
    if entry.experiment is not None:
        parts.append(f"experiment = {toml_string(entry.experiment)}")
    if entry.nrmse is not None:
        parts.append(f"nrmse = {toml_float(entry.nrmse)}")
    return "{ " + ", ".join(parts) + " }"


def format_device_file(
    recording: Path,
    identified_at: datetime,
    experiments: Sequence[str],
    tables: Mapping[str, Table],
) -> str:
    """The file's text: the [identification] table, then each device's table."""
    stamp = identified_at.astimezone(UTC).strftime("%Y-%m-%dT%H:%M:%SZ")
    names = ", ".join(toml_string(name) for name in experiments)
    shown = str(recording).replace("\n", " ")
    lines = [
        f"# Device parameters identified by biartic identify from {shown}",
        "[identification]",
        f"recording = {toml_string(recording.name)}",
        f"identified_at = {toml_string(stamp)}",
        f"experiments = [{names}]",
    ]
    for name, table in tables.items():
        lines += ["", f"[{name}]"]
        lines += [f"# {comment}" for comment in table.comments]
        lines += [f"{key} = {_entry(entry)}" for key, entry in table.entries.items()]
    return "\n".join(lines) + "\n"


def write_device_file(
    path: Path,
    recording: Path,
    identified_at: datetime,
    experiments: Sequence[str],
    tables: Mapping[str, Table],
) -> Path:
    """Write the file whole, by a rename, so a reader never sees half of it."""
    text = format_device_file(recording, identified_at, experiments, tables)
    partial = path.with_name(path.name + ".partial")
    partial.write_text(text, encoding="utf-8")
    partial.replace(path)
    return path
