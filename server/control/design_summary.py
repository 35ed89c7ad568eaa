"""A running controller's design as plain JSON-ready data: gains, poles and bandwidths.

What `biartic simulate` prints and what the server answers on biartic/<rig>/design, so
a session file can keep the design it ran with. Dataflow position: beside the loop,
read once after the controllers are built.
"""

from __future__ import annotations

import dataclasses

from server.control.pid import PidTorqueController
from server.control.sea_controller import SeaTorqueController
from server.stack import TorqueController


def design_dict(controller: TorqueController) -> dict[str, object]:
    if isinstance(controller, SeaTorqueController):
        return controller.design.to_dict()
    if isinstance(controller, PidTorqueController):
        return dataclasses.asdict(controller.gains)
    return {}
