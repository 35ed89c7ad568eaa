"""The rig's description on the bus, built from the parameters the rig runs with.

`describe_rig` turns the devices' nominal parameters and the wearer's segments into a
`contract.description.RigDescription`: the cable's lever arms (r_knee, r_ankle of
eq. (26)-(28)), the ankle's end stops, the segment lengths and the plot groups. It takes
plain parameter objects, whoever built them (the nominal ones today, the rig backend's
`ankle` and `bowden` once the server asks it). Dataflow position: start-up of the
server, answered on biartic/<rig>/description.
"""

from __future__ import annotations

from contract.description import RIG_TYPE, RigDescription, RigGeometry, Segments, plot_groups
from drivers.interfaces import AnkleProsthesisParams, BowdenActuatorParams
from server.experiments.catalogue import EXPERIMENTS


def describe_rig(
    ankle: AnkleProsthesisParams, bowden: BowdenActuatorParams, segments: Segments
) -> RigDescription:
    """What the rig is, for its clients: type, geometry and plot groups."""
    return RigDescription(
        rig_type=RIG_TYPE,
        geometry=RigGeometry(
            knee_lever_arm_m=bowden.knee_lever_arm_m,
            ankle_lever_arm_m=bowden.ankle_lever_arm_m,
            ankle_min_rad=ankle.ankle_min_rad,
            ankle_max_rad=ankle.ankle_max_rad,
            segments=segments,
        ),
        plots=plot_groups(bowden.ankle_lever_arm_m),
        experiments=list(EXPERIMENTS.values()),
    )
