"""A lab's own device parameters: a TOML file that overrides the nominal ones.

`biartic identify` fits the prosthesis and the Bowden actuator from a recording and
writes what it found; a lab may also write the file by hand:

    # Device parameters identified by biartic identify from session.mcap
    [identification]               # where the values came from (optional)
    recording = "session.mcap"
    identified_at = "2026-12-18T12:00:00Z"
    experiments = ["ankle-steps", "bowden-steps", "cable-spring"]

    [ankle]                        # fields of AnkleProsthesisParams
    motor_inertia_kg_m2 = { value = 4.1e-6, standard_error = 3e-8, source = "fitted",
                            experiment = "ankle-steps", nrmse = 0.012 }
    torque_constant_Nm_per_A = 0.0335      # a plain number: a hand-written value

    [bowden]                       # fields of BowdenActuatorParams
    stiffness_quadratic_N_per_m2 = { value = 124000.0, source = "fitted" }

Either device's table may be absent: its parameters stay nominal. Every value is a
finite positive number (an encoder's counts per revolution a whole one); the current
limits and the ankle's end stops are the drives' and the safety gate's limits, not
device properties an identification finds, so a file cannot set them. What the file
changes is what the controllers are designed from and what the sensing believes, never
the simulated plant. Every problem is a `DeviceParamsError` naming the file and the
field. Imports nothing but the standard library and drivers/params.
Dataflow position: start-up, before the controllers are designed.
"""

from __future__ import annotations

import dataclasses
import datetime
import math
import tomllib
import typing
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from drivers.params.ankle_prosthesis import AnkleProsthesisParams
from drivers.params.bowden_actuator import BowdenActuatorParams

_LIMITS = {
    "ankle": ("current_limit_A", "ankle_min_rad", "ankle_max_rad"),
    "bowden": ("current_limit_A",),
}
"""Fields a file may not set: limits of the drives and the safety gate."""
_DEVICES: dict[str, type[AnkleProsthesisParams] | type[BowdenActuatorParams]] = {
    "ankle": AnkleProsthesisParams,
    "bowden": BowdenActuatorParams,
}
_VALUE_KEYS = ("value", "standard_error", "source", "experiment", "nrmse")
_IDENTIFICATION_KEYS = ("recording", "identified_at", "experiments")
_TABLES = ("identification", *_DEVICES)


def _settable(device: str) -> dict[str, type]:
    """The fields of a device a file may set, with their types (float or int)."""
    cls = _DEVICES[device]
    hints = typing.get_type_hints(cls)
    return {
        f.name: hints[f.name]
        for f in dataclasses.fields(cls)
        if f.name not in _LIMITS[device] and hints[f.name] in (float, int)
    }


FIELDS: dict[str, dict[str, type]] = {device: _settable(device) for device in _DEVICES}
"""Per table, the fields a file may set and whether each is a float or a whole number."""


class DeviceParamsError(ValueError):
    """A device-parameter file that cannot be used; the message names file and field."""

    def __init__(self, path: Path, field: str, problem: str) -> None:
        super().__init__(f"{path}: {field}: {problem}")
        self.path = path
        self.field = field
        self.problem = problem


@dataclass(frozen=True, slots=True)
class DeviceParamValue:
    """One overridden parameter and what the file says of where it came from."""

    value: float
    standard_error: float | None = None
    source: str = ""
    """e.g. "fitted", "data sheet"; empty for a plain number."""
    experiment: str = ""
    nrmse: float | None = None
    """Normalised RMS error of the fit it came from."""


@dataclass(frozen=True, slots=True)
class DeviceParams:
    """The overrides of one file per device, or none at all (the nominal parameters)."""

    path: Path | None = None
    """The file they came from; None: no file."""
    ankle: Mapping[str, DeviceParamValue] = field(default_factory=dict)
    bowden: Mapping[str, DeviceParamValue] = field(default_factory=dict)
    identification: Mapping[str, str | tuple[str, ...]] = field(default_factory=dict)
    """The file's `[identification]`: recording, identified_at, experiments."""

    def apply(
        self, ankle: AnkleProsthesisParams, bowden: BowdenActuatorParams
    ) -> tuple[AnkleProsthesisParams, BowdenActuatorParams]:
        """The given parameters with this file's values in place of theirs."""
        return (
            dataclasses.replace(ankle, **_values("ankle", self.ankle)),
            dataclasses.replace(bowden, **_values("bowden", self.bowden)),
        )

    @property
    def overridden(self) -> list[str]:
        """`table.field` of every value the file sets, in file order per table."""
        return [f"ankle.{name}" for name in self.ankle] + [f"bowden.{name}" for name in self.bowden]

    def describe(self) -> str:
        """One line for the status and a recording's metadata: the file and what it sets,
        or "defaults" without a file."""
        if self.path is None:
            return "defaults"
        text = f"{self.path}: {', '.join(self.overridden) or 'nothing overridden'}"
        at = self.identification.get("identified_at", "")
        recording = self.identification.get("recording", "")
        if at or recording:
            when = f" {at}" if at else ""
            where = f" from {recording}" if recording else ""
            text += f" (identified{when}{where})"
        return text

    def to_dict(self) -> dict[str, object]:
        """JSON-ready: the file (None: defaults), each overridden `table.field` with its
        value, and the file's `[identification]`."""
        values = {
            **{f"ankle.{k}": v for k, v in _values("ankle", self.ankle).items()},
            **{f"bowden.{k}": v for k, v in _values("bowden", self.bowden).items()},
        }
        return {
            "file": None if self.path is None else str(self.path),
            "overridden": values,
            "identification": {
                key: list(value) if isinstance(value, tuple) else value
                for key, value in self.identification.items()
            },
        }


def _values(device: str, overrides: Mapping[str, DeviceParamValue]) -> dict[str, Any]:
    """Field name -> value, as `dataclasses.replace` takes them (Any: names checked on
    load, a whole number as int)."""
    kinds = FIELDS[device]
    return {name: int(v.value) if kinds[name] is int else v.value for name, v in overrides.items()}


def load_device_params(path: Path | None) -> DeviceParams:
    """The overrides in a file; None: no file, the nominal parameters. Raises
    DeviceParamsError naming the file and the field for anything wrong with it."""
    if path is None:
        return DeviceParams()
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as error:
        raise DeviceParamsError(path, "file", error.strerror or str(error)) from None
    except UnicodeDecodeError as error:
        raise DeviceParamsError(path, "file", f"is not valid TOML ({error})") from None
    try:
        document = tomllib.loads(text)
    except tomllib.TOMLDecodeError as error:
        raise DeviceParamsError(path, "file", f"is not valid TOML ({error})") from None
    for table, body in document.items():
        if table not in _TABLES:
            raise DeviceParamsError(path, table, f"unknown table (known: {', '.join(_TABLES)})")
        if not isinstance(body, dict):
            raise DeviceParamsError(path, table, f"must be a table, e.g. [{table}]")
    return DeviceParams(
        path=path,
        ankle=_device(path, "ankle", document.get("ankle", {})),
        bowden=_device(path, "bowden", document.get("bowden", {})),
        identification=_identification(path, document.get("identification", {})),
    )


def _device(path: Path, device: str, table: dict[str, object]) -> dict[str, DeviceParamValue]:
    known = FIELDS[device]
    values: dict[str, DeviceParamValue] = {}
    for name, entry in table.items():
        where = f"{device}.{name}"
        if name in _LIMITS[device]:
            raise DeviceParamsError(
                path, where, "is a limit of the drive and the safety gate, not set by this file"
            )
        if name not in known:
            raise DeviceParamsError(path, where, f"unknown field (known: {', '.join(known)})")
        parameter = _entry(path, where, entry)
        if known[name] is int and not float(parameter.value).is_integer():
            raise DeviceParamsError(
                path, where, f"{parameter.value!r} is not a whole number of counts"
            )
        values[name] = parameter
    return values


def _entry(path: Path, where: str, entry: object) -> DeviceParamValue:
    """A plain number, or an inline table with at least `value`."""
    if not isinstance(entry, dict):
        return DeviceParamValue(_positive(path, where, entry))
    for key in entry:
        if key not in _VALUE_KEYS:
            raise DeviceParamsError(
                path, f"{where}.{key}", f"unknown key (known: {', '.join(_VALUE_KEYS)})"
            )
    if "value" not in entry:
        raise DeviceParamsError(path, where, "an inline table needs a value, e.g. { value = 1.0 }")
    return DeviceParamValue(
        value=_positive(path, f"{where}.value", entry["value"]),
        standard_error=_optional_number(path, f"{where}.standard_error", entry),
        source=_string(path, f"{where}.source", entry.get("source", "")),
        experiment=_string(path, f"{where}.experiment", entry.get("experiment", "")),
        nrmse=_optional_number(path, f"{where}.nrmse", entry),
    )


def _number(path: Path, where: str, value: object) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise DeviceParamsError(path, where, f"{value!r} is not a number")
    number = float(value)
    if not math.isfinite(number):
        raise DeviceParamsError(path, where, f"{value!r} is not a finite number")
    return number


def _positive(path: Path, where: str, value: object) -> float:
    number = _number(path, where, value)
    if number <= 0.0:
        raise DeviceParamsError(path, where, f"{value!r} is not positive")
    return number


def _optional_number(path: Path, where: str, entry: dict[str, object]) -> float | None:
    """A non-negative number under the key `where` ends with, or None when absent."""
    key = where.rsplit(".", 1)[1]
    if key not in entry:
        return None
    number = _number(path, where, entry[key])
    if number < 0.0:
        raise DeviceParamsError(path, where, f"{entry[key]!r} is negative")
    return number


def _string(path: Path, where: str, value: object) -> str:
    if not isinstance(value, str):
        raise DeviceParamsError(path, where, f"{value!r} is not a string")
    return value


def _identification(path: Path, table: dict[str, object]) -> dict[str, str | tuple[str, ...]]:
    out: dict[str, str | tuple[str, ...]] = {}
    for key, value in table.items():
        where = f"identification.{key}"
        if key not in _IDENTIFICATION_KEYS:
            raise DeviceParamsError(
                path, where, f"unknown field (known: {', '.join(_IDENTIFICATION_KEYS)})"
            )
        if key == "experiments":
            if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
                raise DeviceParamsError(path, where, "must be a list of strings")
            out[key] = tuple(value)
        elif isinstance(value, datetime.date):  # an unquoted TOML date-time
            out[key] = value.isoformat()
        else:
            out[key] = _string(path, where, value)
    return out
