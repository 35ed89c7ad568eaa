"""The hip test robot's hardware boundary: its readings, its sensors' layout, its backend.

What the robot's loop body (server/testrobot/) may read and write: encoder counts, the
foot's load cell and the limit switches, each reading stamped with its time; two
amplifier voltages, the servo-on and the treadmill's speed. With the biarticular
prosthesis on it, the backend also offers the prosthesis's devices (drivers/interfaces/
rig.py's `RigDevices`).
Dataflow position: `read sensors` and `write commands` of the robot's loop.
"""

from __future__ import annotations

from dataclasses import dataclass
from types import TracebackType
from typing import Protocol, Self

from drivers.interfaces.rig import RigDevices
from drivers.params.ankle_prosthesis import AnkleProsthesisParams
from drivers.params.bowden_actuator import BowdenActuatorParams
from drivers.sim.testrobot.params import TestRobotParams

# --- the hip test robot (drivers/sim/testrobot; docs/testrobot.md) ------------------------

UPPER_SWITCH_BIT = 1
"""Bit of `RobotReadings.limit_switches`: the vertical stage's upper end switch (the
same bits as contract.testrobot's, which drivers may not import)."""
LOWER_SWITCH_BIT = 2
"""Bit of `RobotReadings.limit_switches`: the vertical stage's lower end switch."""
ROTARY_HOME_SWITCH_BIT = 4
"""Bit of `RobotReadings.limit_switches`: the rotary stage's home switch."""


@dataclass(frozen=True, slots=True)
class RobotReadings:
    """One reading of the test robot's sensors, all sampled at `time_ns`.

    The encoders are incremental: their counts start from wherever the robot was powered
    up, and only homing relates them to the joints. Rates are count differences over the
    interval since the previous reading, as the encoder interface computes them.
    """

    vertical_counts: int
    """The ballscrew motor's encoder, quadrature counts; q1 grows with them."""
    rotary_counts: int
    """The rotary motor's encoder (before the 80:1 gear); q2 grows with them."""
    knee_counts: int
    """The knee's encoder; q3 (flexion) grows with them."""
    vertical_counts_per_s: float
    rotary_counts_per_s: float
    knee_counts_per_s: float
    load_cell_N: float
    """The foot's load cell as it reads, its offset included (homing tares it)."""
    limit_switches: int
    """The switches that read closed: UPPER_SWITCH_BIT | LOWER_SWITCH_BIT |
    ROTARY_HOME_SWITCH_BIT."""
    time_ns: int
    """When the sensors were sampled, on the backend's clock `TestRobotBackend.now_ns`."""


@dataclass(frozen=True, slots=True)
class RobotSensorLayout:
    """What the server must know of the robot's sensors to turn counts into joints and
    to home: each encoder's step and where the switches sit (in the paper's q1, q2)."""

    vertical_m_per_count: float
    """Lead / (4 x lines) at the carriage."""
    rotary_rad_per_count: float
    """2 pi / (4 x lines x gear ratio) at the thigh."""
    knee_rad_per_count: float
    """2 pi / (4 x lines) at the knee."""
    upper_switch_m: float
    """q1 at which the upper end switch closes (it reads closed above it, q1 less)."""
    lower_switch_m: float
    """q1 at which the lower end switch closes (closed below it, q1 more)."""
    rotary_home_switch_rad: float
    """q2 at which the rotary home switch closes (closed for q2 beyond it)."""


class TestRobotBackend(Protocol):
    """The hip test robot's hardware boundary: read the sensors, write two voltages.

    open, then per tick `read` once, `command_voltages` once, then `advance` (a
    simulator lets its plant run; on hardware time passes by itself), then close, which
    leaves both amplifiers at zero with their servo off. Used as a context manager.
    """

    @property
    def kind(self) -> str:
        """ "sim" (or a hardware backend's name): what the status reports as the drivers."""
        ...

    @property
    def params(self) -> TestRobotParams:
        """The robot's nominal parameters (Table 1 of Richter et al.)."""
        ...

    @property
    def layout(self) -> RobotSensorLayout: ...

    @property
    def faults(self) -> tuple[str, ...]:
        """The fault drills `inject` takes ("none" clears); empty on hardware."""
        ...

    def inject(self, fault: str) -> None:
        """One of `faults`; ValueError naming them for anything else."""
        ...

    def open(self) -> None: ...

    def read(self) -> RobotReadings:
        """The newest reading; never waits."""
        ...

    def command_voltages(self, u1_V: float, u2_V: float) -> None:
        """The amplifiers' analog inputs for this period (saturated at their ranges)."""
        ...

    def set_amplifiers_enabled(self, enabled: bool) -> None:
        """The amplifiers' servo-on: off, they give no torque whatever the voltages, the
        vertical motor's holding brake is applied and the worm gear holds the thigh."""
        ...

    def set_treadmill_speed(self, speed_m_s: float) -> None:
        """The belt's commanded speed, V_H of eq. (17)-(18), belt towards -x0."""
        ...

    def advance(self, dt_s: float) -> None:
        """Let dt_s pass with the voltages held."""
        ...

    def now_ns(self) -> int:
        """The clock of the readings' `time_ns`."""
        ...

    def close(self) -> None: ...

    def __enter__(self) -> Self: ...

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None: ...


# --- the biarticular prosthesis on the hip test robot (docs/testrobot.md) -----------------


@dataclass(frozen=True, slots=True)
class ProsthesisFoot:
    """The prosthesis below the robot's knee, in the foot's frame at alpha = 0: what the
    robot's references over a foot and a console's drawing need."""

    ankle_from_knee_m: float
    """Knee axis to ankle axis."""
    ankle_height_m: float
    """Ankle axis above the sole."""
    heel_back_m: float
    """The heel's contact point behind the ankle axis."""
    toe_forward_m: float
    """The toe's contact point ahead of the ankle axis."""


class ProsthesisRobotBackend(TestRobotBackend, Protocol):
    """The hip test robot carrying the biarticular prosthesis: the robot's boundary, and
    the prosthesis's devices as a `RigBackend` offers them (the same roles, so the bypass
    rig's control stack reads them unchanged). Per tick: `read` the robot and the
    `devices` once, `command_voltages` and both drives' `command_current` once, then
    `advance`; close leaves both amplifiers and both drives at zero."""

    @property
    def devices(self) -> RigDevices: ...

    @property
    def ankle(self) -> AnkleProsthesisParams:
        """The ankle SEA's nominal parameters."""
        ...

    @property
    def bowden(self) -> BowdenActuatorParams: ...

    @property
    def foot(self) -> ProsthesisFoot: ...
