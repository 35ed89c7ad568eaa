"""Ankle reference curves alpha_H and M_H/m: the normative ones, or a lab's own from CSV.

Normative curves feed the reference generator (eq. 24 of Zeiss et al. 2020) and the simulated
wearer; this module gives the generator only the two curves it needs, on a uniform phase grid.
A lab that has its own recordings (a patient's sound side, another data set) supplies them as a
CSV, which is checked line by line so that a bad file fails here, not mid-walk.
"""

# Unit suffixes such as _Nm_per_kg keep their SI capitals (house style).

from __future__ import annotations

import csv
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from server.normative.curves import ankle_series, check_samples, check_speed, held_ankle_speed_m_s
from server.normative.fourier import PhaseBasis

MIN_ROWS = 20
MAX_PHASE_GAP = 0.1
"""Largest phase step (including the wrap from the last row to the first) a CSV may leave;
interpolating across more than a tenth of the stride would invent the curve."""

MAX_ABS_ANKLE_ANGLE_RAD = math.pi / 2
"""No ankle moves 90 degrees from neutral; larger values in ankle_angle_rad are degrees."""

_PHASE_COLUMNS = {"gait_phase": 1.0, "gait_cycle_pct": 100.0}  # column -> value of one stride
_ANGLE_COLUMNS = {"ankle_angle_rad": 1.0, "ankle_angle_deg": 180.0 / math.pi}  # -> units per rad
_MOMENT_COLUMN = "ankle_moment_Nm_per_kg"


class ReferenceCurveError(ValueError):
    """A reference curve CSV that cannot be used; the message names file, line or column."""


@dataclass(frozen=True, slots=True)
class AnkleReferenceCurves:
    """Only what the reference generator needs: alpha_H and M_H/m over a uniform phase grid."""

    ankle_angle_rad: NDArray[np.float64]  # alpha_H, dorsiflexion positive
    ankle_moment_Nm_per_kg: NDArray[np.float64]  # M_H / user mass, plantarflexion positive
    source: str  # e.g. "Moore et al. 2015 fit at 1.00 m/s" or the CSV path


def ankle_reference(speed_m_s: float, samples: int = 1000) -> AnkleReferenceCurves:
    """Moore et al. 2015 ankle curves at speed_m_s on phase_k = k / samples.

    Interpolated linearly between 0.8, 1.2 and 1.6 m/s; outside that range the nearest
    curve is held and the source says so. Raises ValueError like normative_curves.
    """
    speed = check_speed(speed_m_s)
    check_samples(samples)
    angle, moment = ankle_series(speed)
    basis = PhaseBasis.uniform(samples, max(angle.harmonics, moment.harmonics))
    source = f"Moore et al. 2015 fit at {speed:.2f} m/s"
    held = held_ankle_speed_m_s(speed)
    if held != speed:
        source += f" (held at its {held:.2f} m/s curve)"
    return AnkleReferenceCurves(
        _readonly(basis.evaluate(angle)), _readonly(basis.evaluate(moment)), source
    )


def load_reference_csv(path: Path, samples: int = 1000) -> AnkleReferenceCurves:
    """A lab's own ankle reference, resampled to phase_k = k / samples.

    The CSV needs a header with ``gait_phase`` (0..1) or ``gait_cycle_pct`` (0..100),
    ``ankle_angle_rad`` or ``ankle_angle_deg``, and ``ankle_moment_Nm_per_kg``; other columns
    are ignored. Phase 0 is heel strike. At least 20 rows, phases strictly increasing within
    one stride and no gap wider than a tenth of it. A row at phase 1 repeats phase 0 and is
    dropped. Between rows the curves are interpolated linearly, wrapping from the last row to
    the first.
    """
    check_samples(samples)
    phase, angle_rad, moment = _read_columns(Path(path))
    grid = np.arange(samples, dtype=np.float64) / samples
    return AnkleReferenceCurves(
        _readonly(np.interp(grid, phase, angle_rad, period=1.0)),
        _readonly(np.interp(grid, phase, moment, period=1.0)),
        str(path),
    )


def _read_columns(
    path: Path,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    rows = _read_rows(path)
    if not rows:
        raise ReferenceCurveError(f"{path}: empty file, expected a header row")
    (header_line, header), data = rows[0], rows[1:]
    names = [name.strip() for name in header]
    phase_name = _pick_column(path, names, _PHASE_COLUMNS)
    angle_name = _pick_column(path, names, _ANGLE_COLUMNS)
    moment_name = _pick_column(path, names, {_MOMENT_COLUMN: 1.0})
    columns = [names.index(name) for name in (phase_name, angle_name, moment_name)]
    if len(data) < MIN_ROWS:
        msg = f"{path}: {len(data)} data rows below the header, need at least {MIN_ROWS}"
        raise ReferenceCurveError(msg)
    values = np.empty((len(data), len(columns)))
    for i, (line, row) in enumerate(data):
        if len(row) != len(names):
            msg = (
                f"{path}: line {line} has {len(row)} fields, "
                f"the header on line {header_line} has {len(names)}"
            )
            raise ReferenceCurveError(msg)
        for j, column in enumerate(columns):
            values[i, j] = _number(path, line, names[column], row[column])
    lines = [line for line, _ in data]
    phase = values[:, 0] / _PHASE_COLUMNS[phase_name]
    _check_phase(path, phase_name, _PHASE_COLUMNS[phase_name], lines, phase)
    angle_rad = values[:, 1] / _ANGLE_COLUMNS[angle_name]
    largest_rad = float(np.max(np.abs(angle_rad)))
    if angle_name == "ankle_angle_rad" and largest_rad > MAX_ABS_ANKLE_ANGLE_RAD:
        msg = (
            f"{path}: column 'ankle_angle_rad' reaches {largest_rad:.3g} rad; values this "
            "large look like degrees, name the column 'ankle_angle_deg'"
        )
        raise ReferenceCurveError(msg)
    # A row at phase 1 is heel strike again; np.interp(period=1) wants each phase once.
    keep = slice(None, -1) if phase[-1] - phase[0] >= 1.0 else slice(None)
    return phase[keep], angle_rad[keep], values[keep, 2]


def _read_rows(path: Path) -> list[tuple[int, list[str]]]:
    """Non-blank rows, each with the file line it ends on, for messages."""
    try:
        with path.open(newline="", encoding="utf-8-sig") as file:
            reader = csv.reader(file)
            return [(reader.line_num, row) for row in reader if any(c.strip() for c in row)]
    except OSError as error:
        msg = f"{path}: cannot read the reference curve file ({error.strerror or error})"
        raise ReferenceCurveError(msg) from error
    except (csv.Error, UnicodeDecodeError) as error:
        raise ReferenceCurveError(f"{path}: not a readable CSV file ({error})") from error


def _pick_column(path: Path, names: Sequence[str], choices: dict[str, float]) -> str:
    found = [name for name in choices if name in names]
    options = " or ".join(f"'{name}'" for name in choices)
    if len(found) != 1:
        problem = "missing column" if not found else "give only one of the columns"
        msg = f"{path}: {problem} {options} in the header; it has {', '.join(names)}"
        raise ReferenceCurveError(msg)
    return found[0]


def _number(path: Path, line: int, column: str, text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        msg = f"{path}: line {line}, column '{column}': {text.strip()!r} is not a number"
        raise ReferenceCurveError(msg) from None
    if not math.isfinite(value):
        msg = f"{path}: line {line}, column '{column}': {text.strip()!r} is not a finite number"
        raise ReferenceCurveError(msg)
    return value


def _check_phase(
    path: Path, column: str, stride: float, lines: Sequence[int], phase: NDArray[np.float64]
) -> None:
    for i, (line, value) in enumerate(zip(lines, phase, strict=True)):
        where = f"{path}: line {line}, column '{column}'"
        if not 0.0 <= value <= 1.0:
            msg = f"{where}: {value * stride:g} is outside [0, {stride:g}]"
            raise ReferenceCurveError(msg)
        if i > 0 and value <= phase[i - 1]:
            msg = f"{where}: {value * stride:g} does not increase from {phase[i - 1] * stride:g}"
            raise ReferenceCurveError(msg)
    gaps = np.diff(np.append(phase, phase[0] + 1.0))
    widest = int(np.argmax(gaps))
    if gaps[widest] > MAX_PHASE_GAP + 1e-9:
        msg = (
            f"{path}: column '{column}': a gap of {gaps[widest]:.3g} of the stride after line "
            f"{lines[widest]}; rows must cover the stride with gaps of at most {MAX_PHASE_GAP}"
        )
        raise ReferenceCurveError(msg)


def _readonly(values: NDArray[np.float64]) -> NDArray[np.float64]:
    values.flags.writeable = False
    return values
