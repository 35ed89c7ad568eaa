"""What a rig is: its type, its geometry and which telemetry a console plots together.

The server answers `biartic/<rig>/description` with one `RigDescription`, built from
the device parameters it runs with (server/description.py), so a console draws the leg,
the cable's levers and the plots from what the rig says instead of copying constants.
Every field has the nominal rig's value as its default: a console that gets no
description (a replay, an older server) draws the nominal rig. Lengths in m, angles in
rad, signs as in docs/conventions.md (dorsiflexion positive).
Dataflow position: the contract, between the server and its clients.
"""

from __future__ import annotations

import math

import msgspec

from contract.experiments import ExperimentInfo
from contract.plots import PlotGroup, PlotSeries
from contract.testrobot import RobotGeometry

RIG_TYPE = "bypass"
"""A powered ankle prosthesis plus a Bowden cable from the thigh to the heel, worn by a
person on a bypass (the default rig type; contract/rig_types.py lists them all)."""
LEGACY_RIG_TYPES = {"biarticular-transtibial": RIG_TYPE}
"""What older servers and recordings called a rig type."""

__all__ = ["PlotGroup", "PlotSeries", "RigDescription", "RigGeometry", "Segments"]


class Segments(msgspec.Struct, frozen=True, kw_only=True):
    """The wearer's leg below the hip, as the rig models (and a console draws) it."""

    thigh_length_m: float = 0.45
    """Hip to knee axis."""
    shank_length_m: float = 0.45
    """Knee axis to ankle axis."""
    ankle_height_m: float = 0.08
    """Ankle axis above the sole."""
    heel_behind_ankle_m: float = 0.06
    """The sole's rear end behind the ankle axis."""
    toe_ahead_of_ankle_m: float = 0.20
    """The sole's front end ahead of the ankle axis."""


class RigGeometry(msgspec.Struct, frozen=True, kw_only=True):
    """Where the cable acts and how far the ankle turns."""

    knee_lever_arm_m: float = 0.06
    """r_knee: the cable's moment arm at the knee, eq. (28)."""
    ankle_lever_arm_m: float = 0.15
    """r_ankle: the cable's moment arm at the ankle, eq. (26)-(27)."""
    ankle_min_rad: float = math.radians(-30.0)
    """Plantarflexion end stop."""
    ankle_max_rad: float = math.radians(22.0)
    """Dorsiflexion end stop."""
    segments: Segments = msgspec.field(default_factory=Segments)


_DEG_PER_RAD = 180.0 / math.pi


def plot_groups(ankle_lever_arm_m: float) -> list[PlotGroup]:
    """The five plots of a biarticular rig: ankle torque and its shares, ankle angle,
    cable force, knee torque, gait phase."""

    def s(label: str, field: str, colour: str, scale: float = 1.0) -> PlotSeries:
        return PlotSeries(label=label, field=field, scale=scale, colour=colour)

    return [
        PlotGroup(
            title="Ankle torque",
            unit="Nm",
            series=[
                s("M_ref", "ankle_torque_ref_Nm", "#222222"),
                s("M_ankle", "ankle_torque_Nm", "#1f77b4"),
                s("M_P", "prosthesis_torque_Nm", "#2ca02c"),
                s("M_B", "bowden_force_N", "#d62728", ankle_lever_arm_m),
            ],
        ),
        PlotGroup(
            title="Ankle angle",
            unit="deg",
            series=[
                s("alpha", "ankle_angle_rad", "#1f77b4", _DEG_PER_RAD),
                s("alpha_H", "ankle_angle_ref_rad", "#999999", _DEG_PER_RAD),
            ],
        ),
        PlotGroup(
            title="Bowden force",
            unit="N",
            series=[
                s("F_B,des", "bowden_force_des_N", "#999999"),
                s("F_B", "bowden_force_N", "#d62728"),
            ],
        ),
        PlotGroup(
            title="Knee torque", unit="Nm", series=[s("M_knee", "knee_torque_Nm", "#9467bd")]
        ),
        PlotGroup(title="Gait phase", unit="-", series=[s("phase", "gait_phase", "#ff7f0e")]),
    ]


def _nominal_plots() -> list[PlotGroup]:
    return plot_groups(RigGeometry().ankle_lever_arm_m)


class RigDescription(msgspec.Struct, frozen=True, kw_only=True):
    """The reply of `biartic/<rig>/description`: what the rig is, once per server."""

    rig_type: str = RIG_TYPE
    geometry: RigGeometry = msgspec.field(default_factory=RigGeometry)
    plots: list[PlotGroup] = msgspec.field(default_factory=_nominal_plots)
    experiments: list[ExperimentInfo] = msgspec.field(default_factory=list)
    """The identification experiments it runs (`experiment` command); none: an older
    server, or a replay."""
    robot: RobotGeometry | None = None
    """The test robot's stages, leg and treadmill (rig type `testrobot`); None for a
    rig without them. `geometry` then describes the prosthesis the robot carries, if any."""

    @property
    def kind(self) -> str:
        """The rig type, with older names mapped to today's."""
        return LEGACY_RIG_TYPES.get(self.rig_type, self.rig_type)
