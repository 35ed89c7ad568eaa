"""A rig's calibration file: the offsets of its readings, kept next to its RIG.toml.

`RIG.toml` has its calibration in `RIG.calibration.toml` beside it (`calibration_path`),
human-readable, every offset in SI with its unit in its name:

    # The calibration of rig "lab-a", written by biartic's calibrate command.
    rig = "lab-a"
    taken_at = "2026-03-02T10:15:00+00:00"

    [offsets]                      # subtracted from each raw reading
    load_cell_N = 1.52
    gyro_bias_rad_s = 0.0131
    prosthesis_motor_rad = -0.0046
    ankle_encoder_rad = 0.0012
    knee_encoder_rad = -0.0031

It is written atomically (a temporary file in the same directory, flushed to disk, then
renamed over the old one), so a reader finds the old calibration or the new one, never
half of either. Loading checks every field and the rig's name; a problem is a
`CalibrationFileError` naming the file and the field. It imports nothing but the
standard library and `drivers.interfaces`. Dataflow position: start-up, and the end of a
calibration.
"""

from __future__ import annotations

import dataclasses
import math
import os
import tempfile
import tomllib
from dataclasses import dataclass
from pathlib import Path

from drivers.interfaces import Calibration, CalibrationOffsets

SUFFIX = ".calibration.toml"
_OFFSETS = tuple(f.name for f in dataclasses.fields(CalibrationOffsets))


class CalibrationFileError(ValueError):
    """A calibration file that cannot be used; the message names the file and field."""

    def __init__(self, path: Path, field: str, problem: str) -> None:
        super().__init__(f"{path}: {field}: {problem}")
        self.path = path
        self.field = field
        self.problem = problem


def calibration_path(config_file: Path) -> Path:
    """`RIG.toml` -> `RIG.calibration.toml`, in the same directory."""
    return config_file.with_name(config_file.stem + SUFFIX)


@dataclass(frozen=True, slots=True)
class CalibrationFile:
    """Where one rig keeps its calibration; picklable, for the loop process."""

    path: Path
    rig: str
    """The rig's name: a file that names another rig is refused."""

    def load(self) -> Calibration | None:
        """The calibration in the file; None when there is no file. Raises
        CalibrationFileError naming the field for anything else that is wrong."""
        try:
            text = self.path.read_text(encoding="utf-8")
        except FileNotFoundError:
            return None
        except (OSError, UnicodeDecodeError) as error:
            raise CalibrationFileError(self.path, "file", f"cannot be read ({error})") from None
        try:
            document = tomllib.loads(text)
        except tomllib.TOMLDecodeError as error:
            raise CalibrationFileError(self.path, "file", f"is not valid TOML ({error})") from None
        return self._decode(document)

    def save(self, calibration: Calibration) -> None:
        """Write it atomically; raises OSError when the directory does not take it."""
        text = encode(self.rig, calibration)
        directory = self.path.parent
        descriptor, temporary = tempfile.mkstemp(
            prefix=f".{self.path.name}.", suffix=".tmp", dir=directory
        )
        try:
            with os.fdopen(descriptor, "w", encoding="utf-8") as file:
                file.write(text)
                file.flush()
                os.fsync(file.fileno())
            os.replace(temporary, self.path)
        except BaseException:
            Path(temporary).unlink(missing_ok=True)
            raise
        directory_fd = os.open(directory, os.O_RDONLY)
        try:  # the rename itself survives a power cut only once the directory is on disk
            os.fsync(directory_fd)
        finally:
            os.close(directory_fd)

    def _decode(self, document: dict[str, object]) -> Calibration:
        for key in document:
            if key not in ("rig", "taken_at", "offsets"):
                raise CalibrationFileError(
                    self.path, key, "unknown field (known: rig, taken_at, offsets)"
                )
        rig = document.get("rig")
        if not isinstance(rig, str):
            raise CalibrationFileError(self.path, "rig", "missing or not a string")
        if rig != self.rig:
            raise CalibrationFileError(
                self.path, "rig", f"is {rig!r}, not this rig {self.rig!r}: another rig's file"
            )
        taken_at = document.get("taken_at")
        if not isinstance(taken_at, str) or not taken_at:
            raise CalibrationFileError(self.path, "taken_at", "missing or not a string")
        table = document.get("offsets")
        if not isinstance(table, dict):
            raise CalibrationFileError(self.path, "offsets", "missing or not a table")
        values: dict[str, float] = {}
        for name in _OFFSETS:
            value = table.get(name)
            if isinstance(value, bool) or not isinstance(value, int | float):
                why = "missing" if value is None else "must be a number"
                raise CalibrationFileError(self.path, f"offsets.{name}", why)
            if not math.isfinite(value):
                raise CalibrationFileError(self.path, f"offsets.{name}", "must be finite")
            values[name] = float(value)
        for name in table:
            if name not in _OFFSETS:
                known = ", ".join(_OFFSETS)
                raise CalibrationFileError(
                    self.path, f"offsets.{name}", f"unknown field (known: {known})"
                )
        return Calibration(CalibrationOffsets(**values), taken_at)


def encode(rig: str, calibration: Calibration) -> str:
    """The file's text: TOML, each offset as the shortest decimal that reads back exactly."""
    offsets = calibration.offsets
    lines = [
        f'# The calibration of rig "{rig}", written by biartic\'s calibrate command.',
        "# Each offset is subtracted from its raw reading (docs/server.md, Calibration).",
        f"rig = {_toml_string(rig)}",
        f"taken_at = {_toml_string(calibration.taken_at)}",
        "",
        "[offsets]",
        *(f"{name} = {getattr(offsets, name)!r}" for name in _OFFSETS),
    ]
    return "\n".join(lines) + "\n"


def _toml_string(text: str) -> str:
    escaped = text.replace("\\", "\\\\").replace('"', '\\"')
    return f'"{escaped}"'
