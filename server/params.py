"""The operator parameters: their units, ranges and slew rates, and atomic validation.

The server is the authority on limits: a console's slider range is a convenience, this
module decides. An update is a JSON object of parameter names to numbers; it is checked
as a whole and applied as a whole, or rejected naming every bad field and why. Ranges
are ControlParams' (server.stack), so the offline simulation and the server agree.
Dataflow position: the bus side of the server, before anything reaches the loop.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass

from contract.messages import ParamInfo
from server.stack import CONTROL_PARAM_RANGES, ControlParams


@dataclass(frozen=True, slots=True)
class ParamSpec:
    name: str
    unit: str
    min: float
    max: float
    slew_per_s: float | None
    """Largest change the loop applies per second; None: applied at once."""


PARAM_SPECS: dict[str, ParamSpec] = {
    "kappa": ParamSpec("kappa", "", *CONTROL_PARAM_RANGES["kappa"], slew_per_s=0.5),
    "ankle_stiffness_Nm_per_rad_kg": ParamSpec(
        "ankle_stiffness_Nm_per_rad_kg",
        "Nm/rad/kg",
        *CONTROL_PARAM_RANGES["ankle_stiffness_Nm_per_rad_kg"],
        slew_per_s=2.0,
    ),
    "user_mass_kg": ParamSpec(
        "user_mass_kg", "kg", *CONTROL_PARAM_RANGES["user_mass_kg"], slew_per_s=None
    ),
    "gait_speed_m_s": ParamSpec(
        "gait_speed_m_s", "m/s", *CONTROL_PARAM_RANGES["gait_speed_m_s"], slew_per_s=None
    ),
}
"""kappa moves across its range in 2 s and k_A/m by 2 Nm/rad/kg per second, so a step
of either ramps the torque over hundreds of ticks; mass and speed are set at once (a new
user, a new treadmill speed) and take effect on the reference from the next tick."""


class ParamUpdateError(ValueError):
    """An update rejected as a whole; `problems` maps each bad field to why."""

    def __init__(self, problems: dict[str, str]) -> None:
        super().__init__("; ".join(f"{name}: {why}" for name, why in problems.items()))
        self.problems = problems


def params_as_dict(params: ControlParams) -> dict[str, float]:
    return {name: float(getattr(params, name)) for name in PARAM_SPECS}


def describe(
    params: ControlParams, applied: dict[str, float] | None = None
) -> dict[str, ParamInfo]:
    """Every parameter with value, unit, range (and the applied value where slewed)."""
    out: dict[str, ParamInfo] = {}
    for name, spec in PARAM_SPECS.items():
        value = float(getattr(params, name))
        now = None if applied is None or spec.slew_per_s is None else applied.get(name)
        out[name] = ParamInfo(value=value, unit=spec.unit, min=spec.min, max=spec.max, applied=now)
    return out


def decode_update(payload: bytes) -> dict[str, object]:
    """The JSON object of an update; raises ParamUpdateError for anything else."""
    try:  # the standard parser reads NaN and Infinity, so they are named per field below
        update = json.loads(payload)
    except (ValueError, UnicodeDecodeError) as error:
        raise ParamUpdateError({"payload": f"is not valid JSON ({error})"}) from None
    if not isinstance(update, dict):
        raise ParamUpdateError({"payload": "must be a JSON object of parameter names to numbers"})
    return {str(key): value for key, value in update.items()}


def apply_update(params: ControlParams, update: dict[str, object]) -> ControlParams:
    """The new parameter set, or ParamUpdateError naming every rejected field."""
    problems: dict[str, str] = {}
    changes: dict[str, float] = {}
    for name, value in update.items():
        spec = PARAM_SPECS.get(name)
        if spec is None:
            known = ", ".join(PARAM_SPECS)
            problems[name] = f"is not a parameter (known: {known})"
        elif isinstance(value, bool) or not isinstance(value, int | float):
            problems[name] = f"must be a number, got {type(value).__name__}"
        elif not math.isfinite(value):
            problems[name] = f"must be finite, got {value!r}"
        elif not spec.min <= value <= spec.max:
            unit = f" {spec.unit}" if spec.unit else ""
            problems[name] = f"{value!r} is outside [{spec.min:g}, {spec.max:g}]{unit}"
        else:
            changes[name] = float(value)
    if not update:
        problems["payload"] = "is an empty object; name at least one parameter"
    if problems:
        raise ParamUpdateError(problems)
    values = params_as_dict(params) | changes
    return ControlParams(**values)
