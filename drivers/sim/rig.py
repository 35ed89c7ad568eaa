"""The simulated bypass rig: wearer, physics and devices behind the hardware interfaces.

`SimulatedRig.devices` is all a control stack gets, exactly what a CAN rig offers;
`advance(dt_s)` lets simulated time pass (the simulated clock calls it between ticks).
`plant` and `wearer` are the ground truth, for test harnesses and reports only.
Dataflow position: the world; the server reads and writes it through `devices`.
"""

from __future__ import annotations

import dataclasses
import math
import random
from dataclasses import dataclass, field
from types import TracebackType
from typing import Self, TypeVar

from drivers.interfaces import RigDevices
from drivers.params.ankle_prosthesis import AnkleProsthesisParams
from drivers.params.bowden_actuator import BowdenActuatorParams
from drivers.params.shank_imu import ShankImuParams
from drivers.sim.devices import (
    SimulatedAngleEncoder,
    SimulatedForceSensor,
    SimulatedMotorDrive,
    SimulatedShankImu,
)
from drivers.sim.plant import BiarticularPlant, PlantParams
from drivers.sim.wearer import SimulatedWearer, WearerGait
from drivers.sim.wearer_params import WearerParams

_ANKLE_IDENTIFIED = (
    "motor_inertia_kg_m2",
    "motor_viscous_Nm_s_per_rad",
    "motor_coulomb_Nm",
    "torque_constant_Nm_per_A",
    "spring_stiffness_Nm_per_rad",
)
_BOWDEN_IDENTIFIED = (
    "motor_inertia_kg_m2",
    "motor_viscous_Nm_s_per_rad",
    "motor_coulomb_Nm",
    "torque_constant_Nm_per_A",
    "stiffness_quadratic_N_per_m2",
    "stiffness_linear_N_per_m",
)
"""The identified (not CAD-exact) parameters that `mismatch` perturbs; gear ratios and
lever arms come from CAD and are left exact."""

POSES = (
    "walking",
    "foot-unloaded",
    "cable-detached",
    "standing-knee-straight",
    "standing-knee-bent",
)
"""The poses a simulated wearer takes for an experiment (contract/experiments.py, Pose)."""
BENT_KNEE_rad = math.radians(40.0)
"""The paper's bent-leg condition: 140 deg between thigh and shank (sec. 3.2)."""

_P = TypeVar("_P", AnkleProsthesisParams, BowdenActuatorParams)


def perturb(params: _P, names: tuple[str, ...], mismatch: float, rng: random.Random) -> _P:
    """Scale each named parameter by its own factor drawn uniformly from [1-m, 1+m]."""
    changes = {
        name: getattr(params, name) * rng.uniform(1.0 - mismatch, 1.0 + mismatch) for name in names
    }
    return dataclasses.replace(params, **changes)


@dataclass(frozen=True, slots=True)
class SimRigConfig:
    """Everything that makes one simulated rig; the device parameters are the nominal ones."""

    ankle: AnkleProsthesisParams = field(default_factory=AnkleProsthesisParams)
    bowden: BowdenActuatorParams = field(default_factory=BowdenActuatorParams)
    imu: ShankImuParams = field(default_factory=ShankImuParams)
    wearer: WearerParams = field(default_factory=WearerParams)
    seed: int = 1
    mismatch: float = 0.0
    """Each identified plant parameter differs from nominal by a factor in [1-m, 1+m]."""
    substeps: int = 4
    period_s: float = 0.001
    initial_cable_slack_m: float = 0.005

    def __post_init__(self) -> None:
        if not (math.isfinite(self.mismatch) and 0.0 <= self.mismatch <= 0.5):
            raise ValueError(f"mismatch={self.mismatch!r} must be within [0, 0.5]")
        if not (math.isfinite(self.period_s) and 1e-4 <= self.period_s <= 0.01):
            raise ValueError(f"period_s={self.period_s!r} must be within [1e-4, 0.01] s")


class SimulatedRig:
    """The wearer walking in the rig, seen only through `devices`."""

    def __init__(self, config: SimRigConfig, gait: WearerGait) -> None:
        self.config = config
        rng = random.Random(config.seed)
        plant_rng = random.Random(rng.getrandbits(64))
        self.true_params = PlantParams(
            ankle=perturb(config.ankle, _ANKLE_IDENTIFIED, config.mismatch, plant_rng),
            bowden=perturb(config.bowden, _BOWDEN_IDENTIFIED, config.mismatch, plant_rng),
            wearer=config.wearer,
        )
        self.wearer = SimulatedWearer(config.wearer, gait, seed=rng.getrandbits(64))
        self.plant = BiarticularPlant(self.true_params, substeps=config.substeps)
        a, b = config.ankle, config.bowden
        self.ankle_drive = SimulatedMotorDrive(
            a.current_limit_A,
            a.motor_encoder_counts_per_rev,
            a.velocity_filter_cutoff_Hz,
            a.current_noise_A,
            config.period_s,
            random.Random(rng.getrandbits(64)),
        )
        self.bowden_drive = SimulatedMotorDrive(
            b.current_limit_A,
            b.motor_encoder_counts_per_rev,
            b.velocity_filter_cutoff_Hz,
            b.current_noise_A,
            config.period_s,
            random.Random(rng.getrandbits(64)),
        )
        self.ankle_encoder = SimulatedAngleEncoder(a.ankle_encoder_counts_per_rev)
        self.knee_encoder = SimulatedAngleEncoder(a.ankle_encoder_counts_per_rev)
        self.force_sensor = SimulatedForceSensor(
            b.force_noise_N, random.Random(rng.getrandbits(64))
        )
        self.imu = SimulatedShankImu(config.imu, random.Random(rng.getrandbits(64)))
        self.devices = RigDevices(
            ankle_drive=self.ankle_drive,
            ankle_encoder=self.ankle_encoder,
            bowden_drive=self.bowden_drive,
            bowden_force_sensor=self.force_sensor,
            knee_encoder=self.knee_encoder,
            shank_imu=self.imu,
        )
        w = self.wearer
        self.plant.settle(w.ankle_angle_kin_rad, w.knee_angle_rad, config.initial_cable_slack_m)
        self.ankle_drive.reset_encoder(self.plant.ankle_motor_angle_rad)
        self.bowden_drive.reset_encoder(self.plant.bowden_motor_angle_rad)
        self._sample_sensors()

    @property
    def time_s(self) -> float:
        return self.wearer.time_s

    def hold_reference_pose(self, hold: bool) -> None:
        """The wearer stands in the reference pose of a calibration (True) or walks on
        (False); either way the rig is placed at rest in the new pose, the spring
        unloaded and the cable slack, as at the start, so the step leaves no transient."""
        w = self.wearer
        w.hold(hold)
        self.plant.cable_attached = True
        slack_m = self.config.initial_cable_slack_m
        self.plant.settle(w.ankle_angle_kin_rad, w.knee_angle_rad, slack_m)
        self.ankle_drive.reset_encoder(self.plant.ankle_motor_angle_rad)
        self.bowden_drive.reset_encoder(self.plant.bowden_motor_angle_rad)

    def take_pose(self, pose: str) -> None:
        """The wearer takes one of `POSES` for an identification experiment, and the rig
        is placed at rest in it (as `hold_reference_pose` does): `walking` walks on,
        `foot-unloaded` holds the foot off the ground free to move, `cable-detached`
        stands with the cable off the heel, `standing-knee-straight` and
        `standing-knee-bent` stand on the foot with the knee extended or flexed by
        `BENT_KNEE_rad`. The cable is detached for the first two, attached otherwise."""
        if pose not in POSES:
            raise ValueError(f"pose must be one of {', '.join(POSES)}, not {pose!r}")
        w = self.wearer
        if pose == "walking":
            w.hold(False)
        else:
            knee = BENT_KNEE_rad if pose == "standing-knee-bent" else 0.0
            w.stand(knee, foot_on_ground=pose != "foot-unloaded")
        self.plant.cable_attached = pose not in ("foot-unloaded", "cable-detached")
        self.plant.settle(
            w.ankle_angle_kin_rad, w.knee_angle_rad, self.config.initial_cable_slack_m
        )
        self.ankle_drive.reset_encoder(self.plant.ankle_motor_angle_rad)
        self.bowden_drive.reset_encoder(self.plant.bowden_motor_angle_rad)

    def advance(self, dt_s: float) -> None:
        """Let dt_s of physics pass with the currents the drives hold, then sample sensors."""
        w = self.wearer
        stance = w.stance
        knee0 = w.knee_angle_rad
        kin0 = w.ankle_angle_kin_rad
        shank_angle = w.shank_angle_rad
        shank_acc = w.shank_acceleration_rad_s2
        load = w.load_moment_Nm
        w.advance(dt_s)
        # Rates over the step from the two end points: exact for the ramp the plant assumes.
        self.plant.step(
            dt_s,
            self.ankle_drive.commanded_current_A,
            self.bowden_drive.commanded_current_A,
            stance,
            knee0,
            (w.knee_angle_rad - knee0) / dt_s,
            shank_angle,
            shank_acc,
            kin0,
            (w.ankle_angle_kin_rad - kin0) / dt_s,
            load,
        )
        self._sample_sensors()

    @property
    def time_ns(self) -> int:
        """The world's time as the devices stamp their samples."""
        return round(self.wearer.time_s * 1e9)

    def _sample_sensors(self) -> None:
        p = self.plant
        period = self.config.period_s
        now_ns = self.time_ns
        self.ankle_drive.sample(p.ankle_motor_angle_rad, period, now_ns)
        self.bowden_drive.sample(p.bowden_motor_angle_rad, period, now_ns)
        self.ankle_encoder.sample(p.alpha_rad, now_ns)
        self.knee_encoder.sample(self.wearer.knee_angle_rad, now_ns)
        self.force_sensor.sample(p.bowden_force_N, now_ns)
        self.imu.sample(self.wearer, now_ns)

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.ankle_drive.command_current(0.0)
        self.bowden_drive.command_current(0.0)
