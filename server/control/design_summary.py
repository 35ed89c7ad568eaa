"""A running controller's design as the contract declares it: gains, poles and bandwidths.

What `biartic simulate` prints and what the server answers on biartic/<rig>/design
(contract/design.py), so a session file can keep the design it ran with. Dataflow
position: beside the loop, read once after the controllers are built.
"""

from __future__ import annotations

import dataclasses

import msgspec

from contract.design import (
    ControllerDesign,
    PidActuatorDesign,
    PidControllerDesign,
    SeaActuatorDesign,
    SeaControllerDesign,
)
from server.control.pid import PidTorqueController
from server.control.sea_controller import SeaTorqueController
from server.stack import TorqueController


def actuator_design(controller: TorqueController) -> SeaActuatorDesign | PidActuatorDesign:
    """One actuator's design; TypeError for a controller the contract does not declare."""
    if isinstance(controller, SeaTorqueController):
        return msgspec.convert(controller.design.to_dict(), SeaActuatorDesign)
    if isinstance(controller, PidTorqueController):
        return msgspec.convert(dataclasses.asdict(controller.gains), PidActuatorDesign)
    raise TypeError(f"no declared design for a {type(controller).__name__}")


def controller_design(
    ankle_controller: TorqueController,
    bowden_controller: TorqueController,
    period_s: float,
    toe_off_phase: float,
    cache: dict[str, str | list[str]],
) -> ControllerDesign:
    """Both actuators' designs, tagged by the kind of controller they are."""
    ankle, bowden = actuator_design(ankle_controller), actuator_design(bowden_controller)
    if isinstance(ankle, SeaActuatorDesign) and isinstance(bowden, SeaActuatorDesign):
        return SeaControllerDesign(
            period_s=period_s, ankle=ankle, bowden=bowden, toe_off_phase=toe_off_phase, cache=cache
        )
    if isinstance(ankle, PidActuatorDesign) and isinstance(bowden, PidActuatorDesign):
        return PidControllerDesign(
            period_s=period_s, ankle=ankle, bowden=bowden, toe_off_phase=toe_off_phase, cache=cache
        )
    raise TypeError("the ankle and the Bowden actuator run different kinds of controller")


def design_dict(controller: TorqueController) -> dict[str, object]:
    """`actuator_design` as JSON-ready data (what `biartic simulate --json` prints)."""
    design: dict[str, object] = msgspec.to_builtins(actuator_design(controller))
    return design
