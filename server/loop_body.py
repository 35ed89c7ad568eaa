"""What the loop process needs of one rig type's loop body, whatever the rig.

`server/rig_loop.py`'s `RigLoop` (the bypass rig) and the test robot's
`server/testrobot/robot_loop.py` both are one: the loop process (server/loop_process.py)
builds it through the rig type's factory (server/rig_types.py), hands it messages
between ticks and calls `tick` once per period. A body never blocks, waits or retries
inside `tick`; every check runs before its single write, and a faulting tick writes zero.
Dataflow position: the seam between the generic loop process and a rig type's body.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol

from contract.design import ControllerDesign
from contract.messages import Event
from contract.states import EventKind, RigState
from drivers.interfaces import BusCounts
from server.clock import Tick


@dataclass(slots=True)
class CommandResult:
    ok: bool
    error: str = ""


@dataclass(frozen=True, slots=True)
class ReadyReport:
    """What a body tells the server once it is up (sent with `ready`); picklable."""

    drivers: str
    """The backend's kind: `simulated`, `can`, ..."""
    calibration: tuple[bool | None, str] = (None, "nothing to zero")
    """(calibrated, where from); None: the rig has nothing to zero."""
    faults: tuple[str, ...] | None = None
    """The backend's fault drills (`inject`); None: it has none (hardware)."""
    design: ControllerDesign | None = None
    """The controller design the body runs, for `biartic/<rig>/design`; None: none to show."""
    devices: dict[str, Any] = field(default_factory=dict)
    """What the rig type's description is built from (server/rig_types.py), its own keys."""
    drivers_status: dict[str, str] = field(default_factory=dict)
    """Extra entries of `Status.drivers` as of bring-up (`homed`: no, ...)."""


class _Clocked(Protocol):
    seq: int
    t_s: float
    state: RigState


def loop_event(
    body: _Clocked,
    kind: str,
    detail: str,
    old: dict[str, float] | None = None,
    new: dict[str, float] | None = None,
    who: str = "",
) -> Event:
    """An event of a body, at its tick and in its state (after the change it reports)."""
    return Event(
        seq=body.seq,
        kind=EventKind(kind),
        detail=detail,
        t_s=body.t_s,
        old=old,
        new=new,
        who=who,
        state=body.state,
    )


class LoopBody(Protocol):
    """One rig's state machine and tick, as the loop process drives it."""

    state: RigState
    seq: int
    applied: dict[str, float]
    """The operator parameters as the loop applies them (slewed), by name."""
    applied_changed: bool
    """Set when `applied` changed; the loop process copies it to shared memory and clears it."""
    oldest_sample_age_s: float
    """Age of this tick's oldest reading, for the status."""

    def ready(self) -> ReadyReport: ...

    def tick(self, tick: Tick, lateness_s: float) -> Any:
        """The whole tick; returns the rig type's telemetry sample."""
        ...

    def command(self, name: str, who: str, text: str = "") -> CommandResult: ...

    def experiment(self, name: str, amplitude: float | None, who: str) -> CommandResult: ...

    def change_params(self, change: Any) -> None:
        """A parameter change the rig type's `prepare_change` built off the loop."""
        ...

    def inject(self, fault: str, who: str = "") -> None:
        """A simulated fault drill; ValueError naming the known ones."""
        ...

    def deadman(self) -> None: ...

    def counts(self) -> BusCounts:
        """The backend's bus counts of this tick (zeros without a bus)."""
        ...

    def status_changed(self) -> tuple[object, ...] | None:
        """A change the server's status must learn of since the last call, as a message
        for the outbox (`("calibration", calibrated, summary)`, `("drivers", key, value)`),
        or None."""
        ...

    def close(self) -> None:
        """Zero output, disable, close the backend."""
        ...
