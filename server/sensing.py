"""From device readings to the quantities the controllers use (SI, output coordinates).

The prosthesis torque is estimated from the series spring's deflection, as on the real
device (sec. 2.1), with the nominal spring stiffness and lever ratio; velocities are the
drives' motor velocities reflected through the gear ratios. The cable's load position
x_L = r_knee theta_knee - r_ankle alpha (eq. 6) follows from the knee orthosis and ankle
encoders. Load velocities and accelerations come from filtered differences of the
encoders. Every device is read exactly once per tick, and the time each reading was
sampled is kept, so the safety gate can tell which device went stale.
Dataflow position: `read sensors`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from drivers.interfaces import (
    DEVICE_NAMES,
    AnkleProsthesisParams,
    BowdenActuatorParams,
    RigDevices,
)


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
    ankle_velocity_rad_s: float = 0.0
    ankle_acceleration_rad_s2: float = 0.0
    cable_path_m: float = 0.0
    """x_L of eq. (6): r_knee theta_knee - r_ankle alpha."""
    cable_path_velocity_m_s: float = 0.0
    cable_path_acceleration_m_s2: float = 0.0
    prosthesis_motor_angle_rad: float = 0.0
    """The prosthesis drive's encoder, motor side (before the gear)."""
    prosthesis_motor_velocity_rad_s: float = 0.0
    bowden_motor_angle_rad: float = 0.0
    """The Bowden drive's encoder, motor side (before the cable drum)."""
    bowden_motor_velocity_rad_s: float = 0.0


class FilteredDerivative:
    """First and second derivative of a sampled signal through two first-order low-passes.

    The encoders' quantisation makes raw differences useless for accelerations; 60 Hz
    and 40 Hz keep the delay (about 2.7 + 4 ms) short against push-off, where the foot
    plantarflexes at 150 deg/s: the load-motion compensation lags the load by this much
    (at 40 and 25 Hz light users at 1.6 m/s lost a third more prosthesis accuracy).
    """

    __slots__ = (
        "_a1",
        "_a2",
        "_acceleration_w",
        "_last",
        "_period_s",
        "_velocity_w",
        "acceleration",
        "velocity",
    )

    def __init__(
        self,
        period_s: float,
        velocity_cutoff_Hz: float = 60.0,
        acceleration_cutoff_Hz: float = 40.0,
    ) -> None:
        self._period_s = period_s
        self._velocity_w = 2.0 * math.pi * velocity_cutoff_Hz
        self._acceleration_w = 2.0 * math.pi * acceleration_cutoff_Hz
        self._a1 = 1.0 - math.exp(-self._velocity_w * period_s)
        self._a2 = 1.0 - math.exp(-self._acceleration_w * period_s)
        self._last = 0.0
        self.velocity = 0.0
        self.acceleration = 0.0

    def reset(self, value: float) -> None:
        self._last = value
        self.velocity = 0.0
        self.acceleration = 0.0

    def update(self, value: float, dt_s: float | None = None) -> None:
        """The next sample, `dt_s` after the last one (default: one period). After a
        stall the loop's ticks are further apart than a period, and the world moved on
        meanwhile: the step is divided by the time it took, not by the period."""
        a1, a2, dt = self._a1, self._a2, self._period_s
        if dt_s is not None and dt_s != dt:
            dt = dt_s
            a1 = 1.0 - math.exp(-self._velocity_w * dt)
            a2 = 1.0 - math.exp(-self._acceleration_w * dt)
        raw = (value - self._last) / dt
        self._last = value
        previous = self.velocity
        self.velocity = previous + a1 * (raw - previous)
        self.acceleration += a2 * ((self.velocity - previous) / dt - self.acceleration)


class SensorReader:
    """Reads every device once per tick into a reused SensorFrame."""

    __slots__ = (
        "_ankle_motion",
        "_ankle_q",
        "_bowden_q",
        "_cable_motion",
        "_devices",
        "_r_ankle",
        "_r_knee",
        "_spring_k",
        "frame",
        "missed_ticks",
        "sample_times_ns",
    )

    def __init__(
        self,
        devices: RigDevices,
        ankle: AnkleProsthesisParams,
        bowden: BowdenActuatorParams,
        period_s: float,
    ) -> None:
        self._devices = devices
        self._r_ankle = bowden.ankle_lever_arm_m
        self._r_knee = bowden.knee_lever_arm_m
        self._ankle_motion = FilteredDerivative(period_s)
        self._cable_motion = FilteredDerivative(period_s)
        self._ankle_q = ankle.gear_ratio_rad_per_rad
        self._spring_k = ankle.spring_stiffness_Nm_per_rad
        self._bowden_q = bowden.gear_ratio_m_per_rad
        self.frame = SensorFrame()
        self.sample_times_ns = [0] * len(DEVICE_NAMES)
        """When each device (in DEVICE_NAMES order) sampled its reading of this tick."""
        self.missed_ticks = [0] * len(DEVICE_NAMES)
        """How many reads in a row, up to this one, found no new sample of each device."""

    def read(self, dt_s: float | None = None) -> SensorFrame:
        """Every device once, into `frame` and `sample_times_ns`; `dt_s` since the last
        read (default: one period). A driver that does not answer raises
        DriverNotAnsweringError out of here."""
        d = self._devices
        f = self.frame
        ankle_motor = d.ankle_drive.read()
        ankle = d.ankle_encoder.read()
        bowden_motor = d.bowden_drive.read()
        force = d.bowden_force_sensor.read()
        knee = d.knee_encoder.read()
        imu = d.shank_imu.read()
        self._note(0, ankle_motor.time_ns)
        self._note(1, ankle.time_ns)
        self._note(2, bowden_motor.time_ns)
        self._note(3, force.time_ns)
        self._note(4, knee.time_ns)
        self._note(5, imu.time_ns)
        alpha = ankle.angle_rad
        f.ankle_angle_rad = alpha
        f.knee_angle_rad = knee.angle_rad
        f.prosthesis_motor_angle_rad = ankle_motor.position_rad
        f.prosthesis_motor_velocity_rad_s = ankle_motor.velocity_rad_s
        # eq. (2): M_P = k_P (q_P phi_P - phi_L) with phi_L = -alpha
        f.prosthesis_torque_Nm = self._spring_k * (self._ankle_q * ankle_motor.position_rad + alpha)
        f.prosthesis_velocity_rad_s = self._ankle_q * ankle_motor.velocity_rad_s
        f.prosthesis_current_A = ankle_motor.current_A
        f.bowden_force_N = force.force_N
        f.bowden_motor_angle_rad = bowden_motor.position_rad
        f.bowden_motor_velocity_rad_s = bowden_motor.velocity_rad_s
        f.bowden_velocity_m_s = self._bowden_q * bowden_motor.velocity_rad_s
        f.bowden_current_A = bowden_motor.current_A
        f.shank_angular_velocity_rad_s = imu.angular_velocity_rad_s
        f.cable_path_m = self._r_knee * f.knee_angle_rad - self._r_ankle * alpha
        ankle_motion = self._ankle_motion
        ankle_motion.update(alpha, dt_s)
        f.ankle_velocity_rad_s = ankle_motion.velocity
        f.ankle_acceleration_rad_s2 = ankle_motion.acceleration
        cable_motion = self._cable_motion
        cable_motion.update(f.cable_path_m, dt_s)
        f.cable_path_velocity_m_s = cable_motion.velocity
        f.cable_path_acceleration_m_s2 = cable_motion.acceleration
        return f

    def _note(self, index: int, time_ns: int) -> None:
        """Device `index`'s sample time of this read; a time seen before is no new sample."""
        times = self.sample_times_ns
        self.missed_ticks[index] = self.missed_ticks[index] + 1 if time_ns == times[index] else 0
        times[index] = time_ns

    def oldest_sample(self, now_ns: int) -> tuple[float, str, int]:
        """(age in s, device name, its missed ticks) of the oldest reading of this tick."""
        times = self.sample_times_ns
        oldest = min(times)
        index = times.index(oldest)
        return (now_ns - oldest) * 1e-9, DEVICE_NAMES[index], self.missed_ticks[index]

    def restart_estimates(self) -> None:
        """Forget the derivative filters' history (at start, after a fault)."""
        f = self.read()
        self._ankle_motion.reset(f.ankle_angle_rad)
        self._cable_motion.reset(f.cable_path_m)
        f.ankle_velocity_rad_s = f.ankle_acceleration_rad_s2 = 0.0
        f.cable_path_velocity_m_s = f.cable_path_acceleration_m_s2 = 0.0
