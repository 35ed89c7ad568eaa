"""The hip test robot's operator parameters, declared once, and their changes off the loop.

`ROBOT_PARAM_TABLE` is to the test robot what server/params.py's `PARAM_TABLE` is to the
bypass rig: ranges, defaults, slew rates and the console's controls; `RobotParams` the
frozen set of its names. The operator walks the robot at a gait speed (the normative
range), biases the carriage's reference down (the paper's manual bias, sec. 6), asks for
a landing force peak (0: in the air) and sets the treadmill's speed.
Dataflow position: the bus side of the server, before anything reaches the loop.
"""

from __future__ import annotations

from dataclasses import dataclass

from drivers.backends import TestRobotParams
from server.normative import SUPPORTED_SPEED_RANGE_M_S
from server.params import ParamSpec, ParamTable
from server.testrobot.references import RobotReferences

ROBOT_PARAM_TABLE = ParamTable(
    (
        ParamSpec(
            "gait_speed_m_s",
            "m/s",
            SUPPORTED_SPEED_RANGE_M_S[0],
            SUPPORTED_SPEED_RANGE_M_S[1],
            1.0,
            slew_per_s=None,
            label="Gait speed [m/s]",
            step=0.05,
        ),
        ParamSpec(
            "vertical_bias_m",
            "m",
            -0.05,
            0.15,
            0.0,
            slew_per_s=0.02,
            label="Vertical bias, down [m]",
            step=0.001,
        ),
        ParamSpec(
            "force_peak_N",
            "N",
            0.0,
            800.0,
            0.0,
            slew_per_s=None,
            label="Landing force peak [N]",
            step=10.0,
        ),
        ParamSpec(
            "treadmill_speed_m_s",
            "m/s",
            0.0,
            SUPPORTED_SPEED_RANGE_M_S[1],
            1.0,
            slew_per_s=None,
            label="Treadmill speed [m/s]",
            step=0.05,
        ),
    )
)
"""The robot's parameters. The gait speed picks the references (a new stride from the
phase it is at); the bias moves the carriage's reference at 20 mm/s at most, as the
landing operator's own bias does (server/testrobot/simulate.py), so a typed value does
not jerk the stage; the landing target and the belt's speed take effect at once (the
landing moves its bias stride by stride, the treadmill ramps by itself). 150 mm of bias
presses the hanging leg 50 mm into the belt, far past the ground force limit; the peak
stays below the default limit of 1000 N."""

_SPECS = ROBOT_PARAM_TABLE.by_name


@dataclass(frozen=True, slots=True)
class RobotParams:
    """The parameters an operator sets on the test robot, within ROBOT_PARAM_TABLE's ranges."""

    gait_speed_m_s: float = _SPECS["gait_speed_m_s"].default
    """Selects the normative curves the references come from (server.normative)."""
    vertical_bias_m: float = _SPECS["vertical_bias_m"].default
    """The operator's bias on q1_d, down positive (z0 points down), slewed."""
    force_peak_N: float = _SPECS["force_peak_N"].default
    """The landing target: 0 stays in the air; above, the landing lowers its own bias
    stride by stride until the load cell's peak per stride reaches it."""
    treadmill_speed_m_s: float = _SPECS["treadmill_speed_m_s"].default
    """V_H of eq. (17)-(18): the belt's commanded speed."""

    def __post_init__(self) -> None:
        for spec in ROBOT_PARAM_TABLE.specs:
            value = getattr(self, spec.name)
            problem = spec.problem(value)
            if problem:
                raise ValueError(f"{spec.name}={value!r}: {problem}")


@dataclass(frozen=True, slots=True)
class RobotParamChange:
    """A validated parameter set from the bus side, with what it needs precomputed."""

    params: RobotParams
    who: str
    references: RobotReferences | None = None
    """The references at the new gait speed, when it changed."""


def prepare_robot_change(current: RobotParams, new: RobotParams, who: str) -> RobotParamChange:
    """Build the new speed's references off the loop (they take milliseconds)."""
    if new.gait_speed_m_s == current.gait_speed_m_s:
        return RobotParamChange(new, who)
    return RobotParamChange(new, who, RobotReferences(new.gait_speed_m_s, TestRobotParams()))
