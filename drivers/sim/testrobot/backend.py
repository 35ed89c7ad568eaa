"""The simulated hip test robot as a backend: the plant behind the `TestRobotBackend` seam.

It holds the plant (drivers/sim/testrobot/model.py) and its state, the sensors
(sensors.py), the two servo amplifiers and the treadmill. The server sees only what the
hardware gives: encoder counts, the load cell, the switch bits, each reading stamped with
the simulated time; it writes two voltages, the amplifiers' servo-on and the belt's speed.
`advance(dt_s)` lets simulated time pass with the voltages held (zero-order hold).

The amplifiers take +-8 V (vertical) and +-10 V (rotary), sec. 6; beyond, they saturate
(and the model saturates again). With the servo off they give no torque, and two things
hold the robot that the paper's model of the powered robot leaves out (both chosen):
- the vertical motor's holding brake, applied whenever the servo is off (a torque-mode
  amplifier with no torque would drop the 32 kg carriage): 2.4 Nm at the motor, 1000 N at
  the carriage through gamma of eq. (6), on top of the guides' f, as Coulomb friction of
  the model's own stick/slip;
- the 80:1 worm gear, which does not back-drive (sec. 3.4): a viscous 10^4 Nm s/rad on
  q2, so the thigh creeps at most millimetres a minute under the leg's weight.
It starts as a robot found in the lab: the carriage 100 mm below the upper switch (the
hanging foot 48 mm above the belt), the leg hanging (q2 = pi/2, the knee straight on its
stop), servo off, treadmill stopped, encoders counting from there, not homed.
Dataflow position: the world, behind `read sensors` and `write commands`.
"""

from __future__ import annotations

import dataclasses
import math
from enum import StrEnum
from types import TracebackType
from typing import Self

from drivers.backends import RobotSimSettings
from drivers.interfaces import (
    ROTARY_HOME_SWITCH_BIT,
    UPPER_SWITCH_BIT,
    RobotReadings,
    RobotSensorLayout,
)
from drivers.sim.testrobot.model import RobotState, TestRobotModel
from drivers.sim.testrobot.params import TestRobotParams
from drivers.sim.testrobot.sensors import RobotSensors, SensorParams

BRAKE_HOLDING_N = 1000.0
"""The vertical motor's holding brake at the carriage: 2.4 Nm / gamma (0.0024 m)."""
WORM_HOLDING_Nm_s_per_rad = 1.0e4
"""The worm gear's self-locking with the servo off, as a viscous term on q2."""
HELD_SUBSTEP_s = 2.5e-4
"""The held plant's RK4 substep: the worm's viscosity is stiff (b / M22 ~ 5000 /s)."""
SLIP_COUNTS = -10_000
"""The vertical encoder's loss in the slip drill: 31.75 mm, the carriage reads higher."""
OVERLOAD_N = 5000.0
START_STATE = RobotState(q1_m=0.0, q2_rad=math.pi / 2.0, q3_rad=0.0)
"""Where the robot is found: mid-travel, the leg hanging, the knee straight."""


class RobotDrill(StrEnum):
    """The fault drills of the simulated robot, one at a time."""

    NONE = "none"
    STUCK_VERTICAL_ENCODER = "stuck_vertical_encoder"
    """The vertical encoder stops counting (its reading and rate freeze)."""
    VERTICAL_ENCODER_SLIP = "vertical_encoder_slip"
    """The vertical encoder's coupling slips: it loses 10 000 counts at once."""
    NAN_LOAD_CELL = "nan_load_cell"
    """The load cell reads NaN."""
    LOAD_CELL_OVERLOAD = "load_cell_overload"
    """The load cell reads 5000 N."""
    STUCK_UPPER_SWITCH = "stuck_upper_switch"
    """The upper end switch sticks closed."""
    DEAD_UPPER_SWITCH = "dead_upper_switch"
    """The upper end switch never closes (a broken wire): homing cannot find it."""
    DEAD_ROTARY_SWITCH = "dead_rotary_switch"
    """The rotary home switch never closes."""
    STALE_READINGS = "stale_readings"
    """The sensors stop sampling: the newest reading keeps its time and ages."""


class SimulatedTestRobot:
    """The simulated robot, seen only through `read`; its plant runs in `advance`."""

    kind = "sim"

    def __init__(
        self,
        settings: RobotSimSettings,
        params: TestRobotParams | None = None,
        sensors: SensorParams | None = None,
        start: RobotState = START_STATE,
    ) -> None:
        base = TestRobotParams() if params is None else params
        self._params = dataclasses.replace(
            base, knee_extension_stop=True, treadmill_speed_m_per_s=0.0
        )
        """The plant as built: the knee's extension stop is part of the robot."""
        self._sensor_params = SensorParams() if sensors is None else sensors
        self._state = start
        self._time_ns = 0
        self._u_V = (0.0, 0.0)
        self._enabled = False
        self._drill = RobotDrill.NONE
        self._last: RobotReadings | None = None
        self._open = False
        self._sensors = RobotSensors(self._params, self._sensor_params, start, settings.seed)
        self._models = self._build_models(0.0)

    # the lifecycle ------------------------------------------------------------------------

    def open(self) -> None:
        self._open = True

    def close(self) -> None:
        """Zero volts, servo off: the brake and the worm hold the robot."""
        self._u_V = (0.0, 0.0)
        self._enabled = False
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

    # what the server sees -----------------------------------------------------------------

    @property
    def params(self) -> TestRobotParams:
        return self._params

    @property
    def layout(self) -> RobotSensorLayout:
        return self._sensors.layout

    def read(self) -> RobotReadings:
        if not self._open:
            raise RuntimeError("the simulated test robot is not open: call open() first")
        if self._drill is RobotDrill.STALE_READINGS and self._last is not None:
            return self._last
        model = self._models[0]
        reading = self._sensors.read(self._state, model.contact_force_N(self._state), self._time_ns)
        self._last = reading
        return reading

    def command_voltages(self, u1_V: float, u2_V: float) -> None:
        p = self._params
        lim1, lim2 = p.vertical_voltage_limit_V, p.rotary_voltage_limit_V
        self._u_V = (min(max(u1_V, -lim1), lim1), min(max(u2_V, -lim2), lim2))

    def set_amplifiers_enabled(self, enabled: bool) -> None:
        self._enabled = enabled

    def set_treadmill_speed(self, speed_m_s: float) -> None:
        if not math.isfinite(speed_m_s):
            raise ValueError(f"treadmill speed must be finite, got {speed_m_s!r}")
        if speed_m_s != self._params.treadmill_speed_m_per_s:
            self._params = dataclasses.replace(self._params, treadmill_speed_m_per_s=speed_m_s)
            self._models = self._build_models(speed_m_s)

    def advance(self, dt_s: float) -> None:
        """The plant integrates dt_s under the held voltages (held by brake and worm
        while the servo is off)."""
        if dt_s <= 0.0:
            return
        if self._enabled:
            self._state = self._models[0].step(self._state, self._u_V, dt_s)
        else:
            self._state = self._models[1].step(self._state, (0.0, 0.0), dt_s)
        self._time_ns += round(dt_s * 1e9)

    def now_ns(self) -> int:
        return self._time_ns

    # drills -------------------------------------------------------------------------------

    @property
    def faults(self) -> tuple[str, ...]:
        return tuple(drill.value for drill in RobotDrill)

    def inject(self, fault: str) -> None:
        """One of `faults`; "none" ends the drill in force."""
        try:
            drill = RobotDrill(fault)
        except ValueError:
            raise ValueError(
                f"fault must be one of {', '.join(self.faults)}, not {fault!r}"
            ) from None
        apply_drill(self._sensors, drill, self._state.q1_m)
        self._drill = drill

    # for test harnesses and benches; the server never touches these -------------------------

    @property
    def state(self) -> RobotState:
        """The plant's true state."""
        return self._state

    @property
    def sensors(self) -> RobotSensors:
        return self._sensors

    @property
    def commanded_V(self) -> tuple[float, float]:
        """The voltages the amplifiers hold now (saturated)."""
        return self._u_V

    @property
    def amplifiers_enabled(self) -> bool:
        return self._enabled

    @property
    def treadmill_speed_m_s(self) -> float:
        return self._params.treadmill_speed_m_per_s

    def contact_force_N(self) -> float:
        """The belt's true force on the foot, F_GV of sec. 3.4."""
        return self._models[0].contact_force_N(self._state)

    def _build_models(self, speed_m_s: float) -> tuple[TestRobotModel, TestRobotModel]:
        """The powered plant, and the plant held by the brake and the worm."""
        powered = dataclasses.replace(self._params, treadmill_speed_m_per_s=speed_m_s)
        held = dataclasses.replace(
            powered,
            guide_friction_N=powered.guide_friction_N + BRAKE_HOLDING_N,
            rotary_viscous_Nm_s_per_rad=WORM_HOLDING_Nm_s_per_rad,
        )
        return TestRobotModel(powered), TestRobotModel(held, max_substep_s=HELD_SUBSTEP_s)


def apply_drill(sensors: RobotSensors, drill: RobotDrill, q1_m: float) -> None:
    """Set one of the robot's sensor drills (ending the one in force), the carriage at q1."""
    vertical = sensors.vertical
    vertical.stuck_at = None
    vertical.slip_counts = 0
    sensors.forced_closed = sensors.forced_open = 0
    sensors.load_cell_override_N = None
    if drill is RobotDrill.STUCK_VERTICAL_ENCODER:
        vertical.stuck_at = vertical.counts(q1_m)
    elif drill is RobotDrill.VERTICAL_ENCODER_SLIP:
        vertical.slip_counts = SLIP_COUNTS
    elif drill is RobotDrill.NAN_LOAD_CELL:
        sensors.load_cell_override_N = math.nan
    elif drill is RobotDrill.LOAD_CELL_OVERLOAD:
        sensors.load_cell_override_N = OVERLOAD_N
    elif drill is RobotDrill.STUCK_UPPER_SWITCH:
        sensors.forced_closed = UPPER_SWITCH_BIT
    elif drill is RobotDrill.DEAD_UPPER_SWITCH:
        sensors.forced_open = UPPER_SWITCH_BIT
    elif drill is RobotDrill.DEAD_ROTARY_SWITCH:
        sensors.forced_open = ROTARY_HOME_SWITCH_BIT
