"""The hip test robot's operator parameters, declared once, and their changes off the loop.

`ROBOT_PARAM_TABLE` is to the test robot what server/params.py's `PARAM_TABLE` is to the
bypass rig: ranges, defaults, slew rates and the console's controls; `RobotParams` the
frozen set of its names. The operator walks the robot at a gait speed (the normative
range), biases the carriage's reference down (the paper's manual bias, sec. 6), asks for
a landing force peak (0: in the air) and sets the treadmill's speed.
With the biarticular prosthesis on the robot (`[testrobot] prosthesis = "biarticular"`)
the table is `PROSTHESIS_PARAM_TABLE` (`robot_param_table`): the robot's, its landing
force peak kept on the belt (300 N and up, as offline), and the prosthesis's kappa and
k_A with the bypass rig's ranges and slew rates (server/params.py's `PARAM_TABLE`).
Dataflow position: the bus side of the server, before anything reaches the loop.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from drivers.backends import ProsthesisOnRobotParams, TestRobotParams
from server.normative import SUPPORTED_SPEED_RANGE_M_S, ankle_reference
from server.params import PARAM_SPECS, ParamSpec, ParamTable
from server.reference import ReferenceTable
from server.testrobot.foot_trajectory import FootGeometry
from server.testrobot.prosthesis_body import footed_references
from server.testrobot.references import RobotReferences
from server.testrobot.settings import TestRobotSettings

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

PROSTHESIS_FORCE_PEAK_MIN_N = 300.0
"""The lowest landing target with the prosthesis: the prosthesis walks on the belt (its
reference's user mass is the peak's weight, eq. 24: 300 N is the bypass rig's lightest
user, 30 kg), as `biartic simulate --prosthesis biarticular` has it."""

PROSTHESIS_PARAM_TABLE = ParamTable(
    (
        *(
            dataclasses.replace(
                spec,
                min=PROSTHESIS_FORCE_PEAK_MIN_N,
                default=450.0,
                label="Landing force peak (user weight) [N]",
            )
            if spec.name == "force_peak_N"
            else spec
            for spec in ROBOT_PARAM_TABLE.specs
        ),
        PARAM_SPECS["kappa"],
        PARAM_SPECS["ankle_stiffness_Nm_per_rad_kg"],
    )
)
"""The robot's parameters with the prosthesis: the landing target on the belt, kappa of
eq. (25)-(26) and k_A of eq. (24) slewed as on the bypass rig (kappa across its range in
2 s, k_A at 2 Nm/rad/kg per second)."""

_SPECS = ROBOT_PARAM_TABLE.by_name
_PROSTHESIS_SPECS = PROSTHESIS_PARAM_TABLE.by_name


def robot_param_table(settings: TestRobotSettings | None) -> ParamTable:
    """The table of a robot with these settings (None: the defaults, no prosthesis)."""
    if settings is not None and settings.prosthesis == "biarticular":
        return PROSTHESIS_PARAM_TABLE
    return ROBOT_PARAM_TABLE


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
    kappa: float = _PROSTHESIS_SPECS["kappa"].default
    """The prosthesis's share of M_ref on the Bowden cable, eq. (25)-(26); only the
    prosthesis's table (`PROSTHESIS_PARAM_TABLE`) lets an operator set it."""
    ankle_stiffness_Nm_per_rad_kg: float = _PROSTHESIS_SPECS[
        "ankle_stiffness_Nm_per_rad_kg"
    ].default
    """k_A / m_user of eq. (24), the prosthesis's; as kappa."""

    def __post_init__(self) -> None:
        for spec in (*ROBOT_PARAM_TABLE.specs, PARAM_SPECS["kappa"],
                     PARAM_SPECS["ankle_stiffness_Nm_per_rad_kg"]):  # fmt: skip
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
    footed: RobotReferences | None = None
    """The same for a leg that ends in the prosthesis's foot (server/testrobot/
    prosthesis_body.py, `footed_references`)."""
    ankle_reference: ReferenceTable | None = None
    """The prosthesis's normative ankle curves at the new speed (eq. 24)."""


def prepare_robot_change(current: RobotParams, new: RobotParams, who: str) -> RobotParamChange:
    """Build the new speed's references off the loop (they take milliseconds): the
    robot's for either leg, since the bus side does not know which it carries, and the
    prosthesis's ankle curves."""
    if new.gait_speed_m_s == current.gait_speed_m_s:
        return RobotParamChange(new, who)
    speed, robot = new.gait_speed_m_s, TestRobotParams()
    p = ProsthesisOnRobotParams()
    foot = FootGeometry(p.ankle_from_knee_m, p.ankle_height_m, p.heel_back_m, p.toe_forward_m)
    return RobotParamChange(
        new,
        who,
        RobotReferences(speed, robot),
        footed_references(speed, robot, foot),
        ReferenceTable(ankle_reference(speed)),
    )
