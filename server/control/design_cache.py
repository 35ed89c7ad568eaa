"""Controller designs kept on disk, so that a server starts without designing anything.

A design (server/control/design.py) takes seconds, and importing python-control and
scipy for it takes seconds more; its result is a few dozen numbers that depend only on
what went in. Each design is one JSON file named by the sha256 of a canonical encoding
of everything it depends on: the design model, the design targets, whatever the caller
adds (the device parameters, the controller kind and options), the software (this
package's version and the source of the design code) and the versions of numpy, scipy
and python-control. Floats are written as their shortest round-trip repr, so a loaded
design equals a fresh one exactly. Files are written atomically (a temporary file, then
a rename); a file that cannot be read or decoded is designed again and rewritten, never
an error. The directory is `$XDG_CACHE_HOME/biartic/designs` (default
`~/.cache/biartic/designs`) unless the caller names one.
Dataflow position: offline, before the loop starts (`server.stack.build_controllers`).
"""

from __future__ import annotations

import dataclasses
import enum
import functools
import hashlib
import importlib.metadata
import json
import math
import os
import tempfile
from collections.abc import Mapping, Sequence
from enum import StrEnum
from pathlib import Path

from server.control.design import DesignTargets, SeaDesign, design_sea_controller
from server.control.sea_model import SeaModel

FORMAT = 1
"""Bumped when the file's layout changes."""
_DESIGN_SOURCES = ("design.py", "sea_model.py", "design_cache.py")
"""The code a stored design stands for; an edit to any of them is a new key."""
_LIBRARIES = ("numpy", "scipy", "control")


class CacheOutcome(StrEnum):
    HIT = "hit"
    """Loaded from its file; nothing designed."""
    MISS = "miss"
    """No file: designed, and written."""
    REPLACED = "replaced"
    """A file that could not be read or decoded: designed again, and rewritten."""


def default_directory() -> Path:
    """$XDG_CACHE_HOME/biartic/designs; ~/.cache when it is unset or relative (XDG)."""
    base = os.environ.get("XDG_CACHE_HOME", "")
    root = Path(base) if base and Path(base).is_absolute() else Path.home() / ".cache"
    return root / "biartic" / "designs"


@functools.cache
def software_version() -> dict[str, str]:
    """What else a design depends on: the design code and the numerical libraries."""
    here = Path(__file__).resolve().parent
    digest = hashlib.sha256()
    for name in _DESIGN_SOURCES:
        digest.update(name.encode())
        digest.update((here / name).read_bytes())
    versions = {"biartic": _version("biartic"), "design_source": digest.hexdigest()}
    versions.update({name: _version(name) for name in _LIBRARIES})
    return versions


def _version(distribution: str) -> str:
    try:
        return importlib.metadata.version(distribution)
    except importlib.metadata.PackageNotFoundError:
        return "unknown"


def canonical(value: object) -> object:
    """A JSON-ready form of a value that says what it is: dataclasses by class and field."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        fields = {f.name: canonical(getattr(value, f.name)) for f in dataclasses.fields(value)}
        return {"type": f"{type(value).__module__}.{type(value).__qualname__}", **fields}
    if isinstance(value, enum.Enum):
        return canonical(value.value)
    if isinstance(value, bool | int | float | str) or value is None:
        return value
    if isinstance(value, complex):
        return [value.real, value.imag]
    if isinstance(value, Mapping):
        return {str(k): canonical(v) for k, v in value.items()}
    if isinstance(value, Sequence):
        return [canonical(v) for v in value]
    raise TypeError(f"no canonical encoding of {type(value).__qualname__}")


def _dumps(value: object) -> str:
    return json.dumps(value, sort_keys=True, separators=(",", ":"))


class DesignCache:
    """Designs by the sha256 of their inputs, one file each, in `directory`."""

    def __init__(self, directory: Path | None = None) -> None:
        self.directory = directory if directory is not None else default_directory()
        self.outcomes: dict[str, CacheOutcome] = {}
        """What happened to each design asked for, by the model's name."""
        self.errors: list[str] = []
        """Files that could not be written (the designs were still used)."""

    def design(
        self, model: SeaModel, targets: DesignTargets, depends_on: Sequence[object] = ()
    ) -> SeaDesign:
        """The design of `model` for `targets`, from its file or designed and stored.

        `depends_on` names what else the caller builds the model from or uses the design
        for (device parameters, controller kind and options): each is part of the key.
        """
        inputs = {
            "format": FORMAT,
            "model": canonical(model),
            "targets": canonical(targets),
            "depends_on": canonical(list(depends_on)),
            "software": software_version(),
        }
        key = _dumps(inputs)
        path = self.directory / f"{hashlib.sha256(key.encode()).hexdigest()}.json"
        stored = self._load(path, key)
        if isinstance(stored, SeaDesign):
            self.outcomes[model.name] = CacheOutcome.HIT
            return stored
        design = design_sea_controller(model, targets)
        self.outcomes[model.name] = stored
        self._store(path, inputs, design)
        return design

    def report(self) -> dict[str, str | list[str]]:
        """Where the designs came from, for the server's design reply."""
        report: dict[str, str | list[str]] = {"directory": str(self.directory)}
        report.update({name: str(outcome) for name, outcome in self.outcomes.items()})
        if self.errors:
            report["errors"] = list(self.errors)
        return report

    def _load(self, path: Path, key: str) -> SeaDesign | CacheOutcome:
        """The stored design, or MISS (no file) or REPLACED (a file not to be trusted)."""
        try:
            text = path.read_text(encoding="utf-8")
        except (FileNotFoundError, NotADirectoryError):
            return CacheOutcome.MISS
        except (OSError, UnicodeDecodeError):
            return CacheOutcome.REPLACED
        try:
            stored = json.loads(text)
            if not isinstance(stored, dict) or _dumps(stored.get("inputs")) != key:
                return CacheOutcome.REPLACED
            return decode_design(stored["design"])
        except (ValueError, TypeError, KeyError, RecursionError):
            return CacheOutcome.REPLACED

    def _store(self, path: Path, inputs: dict[str, object], design: SeaDesign) -> None:
        """Write atomically; a design that would not read back equal is not written."""
        encoded = encode_design(design)
        try:
            survives = decode_design(json.loads(json.dumps(encoded))) == design
        except (ValueError, TypeError):
            survives = False
        if not survives:
            self.errors.append(f"{path.name}: the design does not survive JSON; not stored")
            return
        text = json.dumps({"inputs": inputs, "design": encoded}, sort_keys=True, indent=1)
        temporary: Path | None = None
        try:
            self.directory.mkdir(parents=True, exist_ok=True)
            with tempfile.NamedTemporaryFile(
                "w", encoding="utf-8", dir=self.directory, prefix=".", suffix=".tmp", delete=False
            ) as file:
                temporary = Path(file.name)
                file.write(text)
                file.flush()
                os.fsync(file.fileno())
            temporary.replace(path)
            temporary = None
        except OSError as error:
            self.errors.append(f"{path}: {error}")
        finally:
            if temporary is not None:
                temporary.unlink(missing_ok=True)


def encode_design(design: SeaDesign) -> dict[str, object]:
    """Every field of the design as JSON-ready numbers (poles as [re, im])."""
    encoded = canonical(design)
    assert isinstance(encoded, dict)
    return encoded


def decode_design(value: object) -> SeaDesign:
    """The inverse of `encode_design`; ValueError or TypeError for anything else."""
    d = _mapping(value, "design")
    expected = {"type", *(f.name for f in dataclasses.fields(SeaDesign))}
    if set(d) != expected or d["type"] != _type_name(SeaDesign):
        raise ValueError(f"not a stored SeaDesign: fields {sorted(d)}")
    feedforward_transition = _sequence(d["feedforward_transition"], 2)
    return SeaDesign(
        model=_decode_model(d["model"]),
        period_s=_float(d["period_s"]),
        feedforward_gain=_pair(d["feedforward_gain"]),
        prefilter=_float(d["prefilter"]),
        feedforward_transition=(
            _pair(feedforward_transition[0]),
            _pair(feedforward_transition[1]),
        ),
        feedforward_input_current=_pair(d["feedforward_input_current"]),
        feedforward_input_load=_pair(d["feedforward_input_load"]),
        feedforward_current_limit_A=_float(d["feedforward_current_limit_A"]),
        feedback_gain=_triple(d["feedback_gain"]),
        proportional_gain=_float(d["proportional_gain"]),
        antiwindup_time_constant_s=_float(d["antiwindup_time_constant_s"]),
        current_limit_A=_float(d["current_limit_A"]),
        feedforward_weights=_pair(d["feedforward_weights"]),
        feedback_weights=_triple(d["feedback_weights"]),
        feedforward_bandwidth_Hz=_float(d["feedforward_bandwidth_Hz"]),
        feedback_bandwidth_Hz=_float(d["feedback_bandwidth_Hz"]),
        feedforward_poles_Hz=_poles(d["feedforward_poles_Hz"]),
        feedback_poles_Hz=_poles(d["feedback_poles_Hz"]),
        feedforward_group_delay_s=_float(d["feedforward_group_delay_s"]),
    )


def _decode_model(value: object) -> SeaModel:
    d = _mapping(value, "model")
    expected = {"type", *(f.name for f in dataclasses.fields(SeaModel))}
    if set(d) != expected or d["type"] != _type_name(SeaModel):
        raise ValueError(f"not a stored SeaModel: fields {sorted(d)}")
    return SeaModel(
        name=_str(d["name"]),
        inertia=_float(d["inertia"]),
        damping=_float(d["damping"]),
        current_gain=_float(d["current_gain"]),
        stiffness=_float(d["stiffness"]),
        gear_ratio=_float(d["gear_ratio"]),
        current_limit_A=_float(d["current_limit_A"]),
        output_unit=_str(d["output_unit"]),
    )


def _type_name(cls: type) -> str:
    return f"{cls.__module__}.{cls.__qualname__}"


def _mapping(value: object, what: str) -> dict[str, object]:
    if not isinstance(value, dict):
        raise TypeError(f"{what}: expected an object")
    return {str(k): v for k, v in value.items()}


def _sequence(value: object, length: int | None = None) -> list[object]:
    if not isinstance(value, list) or (length is not None and len(value) != length):
        raise TypeError(f"expected a list of {length if length is not None else 'any'} items")
    return list(value)


def _float(value: object) -> float:
    if isinstance(value, bool) or not isinstance(value, float | int):
        raise TypeError(f"expected a number, got {value!r}")
    number = float(value)
    if not math.isfinite(number):
        raise ValueError(f"expected a finite number, got {value!r}")
    return number


def _str(value: object) -> str:
    if not isinstance(value, str):
        raise TypeError(f"expected a string, got {value!r}")
    return value


def _pair(value: object) -> tuple[float, float]:
    a, b = _sequence(value, 2)
    return _float(a), _float(b)


def _triple(value: object) -> tuple[float, float, float]:
    a, b, c = _sequence(value, 3)
    return _float(a), _float(b), _float(c)


def _poles(value: object) -> tuple[complex, ...]:
    return tuple(complex(*_pair(pole)) for pole in _sequence(value))
