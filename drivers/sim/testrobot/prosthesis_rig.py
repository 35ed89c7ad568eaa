"""The biarticular prosthesis on the hip test robot, seen through the bypass rig's devices.

`ProsthesisRobotRig.devices` is a `drivers.interfaces.RigDevices` of the same simulated
devices as the bypass rig (drivers/sim/devices.py: drives with their encoders, the ankle
and knee encoders, the cable's load cell), so a control stack reads the prosthesis on the
robot exactly as it reads it on the bypass rig. The shank IMU is the one device that
differs: its gyroscope and accelerometer see the robot's shank (q2' + q3', the carriage's
acceleration included), not a wearer's normative kinematics. The robot's own sensors
(encoders of q1, q2, its load cell) are read as the plant's state, as
server/testrobot/simulate.py reads them.
Dataflow position: the world behind `read sensors` / `write commands` of both control
systems; `step` lets a tick of physics pass.
"""

from __future__ import annotations

import math
import random

from drivers.interfaces import ImuSample, RigDevices
from drivers.params.shank_imu import ShankImuParams
from drivers.sim.devices import SimulatedAngleEncoder, SimulatedForceSensor, SimulatedMotorDrive
from drivers.sim.testrobot.coupled import RobotWithProsthesis
from drivers.sim.testrobot.model import RobotState
from drivers.sim.testrobot.params import TestRobotParams
from drivers.sim.testrobot.prosthesis import ProsthesisOnRobotParams


class RobotShankImu:
    """The prosthesis's shank IMU on the robot's shank, with the bypass rig's noise model
    (drivers/sim/devices.py, SimulatedShankImu): a turn-on bias, white noise.

    Its gyroscope reads the shank's sagittal rate with the sign of docs/conventions.md,
    positive when the distal end moves backward: the shank's angle distal end anterior
    positive is pi/2 - (q2 + q3) in the robot's frames (z0 down), so the rate read is
    q2' + q3'.
    """

    __slots__ = ("_bias_rad_s", "_params", "_rng", "_sample", "bias_offset_rad_s")

    def __init__(self, params: ShankImuParams, rng: random.Random) -> None:
        self._params = params
        self._rng = rng
        self._bias_rad_s = rng.uniform(-params.gyro_bias_max_rad_s, params.gyro_bias_max_rad_s)
        self.bias_offset_rad_s = 0.0
        self._sample = ImuSample(0.0, 0.0, 9.81)

    @property
    def bias_rad_s(self) -> float:
        return self._bias_rad_s

    def read(self) -> ImuSample:
        return self._sample

    def sample(self, plant: RobotWithProsthesis, time_ns: int) -> None:
        p, gauss = self._params, self._rng.gauss
        w2, w3 = plant.q2_rate_rad_per_s, plant.q3_rate_rad_per_s
        omega = w2 + w3 + self._bias_rad_s + gauss(0.0, p.gyro_noise_rad_s)
        omega -= self.bias_offset_rad_s
        # the mounting point, d below the knee on the shank: acceleration in x0, z0
        l2, d = plant.robot.thigh_length_m, p.distance_below_knee_m
        q2, q23, w23 = plant.q2_rad, plant.q2_rad + plant.q3_rad, w2 + w3
        a1, a2, a3 = plant.q_acceleration
        a23 = a2 + a3
        s2, c2, s23, c23 = math.sin(q2), math.cos(q2), math.sin(q23), math.cos(q23)
        ax = -l2 * (a2 * s2 + w2 * w2 * c2) - d * (a23 * s23 + w23 * w23 * c23)
        az = a1 + l2 * (a2 * c2 - w2 * w2 * s2) + d * (a23 * c23 - w23 * w23 * s23)
        up = -az + plant.robot.gravity_m_per_s2  # specific force, upward
        shank = 0.5 * math.pi - q23  # distal end anterior positive
        forward = ax * math.cos(shank) + up * math.sin(shank)
        along = -ax * math.sin(shank) + up * math.cos(shank)
        self._sample = ImuSample(
            omega,
            forward + gauss(0.0, p.accel_noise_m_s2),
            along + gauss(0.0, p.accel_noise_m_s2),
            time_ns,
        )


class ProsthesisRobotRig:
    """The robot walking the prosthesis; the prosthesis only through `devices`."""

    def __init__(
        self,
        robot: TestRobotParams,
        prosthesis: ProsthesisOnRobotParams,
        period_s: float,
        seed: int,
    ) -> None:
        self.period_s = period_s
        self.plant = RobotWithProsthesis(robot, prosthesis)
        rng = random.Random(seed)
        a, b = prosthesis.ankle, prosthesis.bowden
        self.ankle_drive = SimulatedMotorDrive(
            a.current_limit_A,
            a.motor_encoder_counts_per_rev,
            a.velocity_filter_cutoff_Hz,
            a.current_noise_A,
            period_s,
            random.Random(rng.getrandbits(64)),
        )
        self.bowden_drive = SimulatedMotorDrive(
            b.current_limit_A,
            b.motor_encoder_counts_per_rev,
            b.velocity_filter_cutoff_Hz,
            b.current_noise_A,
            period_s,
            random.Random(rng.getrandbits(64)),
        )
        self.ankle_encoder = SimulatedAngleEncoder(a.ankle_encoder_counts_per_rev)
        self.knee_encoder = SimulatedAngleEncoder(a.ankle_encoder_counts_per_rev)
        self.force_sensor = SimulatedForceSensor(
            b.force_noise_N, random.Random(rng.getrandbits(64))
        )
        self.imu = RobotShankImu(prosthesis.imu, random.Random(rng.getrandbits(64)))
        self.devices = RigDevices(
            ankle_drive=self.ankle_drive,
            ankle_encoder=self.ankle_encoder,
            bowden_drive=self.bowden_drive,
            bowden_force_sensor=self.force_sensor,
            knee_encoder=self.knee_encoder,
            shank_imu=self.imu,
        )
        self.time_s = 0.0

    def place(self, state: RobotState, alpha_rad: float) -> None:
        """The robot in `state`, the prosthesis at rest (spring unloaded, cable slack)."""
        plant = self.plant
        plant.place(state, alpha_rad)
        self.ankle_drive.reset_encoder(plant.actuators.ankle_motor_angle_rad)
        self.bowden_drive.reset_encoder(plant.actuators.bowden_motor_angle_rad)
        self._sample_sensors()

    def step(self, voltages_V: tuple[float, float]) -> None:
        """One period of physics under the amplifiers' voltages and the currents the
        drives hold, then every device samples."""
        self.plant.step(
            voltages_V,
            self.ankle_drive.commanded_current_A,
            self.bowden_drive.commanded_current_A,
            self.period_s,
        )
        self.time_s += self.period_s
        self._sample_sensors()

    def _sample_sensors(self) -> None:
        plant, actuators = self.plant, self.plant.actuators
        period, now_ns = self.period_s, round(self.time_s * 1e9)
        self.ankle_drive.sample(actuators.ankle_motor_angle_rad, period, now_ns)
        self.bowden_drive.sample(actuators.bowden_motor_angle_rad, period, now_ns)
        self.ankle_encoder.sample(actuators.alpha_rad, now_ns)
        self.knee_encoder.sample(plant.q3_rad, now_ns)
        self.force_sensor.sample(actuators.bowden_force_N, now_ns)
        self.imu.sample(plant, now_ns)

    def __enter__(self) -> ProsthesisRobotRig:
        return self

    def __exit__(self, *exc: object) -> None:
        self.ankle_drive.command_current(0.0)
        self.bowden_drive.command_current(0.0)
