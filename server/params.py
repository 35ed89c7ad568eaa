"""The operator parameters, declared once: name, unit, range, default, slew rate, display.

`PARAM_TABLE` is the one table: `ControlParams` takes its defaults and its checks from
it, the server validates every set against a rig's table (`RigSpec.param_table`, the
nominal one unless a lab narrows it) and describes the parameters with it on the bus
(`ParamInfo`), `biartic simulate` checks its arguments with it, and the console builds
its controls from what the server describes. The server is the authority on limits: a
console's slider range is a convenience, this module decides. An update is a JSON object
of parameter names to numbers; it is checked as a whole and applied as a whole, or
rejected naming every bad field and why.
Dataflow position: the bus side of the server, before anything reaches the loop.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import TypeVar

from contract.messages import ParamInfo
from contract.requests import ParamsRequest, RequestError, decode_params

WIDGETS = ("slider", "number")
"""How a console shows a parameter: a slider over [min, max], or a typed number that
the page does not clamp (the server says what is wrong with it)."""


@dataclass(frozen=True, slots=True)
class ParamSpec:
    """One operator parameter: what the server enforces and what a console draws."""

    name: str
    unit: str
    min: float
    max: float
    default: float
    slew_per_s: float | None
    """Largest change the loop applies per second; None: applied at once."""
    label: str
    """The console's name for it, with its unit."""
    step: float
    """The console control's step."""
    widget: str = "slider"
    """One of WIDGETS."""

    def __post_init__(self) -> None:
        numbers = (self.min, self.max, self.default, self.step)
        if not all(math.isfinite(number) for number in numbers):
            raise ValueError(f"parameter {self.name}: min, max, default and step must be finite")
        if not self.min <= self.default <= self.max:
            raise ValueError(
                f"parameter {self.name}: default {self.default:g} is outside "
                f"[{self.min:g}, {self.max:g}]"
            )
        if self.step <= 0.0 or (self.slew_per_s is not None and not self.slew_per_s > 0.0):
            raise ValueError(f"parameter {self.name}: step and slew_per_s must be positive")
        if self.widget not in WIDGETS:
            raise ValueError(
                f"parameter {self.name}: widget {self.widget!r} is not one of {WIDGETS}"
            )

    def problem(self, value: object) -> str:
        """Why `value` cannot be set; empty when it can."""
        if isinstance(value, bool) or not isinstance(value, int | float):
            return f"must be a number, got {type(value).__name__}"
        if not math.isfinite(value):
            return f"must be finite, got {value!r}"
        if not self.min <= value <= self.max:
            unit = f" {self.unit}" if self.unit else ""
            return f"{value!r} is outside [{self.min:g}, {self.max:g}]{unit}"
        return ""


@dataclass(frozen=True, slots=True)
class ParamTable:
    """Every operator parameter of a rig, in the order a console shows them; picklable."""

    specs: tuple[ParamSpec, ...]

    def __post_init__(self) -> None:
        names = [spec.name for spec in self.specs]
        if len(set(names)) != len(names):
            raise ValueError(f"parameter table: a name appears twice in {names}")

    @property
    def by_name(self) -> Mapping[str, ParamSpec]:
        return {spec.name: spec for spec in self.specs}

    def __getitem__(self, name: str) -> ParamSpec:
        return self.by_name[name]

    def narrowing_problems(self, base: ParamTable) -> dict[str, str]:
        """Where this table is not `base` narrowed: other names, or a range beyond base's.

        A rig may allow less than the controllers accept (`PARAM_TABLE`), never more.
        """
        mine, theirs = self.by_name, base.by_name
        problems = dict.fromkeys(mine.keys() - theirs, "is not a parameter of the controllers")
        problems |= dict.fromkeys(theirs.keys() - mine, "is missing from the table")
        for name in mine.keys() & theirs:
            spec, outer = mine[name], theirs[name]
            if spec.min < outer.min or spec.max > outer.max:
                problems[name] = (
                    f"[{spec.min:g}, {spec.max:g}] reaches beyond the controllers' "
                    f"[{outer.min:g}, {outer.max:g}]"
                )
        return problems

    def defaults(self) -> ControlParams:
        return ControlParams(**{spec.name: spec.default for spec in self.specs})


PARAM_TABLE = ParamTable(
    (
        ParamSpec("kappa", "", 0.0, 1.0, 0.3, slew_per_s=0.5, label="Allocation κ", step=0.01),
        ParamSpec(
            "ankle_stiffness_Nm_per_rad_kg",
            "Nm/rad/kg",
            0.0,
            10.0,
            4.0,
            slew_per_s=2.0,
            label="Ankle stiffness k_A [Nm/rad/kg]",
            step=0.1,
        ),
        ParamSpec(
            "gait_speed_m_s",
            "m/s",
            0.3,
            2.0,
            1.0,
            slew_per_s=None,
            label="Gait speed [m/s]",
            step=0.05,
        ),
        ParamSpec(
            "user_mass_kg",
            "kg",
            30.0,
            200.0,
            85.0,
            slew_per_s=None,
            label="User mass [kg]",
            step=0.5,
            widget="number",
        ),
    )
)
"""The controllers' parameters and the ranges they accept. kappa (eq. 25-26) moves
across its range in 2 s and k_A/m (eq. 24; the paper used 4, Rouse et al. 2014: 1.5-6.5)
by 2 Nm/rad/kg per second, so a step of either ramps the torque over hundreds of ticks;
mass and speed are set at once (a new user, a new treadmill speed) and take effect on the
reference from the next tick. The mass is typed, not slid: its range is wide and its
value exact."""

PARAM_SPECS: Mapping[str, ParamSpec] = PARAM_TABLE.by_name
"""PARAM_TABLE by name."""


@dataclass(frozen=True, slots=True)
class ControlParams:
    """The parameters an operator tunes, within PARAM_TABLE's ranges; the server validates
    them against the rig's table."""

    kappa: float = PARAM_SPECS["kappa"].default
    """Share of plantarflexion torque given to the Bowden cable, eq. (25)-(26)."""
    ankle_stiffness_Nm_per_rad_kg: float = PARAM_SPECS["ankle_stiffness_Nm_per_rad_kg"].default
    """k_A / m_user of eq. (24)."""
    user_mass_kg: float = PARAM_SPECS["user_mass_kg"].default
    gait_speed_m_s: float = PARAM_SPECS["gait_speed_m_s"].default
    """Selects the normative curves and the nominal stride time."""

    def __post_init__(self) -> None:
        for spec in PARAM_TABLE.specs:
            value = getattr(self, spec.name)
            problem = spec.problem(value)
            if problem:
                raise ValueError(f"{spec.name}={value!r}: {problem}")


P = TypeVar("P")
"""A rig type's parameter set: a frozen dataclass whose fields are its table's names."""


class ParamUpdateError(ValueError):
    """An update rejected as a whole; `problems` maps each bad field to why."""

    def __init__(self, problems: dict[str, str]) -> None:
        super().__init__("; ".join(f"{name}: {why}" for name, why in problems.items()))
        self.problems = problems


def params_as_dict(params: object, table: ParamTable = PARAM_TABLE) -> dict[str, float]:
    """A rig type's parameter set (a dataclass of the table's names) by name."""
    return {spec.name: float(getattr(params, spec.name)) for spec in table.specs}


def describe(
    params: object,
    applied: dict[str, float] | None = None,
    table: ParamTable = PARAM_TABLE,
) -> dict[str, ParamInfo]:
    """Every parameter with its value and its table entry (and the applied value where
    slewed), in the table's order."""
    out: dict[str, ParamInfo] = {}
    for spec in table.specs:
        now = None if applied is None or spec.slew_per_s is None else applied.get(spec.name)
        out[spec.name] = ParamInfo(
            value=float(getattr(params, spec.name)),
            unit=spec.unit,
            min=spec.min,
            max=spec.max,
            applied=now,
            label=spec.label,
            step=spec.step,
            default=spec.default,
            slew_per_s=spec.slew_per_s,
            widget=spec.widget,
        )
    return out


def decode_update(payload: bytes) -> ParamsRequest:
    """The update a payload declares (contract.requests); ParamUpdateError naming each
    field that is not a number, or the payload that is not an object of them."""
    try:
        return decode_params(payload)
    except RequestError as error:
        raise ParamUpdateError(error.problems) from None


def apply_update(params: P, update: Mapping[str, object], table: ParamTable = PARAM_TABLE) -> P:
    """The new parameter set (of the rig type's own dataclass), or ParamUpdateError naming
    every rejected field."""
    problems: dict[str, str] = {}
    changes: dict[str, float] = {}
    specs = table.by_name
    for name, value in update.items():
        spec = specs.get(name)
        if spec is None:
            problems[name] = f"is not a parameter (known: {', '.join(specs)})"
        elif isinstance(value, int | float) and not spec.problem(value):
            changes[name] = float(value)
        else:
            problems[name] = spec.problem(value)
    if not update:
        problems["payload"] = "is an empty object; name at least one parameter"
    if problems:
        raise ParamUpdateError(problems)
    return dataclasses.replace(params, **changes)  # type: ignore[type-var]


def check_params(params: object, table: ParamTable) -> None:
    """Raise ParamUpdateError if a value is outside the rig's table (its start values)."""
    problems = {
        spec.name: problem
        for spec in table.specs
        if (problem := spec.problem(getattr(params, spec.name)))
    }
    if problems:
        raise ParamUpdateError(problems)
