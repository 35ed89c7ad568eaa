"""Every rig type the server runs, one entry each; the loop process, the telemetry ring,
the bus side and the rig config look a rig's type up here.

Each rig type's declaration (server/rig_type.py's `RigType`) lives with its own code:
server/bypass_rig_type.py for the bypass rig, server/testrobot/rig_type.py for the hip
test robot. Adding one is its folder, an entry here and one in contract/rig_types.py
(its telemetry sample, which the contract's clients need too): docs/rig-types.md.
Dataflow position: start-up of the server and of the loop process.
"""

from __future__ import annotations

from collections.abc import Mapping

from contract.rig_types import UnknownRigTypeError, rig_type_name
from server.bypass_rig_type import BYPASS_RIG_TYPE
from server.rig_type import RigType
from server.testrobot.rig_type import TESTROBOT_RIG_TYPE

RIG_TYPES: Mapping[str, RigType] = {
    t.name: t
    for t in (
        BYPASS_RIG_TYPE,
        TESTROBOT_RIG_TYPE,
    )
}  # fmt: skip
"""Every rig type by name: one entry per rig type."""


def rig_type(name: str) -> RigType:
    """The rig type of that name (older names mapped); UnknownRigTypeError if none."""
    known = rig_type_name(name)
    if known not in RIG_TYPES:
        raise UnknownRigTypeError(name)
    return RIG_TYPES[known]
