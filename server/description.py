"""The rig's description on the bus, built from the parameters the rig runs with.

`describe_rig` turns the devices' nominal parameters and the wearer's segments into a
`contract.description.RigDescription`: the cable's lever arms (r_knee, r_ankle of
eq. (26)-(28)), the ankle's end stops, the segment lengths and the plot groups. It takes
plain parameter objects, whoever built them (the simulated rig today, a hardware
backend's configuration later). Dataflow position: start-up of the server, answered on
biartic/<rig>/description.
"""

from __future__ import annotations

from contract.description import RIG_TYPE, RigDescription, RigGeometry, Segments, plot_groups
from drivers.params.ankle_prosthesis import AnkleProsthesisParams
from drivers.params.bowden_actuator import BowdenActuatorParams
from drivers.sim.wearer_params import WearerParams


def wearer_segments(wearer: WearerParams) -> Segments:
    """Thigh and shank as the simulated wearer has them; the shoe as the contract's
    (the wearer's foot is a rotational ground model without dimensions)."""
    return Segments(thigh_length_m=wearer.thigh_length_m, shank_length_m=wearer.shank_length_m)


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
    )
