"""From device readings to the quantities the controllers use (SI, output coordinates).

The prosthesis torque is estimated from the series spring's deflection, as on the real
device (sec. 2.1), with the nominal spring stiffness and lever ratio; velocities are the
drives' motor velocities reflected through the gear ratios. Dataflow position: `read
sensors`.
"""

from __future__ import annotations

from dataclasses import dataclass

from drivers.interfaces import RigDevices
from drivers.params.ankle_prosthesis import AnkleProsthesisParams
from drivers.params.bowden_actuator import BowdenActuatorParams


@dataclass(slots=True)
class SensorFrame:
    """This tick's readings; one instance is refilled every tick."""

    ankle_angle_rad: float = 0.0
    knee_angle_rad: float = 0.0
    prosthesis_torque_Nm: float = 0.0
    prosthesis_velocity_rad_s: float = 0.0
    """Motor velocity reflected to the ankle (q_P phi_P')."""
    prosthesis_current_A: float = 0.0
    bowden_force_N: float = 0.0
    bowden_velocity_m_s: float = 0.0
    """Motor velocity reflected to the cable (q_B phi_B')."""
    bowden_current_A: float = 0.0
    shank_angular_velocity_rad_s: float = 0.0


class SensorReader:
    """Reads every device once per tick into a reused SensorFrame."""

    __slots__ = ("_ankle_q", "_bowden_q", "_devices", "_spring_k", "frame")

    def __init__(
        self, devices: RigDevices, ankle: AnkleProsthesisParams, bowden: BowdenActuatorParams
    ) -> None:
        self._devices = devices
        self._ankle_q = ankle.gear_ratio_rad_per_rad
        self._spring_k = ankle.spring_stiffness_Nm_per_rad
        self._bowden_q = bowden.gear_ratio_m_per_rad
        self.frame = SensorFrame()

    def read(self) -> SensorFrame:
        d = self._devices
        f = self.frame
        ankle_motor = d.ankle_drive.read()
        bowden_motor = d.bowden_drive.read()
        alpha = d.ankle_encoder.read_angle_rad()
        f.ankle_angle_rad = alpha
        f.knee_angle_rad = d.knee_encoder.read_angle_rad()
        # eq. (2): M_P = k_P (q_P phi_P - phi_L) with phi_L = -alpha
        f.prosthesis_torque_Nm = self._spring_k * (self._ankle_q * ankle_motor.position_rad + alpha)
        f.prosthesis_velocity_rad_s = self._ankle_q * ankle_motor.velocity_rad_s
        f.prosthesis_current_A = ankle_motor.current_A
        f.bowden_force_N = d.bowden_force_sensor.read_force_N()
        f.bowden_velocity_m_s = self._bowden_q * bowden_motor.velocity_rad_s
        f.bowden_current_A = bowden_motor.current_A
        f.shank_angular_velocity_rad_s = d.shank_imu.read().angular_velocity_rad_s
        return f
