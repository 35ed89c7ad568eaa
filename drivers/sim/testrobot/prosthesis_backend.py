"""The simulated hip test robot carrying the biarticular prosthesis, as a live backend.

The coupled plant of drivers/sim/testrobot/coupled.py (robot, prosthesis, foot on the
belt) behind the `ProsthesisRobotBackend` seam: the robot's readings come from the same
quantised encoders, load cell and switches as `SimulatedTestRobot`'s (sensors.py), the
prosthesis's from the bypass rig's simulated devices as prosthesis_rig.py builds them
(drives with their encoders, ankle and knee encoders, the cable's load cell, the shank
IMU on the robot's shank), wrapped in drivers/sim/faults.py's drills as the bypass
rig's backend wraps its own. The server writes two voltages and two currents a period;
`advance` lets the plant run whole periods with both held, then every device samples.

As `SimulatedTestRobot`, with the servo off the vertical motor's brake and the worm gear
hold the robot (backend.py: the brake as 1000 N more Coulomb friction on the carriage,
the worm as a viscous term on q2): that is a second coupled plant with those
parameters, sharing the first's actuators (motors, spring, cable), and the joints'
state moves to whichever plant runs when the servo switches or the belt's speed
changes. The robot starts where `SimulatedTestRobot` starts, the prosthesis at rest
(foot neutral, spring unloaded, cable slack).
Dataflow position: the world, behind `read sensors` and `write commands` of both the
robot's and the prosthesis's control.
"""

from __future__ import annotations

import dataclasses
import math
from types import TracebackType
from typing import Self

from drivers.backends import RobotSimSettings
from drivers.interfaces import (
    AnkleProsthesisParams,
    BowdenActuatorParams,
    ProsthesisFoot,
    RigDevices,
    RobotReadings,
    RobotSensorLayout,
)
from drivers.sim.faults import FaultyDevices, InjectedFault
from drivers.sim.testrobot.backend import (
    BRAKE_HOLDING_N,
    START_STATE,
    HELD_SUBSTEP_s,
    RobotDrill,
    WORM_HOLDING_Nm_s_per_rad,
    apply_drill,
)
from drivers.sim.testrobot.coupled import RobotWithProsthesis
from drivers.sim.testrobot.model import RobotState
from drivers.sim.testrobot.params import TestRobotParams
from drivers.sim.testrobot.prosthesis import ProsthesisOnRobotParams, robot_with_prosthesis
from drivers.sim.testrobot.prosthesis_rig import ProsthesisRobotRig
from drivers.sim.testrobot.sensors import RobotSensors, SensorParams

_CONFIGURATION = frozenset({"actuators", "max_substep_s", "prosthesis", "robot"})
"""The coupled plant's slots that are what it is, not where it is."""
STATE_SLOTS = tuple(
    name
    for name in RobotWithProsthesis.__slots__
    if not name.startswith("_") and name not in _CONFIGURATION
)
"""The coupled plant's state: what moves from one plant to the other."""


def _move_state(source: RobotWithProsthesis, target: RobotWithProsthesis) -> None:
    for name in STATE_SLOTS:
        setattr(target, name, getattr(source, name))


class SimulatedRobotWithProsthesis:
    """The robot with the prosthesis; seen only through `read` and `devices`."""

    kind = "sim"

    def __init__(
        self,
        settings: RobotSimSettings,
        params: TestRobotParams | None = None,
        prosthesis: ProsthesisOnRobotParams | None = None,
        sensors: SensorParams | None = None,
        start: RobotState = START_STATE,
    ) -> None:
        base = TestRobotParams() if params is None else params
        self._base = dataclasses.replace(
            base, knee_extension_stop=True, treadmill_speed_m_per_s=0.0
        )
        self._prosthesis = ProsthesisOnRobotParams() if prosthesis is None else prosthesis
        self._robot = robot_with_prosthesis(self._base, self._prosthesis)
        """The robot as built: link 3 is the prosthesis's shank and foot."""
        self.period_s = settings.period_s
        self._rig = ProsthesisRobotRig(self._base, self._prosthesis, self.period_s, settings.seed)
        self._rig.place(start, 0.0)
        self._faulty = FaultyDevices(self._rig.devices)
        self._sensor_params = SensorParams() if sensors is None else sensors
        self._sensors = RobotSensors(self._robot, self._sensor_params, start, settings.seed)
        self._speed_m_s = 0.0
        self._powered = self._rig.plant
        self._held = self._held_plant(0.0)
        self._plant = self._held
        _move_state(self._powered, self._held)
        self._time_ns = 0
        self._u_V = (0.0, 0.0)
        self._enabled = False
        self._drill = RobotDrill.NONE
        self._last: RobotReadings | None = None
        self._open = False

    # the lifecycle ------------------------------------------------------------------------

    def open(self) -> None:
        self._open = True

    def close(self) -> None:
        """Zero volts, servo off, zero current in both drives."""
        self._u_V = (0.0, 0.0)
        self.set_amplifiers_enabled(False)
        self._rig.__exit__(None, None, None)
        self._open = False

    def __enter__(self) -> Self:
        self.open()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    # what the server sees of the robot ----------------------------------------------------

    @property
    def params(self) -> TestRobotParams:
        """The robot with the prosthesis as its link 3 (masses, centre of mass, the
        load cell's place at the ankle)."""
        return self._robot

    @property
    def layout(self) -> RobotSensorLayout:
        return self._sensors.layout

    def read(self) -> RobotReadings:
        if not self._open:
            raise RuntimeError("the simulated test robot is not open: call open() first")
        if self._drill is RobotDrill.STALE_READINGS and self._last is not None:
            return self._last
        plant = self._plant
        reading = self._sensors.read(plant.robot_state, plant.ground_force_N, self._time_ns)
        self._last = reading
        return reading

    def command_voltages(self, u1_V: float, u2_V: float) -> None:
        p = self._robot
        lim1, lim2 = p.vertical_voltage_limit_V, p.rotary_voltage_limit_V
        self._u_V = (min(max(u1_V, -lim1), lim1), min(max(u2_V, -lim2), lim2))

    def set_amplifiers_enabled(self, enabled: bool) -> None:
        if enabled == self._enabled:
            return
        self._enabled = enabled
        target = self._powered if enabled else self._held
        _move_state(self._plant, target)
        self._plant = target

    def set_treadmill_speed(self, speed_m_s: float) -> None:
        if not math.isfinite(speed_m_s):
            raise ValueError(f"treadmill speed must be finite, got {speed_m_s!r}")
        if speed_m_s == self._speed_m_s:
            return
        self._speed_m_s = speed_m_s
        powered = RobotWithProsthesis(
            dataclasses.replace(self._base, treadmill_speed_m_per_s=speed_m_s), self._prosthesis
        )
        held = self._held_plant(speed_m_s)
        for plant in (powered, held):
            plant.actuators = self._powered.actuators
        running = powered if self._enabled else held
        _move_state(self._plant, running)
        self._powered, self._held, self._plant = powered, held, running

    def advance(self, dt_s: float) -> None:
        """Whole periods of physics up to dt_s later, under the held voltages (the brake
        and the worm hold the robot while the servo is off) and the drives' currents;
        then every sensor samples."""
        if dt_s <= 0.0:
            return
        end_ns = self._time_ns + round(dt_s * 1e9)
        period_ns = round(self.period_s * 1e9)
        rig, plant = self._rig, self._plant
        u_V = self._u_V if self._enabled else (0.0, 0.0)
        while self._time_ns + period_ns // 2 < end_ns:
            plant.step(
                u_V,
                rig.ankle_drive.commanded_current_A,
                rig.bowden_drive.commanded_current_A,
                self.period_s,
            )
            self._time_ns += period_ns
            self._sample_devices()

    def now_ns(self) -> int:
        return self._time_ns

    # what the server sees of the prosthesis -----------------------------------------------

    @property
    def devices(self) -> RigDevices:
        return self._faulty.devices

    @property
    def ankle(self) -> AnkleProsthesisParams:
        return self._prosthesis.ankle

    @property
    def bowden(self) -> BowdenActuatorParams:
        return self._prosthesis.bowden

    @property
    def foot(self) -> ProsthesisFoot:
        p = self._prosthesis
        return ProsthesisFoot(p.ankle_from_knee_m, p.ankle_height_m, p.heel_back_m, p.toe_forward_m)

    # drills: the robot's (backend.py) and the prosthesis's (drivers/sim/faults.py) --------

    @property
    def faults(self) -> tuple[str, ...]:
        robot = tuple(drill.value for drill in RobotDrill)
        return robot + tuple(f.value for f in InjectedFault if f is not InjectedFault.NONE)

    def inject(self, fault: str) -> None:
        """One of `faults`, one at a time; "none" ends the drill in force."""
        if fault not in self.faults:
            raise ValueError(f"fault must be one of {', '.join(self.faults)}, not {fault!r}")
        self._robot_drill(RobotDrill.NONE)
        self._faulty.inject(InjectedFault.NONE)
        if fault in RobotDrill.__members__.values():
            self._robot_drill(RobotDrill(fault))
        else:
            self._faulty.inject(InjectedFault(fault))

    # for test harnesses and benches; the server never touches these -------------------------

    @property
    def plant(self) -> RobotWithProsthesis:
        """The coupled plant that runs now (its state is the truth)."""
        return self._plant

    @property
    def commanded_V(self) -> tuple[float, float]:
        return self._u_V

    @property
    def commanded_A(self) -> tuple[float, float]:
        """The currents the ankle's and the Bowden drive hold now."""
        rig = self._rig
        return rig.ankle_drive.commanded_current_A, rig.bowden_drive.commanded_current_A

    @property
    def amplifiers_enabled(self) -> bool:
        return self._enabled

    # internals ----------------------------------------------------------------------------

    def _held_plant(self, speed_m_s: float) -> RobotWithProsthesis:
        """The coupled plant as the brake and the worm hold it, on the same actuators."""
        held = dataclasses.replace(
            self._base,
            treadmill_speed_m_per_s=speed_m_s,
            guide_friction_N=self._base.guide_friction_N + BRAKE_HOLDING_N,
            rotary_viscous_Nm_s_per_rad=WORM_HOLDING_Nm_s_per_rad,
        )
        plant = RobotWithProsthesis(held, self._prosthesis, max_substep_s=HELD_SUBSTEP_s / 2.0)
        plant.actuators = self._rig.plant.actuators
        return plant

    def _sample_devices(self) -> None:
        """Every prosthesis device samples the plant as it is now."""
        rig, plant = self._rig, self._plant
        actuators, period, now_ns = plant.actuators, self.period_s, self._time_ns
        rig.ankle_drive.sample(actuators.ankle_motor_angle_rad, period, now_ns)
        rig.bowden_drive.sample(actuators.bowden_motor_angle_rad, period, now_ns)
        rig.ankle_encoder.sample(actuators.alpha_rad, now_ns)
        rig.knee_encoder.sample(plant.q3_rad, now_ns)
        rig.force_sensor.sample(actuators.bowden_force_N, now_ns)
        rig.imu.sample(plant, now_ns)

    def _robot_drill(self, drill: RobotDrill) -> None:
        apply_drill(self._sensors, drill, self._plant.q1_m)
        self._drill = drill
