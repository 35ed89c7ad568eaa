"""Homing the hip test robot: finding where its incremental encoders' zero lies.

The encoders count from where the robot was powered up; sec. 2.2 of Richter et al. 2014
establishes the absolute reference of each stage with a limit switch. `Homing` is a block
with one input (the readings) and one output (two voltages) that, in turn:

1. drives the carriage up at `vertical_seek` onto the upper end switch, backs off
   `vertical_backoff` below where it opened again, and approaches once more at
   `vertical_approach`, so slowly (a third of a count a tick) that the tick at which the
   switch closes is the count at which it closes: that count is q1 = the switch's known
   position. The carriage then holds just below the switch, the foot far above the belt;
2. the same for the thigh on the rotary home switch (q2 grows towards it);
3. swings the thigh to `KNEE_ZERO_THIGH_BACK_rad` behind hanging, where gravity holds
   the straight shank on the knee's extension stop (a prosthesis's foot, its centre of
   mass ahead of the ankle, would flex a hanging knee off it), and waits for the knee
   to be still: that count is q3 = 0, and the load cell's mean over the wait, the foot
   in the air, is its tare;
4. moves both stages to the start pose (the references at phase 0) and is done.

A switch not found within its stage's travel (or search range), one that does not open
when backed off, or a step that outlasts its time fails with a reason that names it
(the loop latches FaultCode.HOMING_FAILED). Every move is a reference for the
sliding-mode law of eq. (23) (`SlidingModeController`), in the encoders' raw frame
(counts x step from power-up) until each stage's zero is known.
Dataflow position: readings in -> `Homing.step` -> (u1, u2, status) out, in place of the
walking controllers while the robot homes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum, StrEnum

from contract.testrobot import ROTARY_LIMIT_SWITCH, UPPER_LIMIT_SWITCH
from drivers.interfaces import RobotReadings, RobotSensorLayout
from server.testrobot.moves import Quintic, move_duration_s
from server.testrobot.sliding_mode import SlidingModeController, SlidingModeInputs

KNEE_ZERO_THIGH_BACK_rad = math.radians(20.0)
"""Where the knee's zero is taken: the thigh this far behind hanging, so that the shank's
weight presses the knee onto its extension stop with m_3 g c_3 sin(20 deg), 2.5 Nm for
Table 1's leg and 3.5 Nm with the prosthesis, against the prosthesis's foot's 0.4 Nm
that flexes a hanging knee off it; inside the 40 deg to the rotary home switch."""


class HomingStatus(Enum):
    RUNNING = "running"
    DONE = "done"
    FAILED = "failed"


class HomingStep(StrEnum):
    """Where homing is; the loop reports it when homing ends."""

    VERTICAL_SEEK = "vertical seek"
    VERTICAL_BACKOFF = "vertical back-off"
    VERTICAL_APPROACH = "vertical approach"
    ROTARY_SEEK = "rotary seek"
    ROTARY_BACKOFF = "rotary back-off"
    ROTARY_APPROACH = "rotary approach"
    TO_HANGING = "to hanging"
    SETTLE = "knee settle"
    TO_START = "to start pose"
    DONE = "done"
    FAILED = "failed"


@dataclass(frozen=True, slots=True)
class HomingSettings:
    """Speeds, distances and time limits of homing (all chosen)."""

    vertical_seek_m_per_s: float = 0.04
    """Up onto the switch: the 305 mm of travel in under 8 s."""
    vertical_backoff_m: float = 0.002
    vertical_approach_m_per_s: float = 0.001
    """1 um a tick at 1 kHz, a third of the encoder's 3.2 um count."""
    vertical_hold_below_switch_m: float = 0.005
    """Where the carriage waits once its zero is known: the switch open again."""
    rotary_seek_rad_per_s: float = 0.4
    rotary_backoff_rad: float = 0.01
    rotary_approach_rad_per_s: float = 0.005
    """5 urad a tick, a quarter of the encoder's 20 urad count at the thigh."""
    rotary_search_rad: float = 1.2
    """The home switch must close within this of where the thigh started (it starts
    hanging, 0.7 rad from the switch)."""
    clear_limit_m: float = 0.02
    """A vertical back-off this long with the switch still closed: it is stuck."""
    clear_limit_rad: float = 0.1
    move_peak_m_per_s: float = 0.1
    move_peak_rad_per_s: float = 0.6
    settle_s: float = 0.5
    """The knee still for this long: its zero and the load cell's tare are taken."""
    settle_limit_s: float = 5.0
    step_margin: float = 1.5
    """Each seek or approach may take this times its distance over its speed, plus 1 s."""


@dataclass(frozen=True, slots=True)
class RobotZero:
    """What homing found: joint = counts x step + offset, and the load cell's tare."""

    vertical_offset_m: float = 0.0
    rotary_offset_rad: float = 0.0
    knee_offset_rad: float = 0.0
    load_cell_tare_N: float = 0.0

    def joints(
        self, r: RobotReadings, layout: RobotSensorLayout
    ) -> tuple[float, float, float, float, float, float]:
        """q1, q1', q2, q2', q3 and the tared load cell of one reading."""
        s1, s2, s3 = (
            layout.vertical_m_per_count,
            layout.rotary_rad_per_count,
            layout.knee_rad_per_count,
        )
        return (
            r.vertical_counts * s1 + self.vertical_offset_m,
            r.vertical_counts_per_s * s1,
            r.rotary_counts * s2 + self.rotary_offset_rad,
            r.rotary_counts_per_s * s2,
            r.knee_counts * s3 + self.knee_offset_rad,
            r.load_cell_N - self.load_cell_tare_N,
        )


UNHOMED = RobotZero()
"""Before homing: joints counted from power-up, the load cell raw."""


class _Stage:
    """One stage's seek, back-off and approach onto its switch, in its raw frame.

    `direction` is the sign of the raw position's change towards the switch.
    """

    def __init__(
        self,
        name: str,
        bit: int,
        direction: float,
        seek: float,
        backoff: float,
        approach: float,
        search: float,
        clear_limit: float,
        margin: float,
        unit: str,
    ) -> None:
        self.name, self.bit, self.direction, self.unit = name, bit, direction, unit
        self.seek, self.backoff, self.approach = seek, backoff, approach
        self.search, self.clear_limit, self.margin = search, clear_limit, margin
        self.step = "seek"
        self.reference = 0.0
        self.rate = 0.0
        self.started_at = 0.0
        self.step_time_s = 0.0
        self.opened_at: float | None = None
        self.latched: float | None = None
        """The raw position at which the switch closed on the slow approach."""

    def begin(self, position: float, closed: bool) -> None:
        self.reference = self.started_at = position
        self.step = "backoff" if closed else "seek"
        self.step_time_s = 0.0
        self.opened_at = None if closed else position

    def limit_s(self, distance: float, speed: float) -> float:
        return self.margin * distance / speed + 1.0

    def advance(self, position: float, closed: bool, dt_s: float) -> str:
        """Move the reference one tick; "" while going, "latched", or why it failed."""
        self.step_time_s += dt_s
        if self.step == "seek":
            return self._seek(closed, dt_s)
        if self.step == "backoff":
            return self._backoff(closed, dt_s)
        if self.step == "approach":
            return self._approach(position, closed, dt_s)
        return ""

    def _seek(self, closed: bool, dt_s: float) -> str:
        if closed:
            self.step, self.step_time_s, self.opened_at, self.rate = "backoff", 0.0, None, 0.0
            return ""
        self.rate = self.direction * self.seek
        self.reference += self.rate * dt_s
        if self.direction * (self.reference - self.started_at) > self.search:
            return (
                f"the {self.name} switch did not close within {self.search:g} {self.unit} "
                "of where the stage started"
            )
        if self.step_time_s > self.limit_s(self.search, self.seek):
            return f"the {self.name} switch was not reached within {self.step_time_s:.1f} s"
        return ""

    def _backoff(self, closed: bool, dt_s: float) -> str:
        """Away from the switch until it opens, then `backoff` further."""
        if not closed and self.opened_at is None:
            self.opened_at = self.reference
        away = -self.direction
        if self.opened_at is not None and away * (self.reference - self.opened_at) >= self.backoff:
            self.rate = 0.0
            self.step, self.step_time_s = "approach", 0.0
            return ""
        if self.opened_at is None and self.step_time_s * self.seek > self.clear_limit:
            return (
                f"the {self.name} switch stays closed {self.clear_limit:g} {self.unit} "
                "away from it (stuck)"
            )
        self.rate = away * self.seek
        self.reference += self.rate * dt_s
        return ""

    def _approach(self, position: float, closed: bool, dt_s: float) -> str:
        if closed:
            self.latched = position
            self.rate = 0.0
            self.step = "latched"
            return "latched"
        self.rate = self.direction * self.approach
        self.reference += self.rate * dt_s
        if self.step_time_s > self.limit_s(2.0 * self.backoff, self.approach):
            return f"the {self.name} switch did not close again on the slow approach"
        return ""


class Homing:
    """The homing sequence as a block: `step(readings, dt_s) -> (u1_V, u2_V, status)`.

    `start_pose_m_rad` is (q1, q2) of the references at phase 0, where it ends.
    """

    def __init__(
        self,
        layout: RobotSensorLayout,
        controller: SlidingModeController,
        start_pose_m_rad: tuple[float, float],
        settings: HomingSettings | None = None,
        time_limit_s: float = 90.0,
    ) -> None:
        s = HomingSettings() if settings is None else settings
        self.layout = layout
        self.settings = s
        self.controller = controller
        self.start_pose = start_pose_m_rad
        self.time_limit_s = time_limit_s
        # q1 grows downwards: the upper switch lies towards raw q1 decreasing
        self._vertical = _Stage(
            "upper", UPPER_LIMIT_SWITCH, -1.0, s.vertical_seek_m_per_s, s.vertical_backoff_m,
            s.vertical_approach_m_per_s, 1.1 * (layout.lower_switch_m - layout.upper_switch_m),
            s.clear_limit_m, s.step_margin, "m",
        )  # fmt: skip
        self._rotary = _Stage(
            "rotary home", ROTARY_LIMIT_SWITCH, 1.0, s.rotary_seek_rad_per_s,
            s.rotary_backoff_rad, s.rotary_approach_rad_per_s, s.rotary_search_rad,
            s.clear_limit_rad, s.step_margin, "rad",
        )  # fmt: skip
        self.step_name = HomingStep.VERTICAL_SEEK
        self.failure = ""
        self.result: RobotZero | None = None
        self._time_s = 0.0
        self._begun = False
        self._offsets = [0.0, 0.0]
        self._moves: tuple[Quintic, Quintic] | None = None
        self._move_time_s = 0.0
        self._hold = [0.0, 0.0]
        """The references of a stage that holds still: raw q1, raw q2."""
        self._settle_time_s = 0.0
        self._still_s = 0.0
        self._tare_sum = 0.0
        self._knee_sum = 0
        self._window_count = 0
        self._tare_n = 0

    def step(self, r: RobotReadings, dt_s: float) -> tuple[float, float, HomingStatus]:
        """One tick of homing: the voltages, and whether it is done or has failed."""
        layout = self.layout
        q1 = r.vertical_counts * layout.vertical_m_per_count
        q2 = r.rotary_counts * layout.rotary_rad_per_count
        w1 = r.vertical_counts_per_s * layout.vertical_m_per_count
        w2 = r.rotary_counts_per_s * layout.rotary_rad_per_count
        bits = r.limit_switches
        if not self._begun:
            self._begun = True
            self._hold = [q1, q2]
            self._vertical.begin(q1, bool(bits & UPPER_LIMIT_SWITCH))
            self.step_name = (
                HomingStep.VERTICAL_BACKOFF
                if self._vertical.step == "backoff"
                else HomingStep.VERTICAL_SEEK
            )
        self._time_s += dt_s
        if self._time_s > self.time_limit_s:
            return self._fail(f"homing took longer than {self.time_limit_s:g} s")
        refs = self._references(q1, q2, w1, w2, r, dt_s)
        if isinstance(refs, str):
            return self._fail(refs)
        if self.step_name is HomingStep.DONE:
            return 0.0, 0.0, HomingStatus.DONE
        (p1, v1, a1), (p2, v2, a2) = refs
        out = self.controller.step(SlidingModeInputs(p1, v1, a1, p2, v2, a2, q1, w1, q2, w2), dt_s)
        return out.vertical_V, out.rotary_V, HomingStatus.RUNNING

    # the sequence -----------------------------------------------------------------------

    def _references(
        self, q1: float, q2: float, w1: float, w2: float, r: RobotReadings, dt_s: float
    ) -> tuple[tuple[float, float, float], tuple[float, float, float]] | str:
        """Both stages' raw references this tick, or why homing failed."""
        s, layout = self.settings, self.layout
        step = self.step_name
        bits = r.limit_switches
        vertical, rotary = self._vertical, self._rotary
        if step in (HomingStep.VERTICAL_SEEK, HomingStep.VERTICAL_BACKOFF,
                    HomingStep.VERTICAL_APPROACH):  # fmt: skip
            why = vertical.advance(q1, bool(bits & UPPER_LIMIT_SWITCH), dt_s)
            self.step_name = _STEPS[vertical.step] if vertical.step != "latched" else step
            if why == "latched":
                assert vertical.latched is not None
                self._offsets[0] = layout.upper_switch_m - vertical.latched
                hold = vertical.latched + s.vertical_hold_below_switch_m
                self._start_move(vertical.reference, hold, s.move_peak_m_per_s)
                rotary.begin(q2, bool(bits & ROTARY_LIMIT_SWITCH))
                self.step_name = _ROTARY_STEPS[rotary.step]
            elif why:
                return why
            return (vertical.reference, vertical.rate, 0.0), (self._hold[1], 0.0, 0.0)
        if step in (HomingStep.ROTARY_SEEK, HomingStep.ROTARY_BACKOFF,
                    HomingStep.ROTARY_APPROACH):  # fmt: skip
            self._move_time_s += dt_s
            first = self._vertical_hold()
            why = rotary.advance(q2, bool(bits & ROTARY_LIMIT_SWITCH), dt_s)
            if why == "latched":
                assert rotary.latched is not None
                self._offsets[1] = layout.rotary_home_switch_rad - rotary.latched
                hanging = math.pi / 2.0 + KNEE_ZERO_THIGH_BACK_rad - self._offsets[1]
                self._hold[0] = first[0]
                self._moves = (
                    Quintic(first[0], 0.0, 0.0, first[0], 1e-3),
                    Quintic(rotary.reference, 0.0, 0.0, hanging, move_duration_s(
                        hanging - rotary.reference, s.move_peak_rad_per_s, 0.5)),
                )  # fmt: skip
                self._move_time_s = 0.0
                self.step_name = HomingStep.TO_HANGING
            elif why:
                return why
            else:
                self.step_name = _ROTARY_STEPS[rotary.step]
            return first, (rotary.reference, rotary.rate, 0.0)
        if step is HomingStep.TO_HANGING or step is HomingStep.TO_START:
            moves = self._moves
            assert moves is not None
            self._move_time_s += dt_s
            t = self._move_time_s
            a, b = moves[0].at(t), moves[1].at(t)
            if t >= max(moves[0].duration_s, moves[1].duration_s) + 0.2:
                if step is HomingStep.TO_HANGING:
                    self.step_name = HomingStep.SETTLE
                else:
                    self.step_name = HomingStep.DONE
            return a, b
        return self._settle(r, dt_s)

    def _vertical_hold(self) -> tuple[float, float, float]:
        moves = self._moves
        if moves is None:
            return self._hold[0], 0.0, 0.0
        return moves[0].at(self._move_time_s)

    def _start_move(self, start: float, end: float, peak: float) -> None:
        """The carriage's move just after its zero: the rotary stage holds meanwhile."""
        duration = move_duration_s(end - start, peak, 0.3)
        self._moves = (Quintic(start, 0.0, 0.0, end, duration), Quintic(0.0, 0.0, 0.0, 0.0, 1.0))
        self._move_time_s = 0.0

    def _settle(
        self, r: RobotReadings, dt_s: float
    ) -> tuple[tuple[float, float, float], tuple[float, float, float]] | str:
        s, layout = self.settings, self.layout
        moves = self._moves
        assert moves is not None
        hold = (moves[0].end, 0.0, 0.0), (moves[1].end, 0.0, 0.0)
        self._settle_time_s += dt_s
        # still: the knee's count within one of where the window began (it may sit on an
        # edge and flicker between two counts)
        if self._tare_n and abs(r.knee_counts - self._window_count) <= 1:
            self._still_s += dt_s
        else:
            self._window_count = r.knee_counts
            self._still_s, self._tare_sum, self._knee_sum, self._tare_n = 0.0, 0.0, 0, 0
        self._tare_sum += r.load_cell_N
        self._knee_sum += r.knee_counts
        self._tare_n += 1
        if self._still_s >= s.settle_s:
            # a count spans [c, c + 1): its middle is the best guess of where the knee is
            knee_count = self._knee_sum / self._tare_n + 0.5
            knee_offset = -knee_count * layout.knee_rad_per_count
            self.result = RobotZero(
                self._offsets[0], self._offsets[1], knee_offset, self._tare_sum / self._tare_n
            )
            q1_start, q2_start = self.start_pose
            raw1, raw2 = q1_start - self._offsets[0], q2_start - self._offsets[1]
            p1, p2 = moves[0].end, moves[1].end
            duration = max(
                move_duration_s(raw1 - p1, s.move_peak_m_per_s, 0.5),
                move_duration_s(raw2 - p2, s.move_peak_rad_per_s, 0.5),
            )
            self._moves = (Quintic(p1, 0.0, 0.0, raw1, duration),
                           Quintic(p2, 0.0, 0.0, raw2, duration))  # fmt: skip
            self._move_time_s = 0.0
            self.step_name = HomingStep.TO_START
        elif self._settle_time_s > s.settle_limit_s:
            return f"the knee did not come to rest within {s.settle_limit_s:g} s"
        return hold

    def _fail(self, why: str) -> tuple[float, float, HomingStatus]:
        self.failure = f"{self.step_name}: {why}"
        self.step_name = HomingStep.FAILED
        return 0.0, 0.0, HomingStatus.FAILED


_STEPS = {
    "seek": HomingStep.VERTICAL_SEEK,
    "backoff": HomingStep.VERTICAL_BACKOFF,
    "approach": HomingStep.VERTICAL_APPROACH,
}
_ROTARY_STEPS = {
    "seek": HomingStep.ROTARY_SEEK,
    "backoff": HomingStep.ROTARY_BACKOFF,
    "approach": HomingStep.ROTARY_APPROACH,
}
