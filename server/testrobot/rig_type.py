"""The hip test robot as a rig type: `[rig] type = "testrobot"`.

Its body is `server/testrobot/robot_loop.py`'s `RobotLoop` (homing, the sliding-mode
control of both stages, landing, its own checks), its telemetry
`contract.testrobot.RobotSample`, its parameters `ROBOT_PARAM_TABLE`, its section of
RIG.toml `[testrobot]` (`TestRobotSettings`), its description the robot's geometry as
the body reports it and the plots of `contract.testrobot.robot_plot_groups`.
Dataflow position: a declaration read at start-up (server/rig_types.py lists it).
"""

from __future__ import annotations

from contract.description import RigDescription
from contract.testrobot import RIG_TYPE, RobotGeometry, robot_plot_groups
from server.loop_body import ReadyReport
from server.rig_loop import RigSpec
from server.rig_type import RigType
from server.testrobot.robot_loop import COMMANDS, RobotLoop
from server.testrobot.robot_params import ROBOT_PARAM_TABLE, RobotParams, prepare_robot_change
from server.testrobot.settings import TestRobotSettings

ROBOT_DRIVERS = ("sim",)
"""The robot's backends: the simulated one (the hardware's analog I/O is not written yet)."""


def _describe(spec: RigSpec, report: ReadyReport | None) -> RigDescription:
    geometry = RobotGeometry() if report is None else report.devices["geometry"]
    return RigDescription(rig_type=RIG_TYPE, robot=geometry, plots=robot_plot_groups())


def _check(spec: RigSpec) -> None:
    if not isinstance(spec.params, RobotParams):
        raise ValueError(f"the test robot's parameters are RobotParams, not {spec.params!r}")
    if spec.device_params_file is not None:
        raise ValueError("[devices] params: the test robot has no prosthesis devices live")


TESTROBOT_RIG_TYPE = RigType(
    name=RIG_TYPE,
    param_table=ROBOT_PARAM_TABLE,
    default_params=RobotParams,
    make_loop=RobotLoop,
    prepare_change=prepare_robot_change,
    describe=_describe,
    drivers=ROBOT_DRIVERS,
    commands=COMMANDS,
    settings_from_toml=TestRobotSettings.from_toml,
    check_spec=_check,
)
