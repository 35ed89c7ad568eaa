"""The identification experiments as the bus speaks of them: names, poses, events.

The server runs an experiment in its `experiment` state (server/experiments/); each is
announced by events of kind `experiment` whose `detail` begins with a phase word and the
experiment's name, so that a recording can be cut into its parts (identification/):

- `begin NAME: ...`                 new = {"amplitude": X}
- `pose NAME P of N: POSE: ...`     the operator is asked to take a pose (hardware)
- `part NAME P of N: POSE`          new = {"part": P, "parts": N}
- `step NAME K of N: ...`           new = {"step": K, "steps": N, "part": P,
                                           "amplitude": A, "duration_s": T}
- `rest NAME K of N: ...`           the return to rest after step K
- `end NAME: done` | `end NAME: stopped by WHO` | `end NAME: aborted: WHY`

A step's input is commanded from the tick of its `step` event on, for `duration_s` at
most; it ends earlier at the next event of the experiment (a range limit cuts it).
Dataflow position: the contract, between the server, its clients and the fits.
"""

from __future__ import annotations

from enum import StrEnum

import msgspec


class ExperimentName(StrEnum):
    ANKLE_STEPS = "ankle-steps"
    """Current steps of the prosthesis, foot unloaded: J_P, d_P, M_C,P (sec. 3.1)."""
    BOWDEN_STEPS = "bowden-steps"
    """Current steps of the Bowden actuator, cable detached: J_B, d_B, M_C,B (sec. 3.2)."""
    CABLE_SPRING = "cable-spring"
    """Triangular cable forces, knee straight then bent: a and b of eq. (7) (sec. 3.2)."""


class Pose(StrEnum):
    """What the wearer (or the operator holding the prosthesis) does for an experiment."""

    WALKING = "walking"
    FOOT_UNLOADED = "foot-unloaded"
    CABLE_DETACHED = "cable-detached"
    STANDING_KNEE_STRAIGHT = "standing-knee-straight"
    STANDING_KNEE_BENT = "standing-knee-bent"


POSE_INSTRUCTIONS: dict[Pose, str] = {
    Pose.WALKING: "walk on",
    Pose.FOOT_UNLOADED: "sit or stand on the other leg with the prosthesis's foot off the "
    "ground, free to move through its range; detach the Bowden cable or leave it slack",
    Pose.CABLE_DETACHED: "detach the Bowden cable at the heel so the actuator turns freely; "
    "keep hands off the cable drum",
    Pose.STANDING_KNEE_STRAIGHT: "attach the cable; stand still on both legs with the knee "
    "straight (180 deg), the foot flat",
    Pose.STANDING_KNEE_BENT: "stand still on both legs with the knee bent to 140 deg "
    "(40 deg of flexion), the foot flat",
}
"""What the console asks the operator to do before a part, on hardware."""


class ExperimentInfo(msgspec.Struct, frozen=True, kw_only=True):
    """One experiment a rig offers, as its description lists it for a console."""

    name: ExperimentName
    title: str
    summary: str
    """What it will do, in a sentence or two."""
    fits: str
    """What a fit of its recording determines."""
    poses: list[Pose]
    """The pose of each part, in order."""
    amplitude_unit: str
    """A for current steps (the largest step), N for the cable's peak force."""
    amplitude_default: float
    amplitude_max: float
    """The largest amplitude the server accepts; a request beyond it is refused."""
    duration_s: float
    """About how long it runs on a simulated rig (poses on hardware take longer)."""


class ExperimentPhase(StrEnum):
    BEGIN = "begin"
    POSE = "pose"
    PART = "part"
    STEP = "step"
    REST = "rest"
    END = "end"


def experiment_detail(phase: ExperimentPhase, name: ExperimentName, text: str) -> str:
    """An experiment event's detail: `PHASE NAME...` as the module docstring lists."""
    return f"{phase} {name}{text}"


def parse_experiment_detail(detail: str) -> tuple[ExperimentPhase, ExperimentName] | None:
    """(phase, name) of an experiment event's detail; None if it is not one."""
    words = detail.split(" ", 2)
    if len(words) < 2:
        return None
    name = words[1].rstrip(":")
    try:
        return ExperimentPhase(words[0]), ExperimentName(name)
    except ValueError:
        return None
