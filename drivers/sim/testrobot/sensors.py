"""The hip test robot's sensors as sec. 2.2 of Richter et al. 2014 has them, simulated.

- Incremental encoders of 1000 lines, read in quadrature (4000 counts per revolution):
  on the ballscrew motor (q1 = counts x lead / 4000, 3.2 um a count), on the rotary motor
  before the 80:1 worm gear (q2 = counts x 2 pi / (4000 x 80), 20 urad a count) and on
  the knee. The paper measures the knee angle (Figs. 9-10) without saying how; chosen: a
  1000-line incremental encoder on the knee axis itself, the same part as the stages'
  (the passive knee has no motor to mount it on), 1.6 mrad a count. Each counts from
  where it was powered up: its reading has an unknown offset, and the edge it starts
  between (a fraction of a count, from the seed), until homing finds the zero.
- The load cell in the foot: the belt's force F_GV (sec. 3.4) plus an offset and white
  noise from a seeded generator; homing tares it with the foot in the air.
- Limit switches: the vertical stage's upper and lower end switches at the ends of its
  12 in of travel (the paper's one switch on the vertical guides is the upper one, the
  homing reference), and the rotary plate's home switch (sec. 2.2). Chosen: the home
  switch closes with the thigh 40 deg extended (q2 = pi/2 + 40 deg), beyond the 24 deg of
  the normative gait at 2 m/s, so walking never reaches it and homing the thigh swings
  the leg backwards, its knee on the extension stop, clear of the belt.
Dataflow position: the plant's state in -> `RobotSensors.read` -> `RobotReadings`, the
only thing the server sees of the simulated robot.
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass

from drivers.interfaces import (
    LOWER_SWITCH_BIT,
    ROTARY_HOME_SWITCH_BIT,
    UPPER_SWITCH_BIT,
    RobotReadings,
    RobotSensorLayout,
)
from drivers.sim.testrobot.model import RobotState
from drivers.sim.testrobot.params import TestRobotParams

QUADRATURE = 4
"""Counts per encoder line: both edges of both channels."""


@dataclass(frozen=True, slots=True)
class SensorParams:
    """The simulated sensors' values the paper does not give (all chosen)."""

    knee_encoder_lines_per_rev: int = 1000
    """The knee's encoder, on its axis: as the stages' (sec. 2.2 names 1000 lines)."""
    upper_switch_m: float = -0.1
    """q1 of the upper end switch: the top of travel (contract.testrobot.RobotGeometry)."""
    rotary_home_switch_rad: float = math.pi / 2.0 + math.radians(40.0)
    """q2 of the home switch: the thigh 40 deg extended, beyond any normative gait."""
    load_cell_noise_N: float = 1.5
    """Standard deviation of the load cell's white noise."""
    load_cell_offset_N: float = 14.0
    """What the load cell reads unloaded, before homing tares it."""


class IncrementalEncoder:
    """Counts of a quadrature encoder at `step` joint units a count, from power-up.

    `start_fraction` is where between two edges the encoder was powered up (0 to 1):
    the first edge comes after (1 - start_fraction) of a count. A drill can make it lose
    counts (`slip_counts`, a slipping coupling) or stop counting (`stuck_at`).
    """

    __slots__ = ("_origin", "_start_fraction", "slip_counts", "step", "stuck_at")

    def __init__(self, step: float, power_up_position: float, start_fraction: float) -> None:
        self.step = step
        self._origin = power_up_position
        self._start_fraction = start_fraction
        self.slip_counts = 0
        self.stuck_at: int | None = None

    def true_counts(self, position: float) -> float:
        """The unquantised count at a joint position, no drill (for tests: the truth)."""
        return (position - self._origin) / self.step + self._start_fraction

    def counts(self, position: float) -> int:
        """The count the encoder reads at a joint position: whole counts only."""
        if self.stuck_at is not None:
            return self.stuck_at
        counted = math.floor((position - self._origin) / self.step + self._start_fraction)
        return counted + self.slip_counts


class RobotSensors:
    """The three encoders, the load cell and the three switches, read together."""

    def __init__(
        self,
        params: TestRobotParams,
        sensors: SensorParams,
        power_up: RobotState,
        seed: int,
    ) -> None:
        self.params = params
        self.sensor_params = sensors
        rng = random.Random(seed)
        lead, gear = params.ballscrew_lead_m_per_rev, params.rotary_gear_ratio
        self.layout = RobotSensorLayout(
            vertical_m_per_count=lead / (QUADRATURE * params.vertical_encoder_lines_per_rev),
            rotary_rad_per_count=2.0
            * math.pi
            / (QUADRATURE * params.rotary_encoder_lines_per_rev * gear),
            knee_rad_per_count=2.0 * math.pi / (QUADRATURE * sensors.knee_encoder_lines_per_rev),
            upper_switch_m=sensors.upper_switch_m,
            lower_switch_m=sensors.upper_switch_m + params.vertical_travel_m,
            rotary_home_switch_rad=sensors.rotary_home_switch_rad,
        )
        layout = self.layout
        self.vertical = IncrementalEncoder(layout.vertical_m_per_count, power_up.q1_m, rng.random())
        self.rotary = IncrementalEncoder(layout.rotary_rad_per_count, power_up.q2_rad, rng.random())
        self.knee = IncrementalEncoder(layout.knee_rad_per_count, power_up.q3_rad, rng.random())
        self._noise = random.Random(rng.getrandbits(64))
        self._previous: tuple[int, int, int, int] | None = None
        """Counts and time of the previous reading, for the rates."""
        self._rates = (0.0, 0.0, 0.0)
        self.forced_closed = 0
        """Switch bits a drill holds closed."""
        self.forced_open = 0
        """Switch bits a drill holds open (a dead switch)."""
        self.load_cell_override_N: float | None = None
        """What a drill makes the load cell read instead (NaN, an overload)."""

    def switches(self, state: RobotState) -> int:
        """The switch bits that read closed in a state."""
        layout = self.layout
        bits = 0
        if state.q1_m <= layout.upper_switch_m:
            bits |= UPPER_SWITCH_BIT
        if state.q1_m >= layout.lower_switch_m:
            bits |= LOWER_SWITCH_BIT
        if state.q2_rad >= layout.rotary_home_switch_rad:
            bits |= ROTARY_HOME_SWITCH_BIT
        return (bits | self.forced_closed) & ~self.forced_open

    def load_cell_N(self, contact_force_N: float) -> float:
        """What the load cell reads under the belt's force: offset and noise added."""
        if self.load_cell_override_N is not None:
            return self.load_cell_override_N
        s = self.sensor_params
        return contact_force_N + s.load_cell_offset_N + self._noise.gauss(0.0, s.load_cell_noise_N)

    def read(self, state: RobotState, contact_force_N: float, time_ns: int) -> RobotReadings:
        """Sample every sensor at once; rates by difference since the previous reading."""
        c1 = self.vertical.counts(state.q1_m)
        c2 = self.rotary.counts(state.q2_rad)
        c3 = self.knee.counts(state.q3_rad)
        previous = self._previous
        if previous is not None and time_ns > previous[3]:
            per_s = 1e9 / (time_ns - previous[3])
            self._rates = ((c1 - previous[0]) * per_s, (c2 - previous[1]) * per_s,
                           (c3 - previous[2]) * per_s)  # fmt: skip
        self._previous = (c1, c2, c3, time_ns)
        r1, r2, r3 = self._rates
        return RobotReadings(
            vertical_counts=c1,
            rotary_counts=c2,
            knee_counts=c3,
            vertical_counts_per_s=r1,
            rotary_counts_per_s=r2,
            knee_counts_per_s=r3,
            load_cell_N=self.load_cell_N(contact_force_N),
            limit_switches=self.switches(state),
            time_ns=time_ns,
        )
