"""What one rig type declares for the server: its loop body, parameters, telemetry and
description (the registry of them all: server/rig_types.py).

A rig type says here what the generic parts (the loop process, the telemetry ring, the
bus side, the rig config) cannot know: its loop body (server/loop_body.py) and how to
build it, its telemetry sample (the contract's, by the same name: contract/rig_types.py),
its operator parameters (a ParamTable and the dataclass of its names), how a parameter
change is prepared off the loop, its own section of RIG.toml, and its description.
Dataflow position: start-up of the server and of the loop process.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from contract.description import RigDescription
from contract.messages import Event
from contract.rig_types import sample_type
from server.loop_body import LoopBody, ReadyReport
from server.params import ParamTable

if TYPE_CHECKING:
    from server.rig_spec import RigSpec


@dataclass(frozen=True, slots=True)
class RigType:
    """One rig type's declaration."""

    name: str
    """As RIG.toml's `[rig] type` and `Status.rig_type` say it."""
    param_table: ParamTable
    """The operator parameters its controllers accept; a rig's own table may only narrow it."""
    default_params: Callable[[], Any]
    """The parameter set of the table's defaults (the rig type's own frozen dataclass)."""
    make_loop: Callable[[RigSpec, Callable[[Event], None]], LoopBody]
    """Builds the body in the loop process and brings its backend up."""
    prepare_change: Callable[[Any, Any, str], Any]
    """(current, new, who) -> what `LoopBody.change_params` takes, built off the loop."""
    describe: Callable[[RigSpec, ReadyReport | None], RigDescription]
    """The description on the bus: before the loop is up (None) and from its report."""
    drivers: tuple[str, ...]
    """The backends it has (`[rig] drivers`), the first the default."""
    commands: tuple[str, ...]
    """The commands its body takes (besides `inject` where the backend has drills)."""
    settings_from_toml: Callable[[Mapping[str, Any]], Any] | None = None
    """Decodes the rig type's own section of RIG.toml (`[<name>]`), naming a bad field;
    None: the rig type has no section."""
    param_table_for: Callable[[Any], ParamTable] | None = None
    """The table for the rig type's settings where they change it (the test robot with a
    prosthesis has its parameters too); None: always `param_table`."""
    check_spec: Callable[[RigSpec], None] = lambda spec: None
    """Raises ValueError naming what in the spec this rig type cannot run, before the loop
    process starts (a bad device parameters file, a backend it has not)."""

    @property
    def sample_type(self) -> type[Any]:
        return sample_type(self.name)

    def table(self, settings: Any) -> ParamTable:
        """The parameter table of a rig of this type with these settings (its section of
        RIG.toml, decoded)."""
        return self.param_table if self.param_table_for is None else self.param_table_for(settings)


def applied_names(table: ParamTable) -> tuple[str, ...]:
    """The parameters whose applied value the loop shares with the server (at most eight
    slots of the telemetry ring): every one of the rig's table, in its order."""
    return tuple(spec.name for spec in table.specs)
