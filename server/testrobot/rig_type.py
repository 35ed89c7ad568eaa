"""The hip test robot as a rig type: `[rig] type = "testrobot"`.

Its body is `server/testrobot/robot_loop.py`'s `RobotLoop` (homing, the sliding-mode
control of both stages, landing, its own checks), its telemetry
`contract.testrobot.RobotSample`, its parameters `ROBOT_PARAM_TABLE`, its section of
RIG.toml `[testrobot]` (`TestRobotSettings`), its description the robot's geometry as
the body reports it and the plots of `contract.testrobot.robot_plot_groups`. With the
biarticular prosthesis (`[testrobot] prosthesis = "biarticular"`) its table is
`PROSTHESIS_PARAM_TABLE` (kappa and k_A too), and the description carries the
prosthesis's geometry (`RigDescription.geometry`, as server/description.py builds it
for the bypass rig) and its plots after the robot's.
Dataflow position: a declaration read at start-up (server/rig_types.py lists it).
"""

from __future__ import annotations

from contract.description import RigDescription, Segments
from contract.testrobot import RIG_TYPE, RobotGeometry, robot_plot_groups
from drivers.backends import ProsthesisOnRobotParams
from drivers.interfaces import ProsthesisFoot
from server.description import describe_rig
from server.loop_body import ReadyReport
from server.rig_spec import RigSpec
from server.rig_type import RigType
from server.testrobot.robot_loop import COMMANDS, RobotLoop
from server.testrobot.robot_params import (
    ROBOT_PARAM_TABLE,
    RobotParams,
    prepare_robot_change,
    robot_param_table,
)
from server.testrobot.settings import TestRobotSettings

PROSTHESIS_PLOTS = ("Ankle torque", "Bowden force", "Knee torque")
"""The bypass rig's plots (server/description.py) the robot's description adds with the
prosthesis, after its own: the ankle torque and its shares (eq. 25-27), the Bowden force
and the cable's knee torque (eq. 28); the fields are RobotSample's too."""
ROBOT_DRIVERS = ("sim",)
"""The robot's backends: the simulated one (the hardware's analog I/O is not written yet)."""


def _carries_prosthesis(spec: RigSpec) -> bool:
    settings = spec.rig_settings
    return isinstance(settings, TestRobotSettings) and settings.prosthesis == "biarticular"


def _describe(spec: RigSpec, report: ReadyReport | None) -> RigDescription:
    geometry = RobotGeometry() if report is None else report.devices["geometry"]
    if not _carries_prosthesis(spec):
        return RigDescription(rig_type=RIG_TYPE, robot=geometry, plots=robot_plot_groups())
    if report is None:  # the nominal prosthesis until the loop reports its backend's
        p = ProsthesisOnRobotParams()
        geometry = RobotGeometry(ankle_height_m=p.ankle_height_m)
        ankle, bowden = p.ankle, p.bowden
        foot = ProsthesisFoot(p.ankle_from_knee_m, p.ankle_height_m, p.heel_back_m,
                              p.toe_forward_m)  # fmt: skip
    else:
        ankle, bowden, foot = (report.devices[k] for k in ("ankle", "bowden", "foot"))
    segments = Segments(
        thigh_length_m=geometry.thigh_length_m,
        shank_length_m=foot.ankle_from_knee_m,
        ankle_height_m=foot.ankle_height_m,
        heel_behind_ankle_m=foot.heel_back_m,
        toe_ahead_of_ankle_m=foot.toe_forward_m,
    )
    prosthesis = describe_rig(ankle, bowden, segments)
    plots = [group for group in prosthesis.plots if group.title in PROSTHESIS_PLOTS]
    return RigDescription(
        rig_type=RIG_TYPE, robot=geometry, geometry=prosthesis.geometry,
        plots=robot_plot_groups() + plots,
    )  # fmt: skip


def _check(spec: RigSpec) -> None:
    if not isinstance(spec.params, RobotParams):
        raise ValueError(f"the test robot's parameters are RobotParams, not {spec.params!r}")
    if spec.device_params_file is not None:
        raise ValueError(
            "[devices] params: the test robot runs its prosthesis with the nominal device "
            "parameters"
        )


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
    param_table_for=robot_param_table,
    check_spec=_check,
)
