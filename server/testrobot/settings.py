"""The hip test robot's own settings: the `[testrobot]` section of a RIG.toml.

Which prosthesis the robot carries, its safety limits (tracking error, ground force,
stale readings), how it stops, and the simulated robot's seed. `from_toml` decodes the
section and fails naming the field; anything it does not know is an error, so a typo
cannot silently fall back to a default.
Dataflow position: start-up; `RigSpec.rig_settings` carries it to `RobotLoop`.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

PROSTHESES = ("none", "biarticular")
"""What `prosthesis` may name: the robot's passive knee, or the biarticular prosthesis
(server/testrobot/prosthesis_body.py)."""


class TestRobotSettingsError(ValueError):
    """A bad `[testrobot]` value; the message names the field."""

    __test__ = False

    def __init__(self, field: str, problem: str) -> None:
        super().__init__(f"[testrobot] {field}: {problem}")
        self.field = field
        self.problem = problem


@dataclass(frozen=True, slots=True)
class TestRobotSettings:
    """The robot's settings; the defaults are the development rig's (chosen)."""

    __test__ = False

    prosthesis: str = "none"
    """What the robot swings: "none" its passive knee (Richter et al.), "biarticular"
    the biarticular prosthesis (Zeiss et al. 2020) with its own controllers."""
    tracking_error_limit_m: float = 0.025
    """|q1_d - q1| beyond which running faults (TRACKING_ERROR): 100 times the 0.24 mm
    RMSE of docs/testrobot.md, half the hip's excursion."""
    tracking_error_limit_rad: float = 0.2
    """|q2_d - q2| beyond which running faults: 11 deg, 90 times the thigh's RMSE."""
    ground_force_limit_N: float = 1000.0
    """The load cell's reading (tared) beyond which homing, running or stopping faults
    (GROUND_FORCE_LIMIT): twice the paper's 450 N peak."""
    stale_after_s: float = 0.005
    """A reading older than this while the robot moves faults (STALE_SENSOR), as the
    bypass rig's `SafetyLimits.stale_after_s`."""
    stance_threshold_N: float = 20.0
    """The tared load cell above this is stance: 13 times its noise."""
    stop_move_s: float = 1.0
    """How long stopping takes the leg from where it walks to the hanging rest pose."""
    seed: int = 1
    """The simulated robot's: its encoders' power-up edges and its load cell's noise."""

    def __post_init__(self) -> None:
        if self.prosthesis not in PROSTHESES:
            raise TestRobotSettingsError(
                "prosthesis", f"{self.prosthesis!r} is not one of {', '.join(PROSTHESES)}"
            )
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if f.name in ("prosthesis", "seed"):
                continue
            if not (math.isfinite(value) and value > 0.0):
                raise TestRobotSettingsError(f.name, f"must be a positive number, got {value!r}")
        if self.seed < 0:
            raise TestRobotSettingsError("seed", f"must be a non-negative integer, got {self.seed}")

    @classmethod
    def from_toml(cls, section: Mapping[str, Any]) -> TestRobotSettings:
        """The settings of a `[testrobot]` table; TestRobotSettingsError naming the first
        unknown key or bad value."""
        fields = {f.name: f for f in dataclasses.fields(cls)}
        values: dict[str, Any] = {}
        for name, value in section.items():
            if name not in fields:
                raise TestRobotSettingsError(
                    name, f"is not a setting of the test robot (known: {', '.join(fields)})"
                )
            values[name] = _typed(name, value)
        return cls(**values)


def _typed(name: str, value: object) -> object:
    if name == "prosthesis":
        if not isinstance(value, str):
            raise TestRobotSettingsError(name, f"must be a string, got {type(value).__name__}")
        return value
    if name == "seed":
        if isinstance(value, bool) or not isinstance(value, int):
            raise TestRobotSettingsError(name, f"must be an integer, got {type(value).__name__}")
        return value
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise TestRobotSettingsError(name, f"must be a number, got {type(value).__name__}")
    return float(value)
