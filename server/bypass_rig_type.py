"""The bypass rig as a rig type: the biarticular prosthesis worn by a person on a bypass.

The default rig type (`[rig] type = "bypass"`): its body is server/rig_loop.py's
`RigLoop`, its telemetry `contract.messages.TelemetrySample`, its parameters
server/params.py's `PARAM_TABLE`, its description server/description.py's, built from
the devices' parameters (a lab's device parameters file applied) and the wearer's
segments the backend reports.
Dataflow position: a declaration read at start-up (server/rig_types.py lists it).
"""

from __future__ import annotations

from contract.description import RIG_TYPE, RigDescription, Segments
from drivers.backends import DRIVERS, load_device_params
from drivers.interfaces import AnkleProsthesisParams, BowdenActuatorParams
from server.description import describe_rig
from server.loop_body import ReadyReport
from server.params import PARAM_TABLE, ControlParams
from server.rig_loop import COMMANDS, RigLoop, prepare_change
from server.rig_spec import RigSpec
from server.rig_type import RigType


def _describe(spec: RigSpec, report: ReadyReport | None) -> RigDescription:
    device_params = load_device_params(spec.device_params_file)
    if report is None:
        nominal = device_params.apply(AnkleProsthesisParams(), BowdenActuatorParams())
        return describe_rig(*nominal, Segments())
    devices = report.devices
    legs = devices["segments"]
    segments = Segments(thigh_length_m=legs.thigh_length_m, shank_length_m=legs.shank_length_m)
    return describe_rig(*device_params.apply(devices["ankle"], devices["bowden"]), segments)


def _check(spec: RigSpec) -> None:
    if not isinstance(spec.params, ControlParams):
        raise ValueError(f"the bypass rig's parameters are ControlParams, not {spec.params!r}")
    load_device_params(spec.device_params_file)  # a bad file fails before the loop starts


BYPASS_RIG_TYPE = RigType(
    name=RIG_TYPE,
    param_table=PARAM_TABLE,
    default_params=ControlParams,
    make_loop=RigLoop,
    prepare_change=prepare_change,
    describe=_describe,
    drivers=DRIVERS,
    commands=COMMANDS,
    check_spec=_check,
)
