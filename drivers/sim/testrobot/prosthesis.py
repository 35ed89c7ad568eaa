"""The biarticular prosthesis (Zeiss et al. 2020) on the hip test robot: its parameters.

The robot's link 3 (Richter et al. 2014, Table 1: shank, foot and shoe of a passive leg)
becomes the biarticular prosthesis's shank: pylon and ankle SEA, with the foot's mass
lumped at the ankle. The foot rotates about the ankle (alpha, dorsiflexion positive) and
touches the belt at a heel and a toe point (sec. 3.6 of Richter et al.: a point foot is
not enough with an ankle). The Bowden cable runs from the thigh over the knee to the heel.
Values the papers do not give are marked "chosen" with the reason (docs/testrobot.md,
"The biarticular prosthesis on the robot").
Dataflow position: the constants behind `drivers.sim.testrobot.coupled`.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

from drivers.params.ankle_prosthesis import AnkleProsthesisParams
from drivers.params.bowden_actuator import BowdenActuatorParams
from drivers.params.shank_imu import ShankImuParams
from drivers.sim.testrobot.params import TestRobotParams
from drivers.sim.wearer_params import WearerParams

_FOOT = WearerParams()
"""The bypass rig's foot (drivers/sim/wearer_params.py): the same carbon foot and shoe."""


@dataclass(frozen=True, slots=True)
class ProsthesisOnRobotParams:
    """The prosthesis, its foot and the belt under it, as mounted on the robot."""

    ankle: AnkleProsthesisParams = field(default_factory=AnkleProsthesisParams)
    bowden: BowdenActuatorParams = field(default_factory=BowdenActuatorParams)
    imu: ShankImuParams = field(default_factory=ShankImuParams)

    # --- the shank link, replacing Table 1's m_3, c_3, I_3z ---
    shank_mass_kg: float = 2.2
    """Pylon, ankle SEA (motor, ball screw, lever, spring) and adapters. Chosen: the
    paper gives no mass; a powered ankle of this build weighs about 2 kg."""
    shank_com_m: float = 0.30
    """Knee axis to the centre of mass of the shank part. Chosen: the motor sits low."""
    shank_inertia_kg_m2: float = 0.045
    """About its centre of mass. Chosen: a 0.45 m rod of 2.2 kg has 0.037."""
    ankle_from_knee_m: float = 0.447
    """Knee axis to ankle axis: l_3 = 0.527 m (Table 1) less the ankle's height, so the
    flat foot's sole lies where the robot's point foot was."""

    # --- the foot (the bypass rig's, drivers/sim/wearer_params.py) ---
    foot_mass_kg: float = _FOOT.foot_mass_kg
    """Lumped at the ankle for the leg's translation (it joins link 3)."""
    foot_inertia_kg_m2: float = _FOOT.foot_inertia_kg_m2
    """About the ankle: the foot's rotation is a degree of freedom of its own."""
    foot_com_forward_m: float = _FOOT.foot_com_forward_m
    ankle_damping_Nm_s_per_rad: float = _FOOT.ankle_damping_Nm_s_per_rad
    ankle_height_m: float = 0.08
    """Ankle axis above the sole, along the shank at alpha = 0. Chosen: a shoe and a
    carbon foot."""
    heel_back_m: float = 0.06
    """Heel contact point behind the ankle axis. Chosen: a 0.26 m shoe."""
    toe_forward_m: float = 0.15
    """Toe contact point ahead of the ankle axis: where a carbon foot rolls over, the
    forefoot under the metatarsal heads. Chosen."""

    heel_stiffness_N_per_m: float = 20_000.0
    """The foot's heel (wedge and keel) in series with the belt's k_b at the heel point.
    Chosen: prosthetic feet have heels of 15-40 N/mm; the toe point sits under the stiff
    forefoot, where k_b alone acts."""
    heel_damping_N_s_per_m: float = 600.0
    """The heel's vertical damping. Chosen: the heel's cushion damps the impact."""

    # --- the belt at each contact point (sec. 3.4, extended) ---
    belt_damping_N_s_per_m: float = 300.0
    """Vertical damping at each point. Chosen: the foot's slap onto its toe is then
    damped (damping ratio about 0.6 on the foot's 0.01 kg m^2); sec. 3.4 has none."""
    tangential_stiffness_N_per_m: float = 50_000.0
    """The horizontal tie of a sticking contact point to the belt: the sole's shear.
    Chosen as k_b: eq. (17)-(18)'s rigid tie, made compliant."""
    tangential_damping_N_s_per_m: float = 300.0
    friction_coefficient: float = 0.8
    """Rubber sole on the belt: a point slips beyond mu times its normal force."""

    # --- the knee's extension stop, now in stance too ---
    knee_stop_stiffness_Nm_per_rad: float = 5000.0
    """Chosen: 1 deg under the 90 Nm a cable force of 1500 N puts on the knee."""
    knee_stop_damping_Nm_s_per_rad: float = 50.0
    """Chosen: a damping ratio of about 0.5 on the shank's inertia about the knee."""

    initial_cable_slack_m: float = 0.005
    """As the bypass rig starts (drivers/sim/rig.py, SimRigConfig)."""

    def __post_init__(self) -> None:
        positive = (
            "shank_mass_kg", "shank_com_m", "shank_inertia_kg_m2", "ankle_from_knee_m",
            "foot_inertia_kg_m2", "ankle_height_m", "heel_back_m", "toe_forward_m",
            "tangential_stiffness_N_per_m", "friction_coefficient",
        )  # fmt: skip
        for name in positive:
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"prosthesis parameter {name}={value!r} must be positive")

    @property
    def sole_from_knee_m(self) -> float:
        """Knee axis to the flat sole, the leg length the robot's references use."""
        return self.ankle_from_knee_m + self.ankle_height_m


def robot_with_prosthesis(robot: TestRobotParams, p: ProsthesisOnRobotParams) -> TestRobotParams:
    """The robot's parameters with link 3 the prosthesis's shank and the foot's mass at
    the ankle (m_3, c_3, I_3z of Table 1 replaced); the load cell then marks the ankle."""
    m3 = p.shank_mass_kg + p.foot_mass_kg
    c3 = (p.shank_mass_kg * p.shank_com_m + p.foot_mass_kg * p.ankle_from_knee_m) / m3
    inertia = (
        p.shank_inertia_kg_m2
        + p.shank_mass_kg * (p.shank_com_m - c3) ** 2
        + p.foot_mass_kg * (p.ankle_from_knee_m - c3) ** 2
    )
    return dataclasses.replace(
        robot,
        shank_mass_kg=m3,
        shank_com_m=c3,
        shank_inertia_kg_m2=inertia,
        shank_length_m=p.ankle_from_knee_m,
        load_cell_x_m=p.ankle_from_knee_m - c3,
    )


def foot_plant_wearer(p: ProsthesisOnRobotParams) -> WearerParams:
    """The foot for drivers/sim/plant.py's ankle: inertia, damping and gravity as on the
    bypass rig, its ground switched off (the belt's moment is the plant's load moment)."""
    return dataclasses.replace(
        _FOOT,
        foot_inertia_kg_m2=p.foot_inertia_kg_m2,
        foot_mass_kg=p.foot_mass_kg,
        foot_com_forward_m=p.foot_com_forward_m,
        ankle_damping_Nm_s_per_rad=p.ankle_damping_Nm_s_per_rad,
        ground_stiffness_Nm_per_rad=0.0,
        ground_damping_Nm_s_per_rad=0.0,
    )
