"""Safety of the loop: current limits, end-stop ramp-down and the faults that latch.

Every check runs in the loop process, every tick, after the controllers and before the
currents reach the drives. `SafetyGate.apply` is the last thing a current passes: it
zeroes it unless the rig is enabled, scales down what would push the ankle further into
an end stop over the last `end_stop_ramp_rad`, and saturates it at the drive's limit.
`SafetyGate.check` turns a bad tick into a fault code; the state machine
(server/rig_state.py) latches it with zero current until an explicit reset.
Allocation-light: plain floats, no objects made per tick.
Dataflow position: `write commands`, between the controllers and the drives.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from contract.states import FaultCode
from drivers.interfaces import AnkleProsthesisParams
from server.control.sea_controller import saturate_current
from server.sensing import SensorFrame


@dataclass(frozen=True, slots=True)
class SafetyLimits:
    """What the server enforces; a rig config (RIG.toml, [safety]) may tighten it."""

    prosthesis_torque_limit_Nm: float = 250.0
    """|M_P| beyond this faults; the SEA can make about 300 Nm, a 120 kg user at
    1.6 m/s needs about 190 Nm."""
    bowden_force_limit_N: float = 2000.0
    """F_B beyond this faults; the drive's current limit gives about 1900 N."""
    ankle_range_margin_rad: float = math.radians(3.0)
    """An ankle reading this far past an end stop is a sensor fault, not an angle."""
    end_stop_ramp_rad: float = math.radians(5.0)
    """Over the last 5 deg before an end stop, current that pushes into it fades to 0."""
    stale_after_s: float = 0.005
    """A device is stale when it gave no new sample at any of the ticks in this time
    (5 ticks of 1 ms): counted in ticks, not read off the clock, so a tick that woke late
    is the loop's (`overruns`), not a device that has had no SYNC to answer since."""
    max_consecutive_overruns: int = 5
    overrun_threshold_s: float = 0.0005
    """A tick that wakes later than this after its deadline is an overrun."""
    stall_limit_s: float = 0.020
    """One wake-up this late while currents flow latches `overruns` at once: for that
    long the drives held the last current with nobody watching."""
    deadman_timeout_s: float | None = None
    """Fault when every operator console's heartbeat has been gone this long; None: off."""

    def __post_init__(self) -> None:
        for name in (
            "prosthesis_torque_limit_Nm",
            "bowden_force_limit_N",
            "ankle_range_margin_rad",
            "end_stop_ramp_rad",
            "stale_after_s",
            "overrun_threshold_s",
            "stall_limit_s",
        ):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise ValueError(f"{name} must be a number, got {value!r}")
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"{name} must be a positive number, got {value!r}")
        overruns: object = self.max_consecutive_overruns
        if isinstance(overruns, bool) or not isinstance(overruns, int) or overruns < 1:
            raise ValueError(
                f"max_consecutive_overruns must be a whole number >= 1, got {overruns!r}"
            )
        timeout: object = self.deadman_timeout_s
        if timeout is not None and (
            isinstance(timeout, bool)
            or not isinstance(timeout, int | float)
            or not (math.isfinite(timeout) and timeout > 0.0)
        ):
            raise ValueError(
                f"deadman_timeout_s must be a positive number or absent, got {timeout!r}"
            )


class SafetyGate:
    """The per-tick checks and the last stage of every motor current."""

    __slots__ = (
        "_ankle_max_rad",
        "_ankle_min_rad",
        "_bowden_limit_A",
        "_limits",
        "_prosthesis_limit_A",
        "_stale_ticks",
        "consecutive_overruns",
        "enabled",
        "fault_detail",
        "output_scale",
    )

    def __init__(
        self,
        limits: SafetyLimits,
        ankle: AnkleProsthesisParams,
        prosthesis_current_limit_A: float,
        bowden_current_limit_A: float,
        period_s: float = 0.001,
    ) -> None:
        self._limits = limits
        self._stale_ticks = max(1, int(limits.stale_after_s / period_s + 1e-9))
        """The ticks in a row without a new sample that `stale_after_s` spans."""
        self._ankle_min_rad = ankle.ankle_min_rad
        self._ankle_max_rad = ankle.ankle_max_rad
        self._prosthesis_limit_A = prosthesis_current_limit_A
        self._bowden_limit_A = bowden_current_limit_A
        self.enabled = False
        """Currents pass only while the state machine says running or stopping."""
        self.output_scale = 1.0
        """1 while running; the stop ramp takes it to 0."""
        self.consecutive_overruns = 0
        self.fault_detail = ""

    def apply(self, prosthesis_A: float, bowden_A: float, f: SensorFrame) -> tuple[float, float]:
        """The currents the drives get: gated, ramped near the end stops, saturated."""
        if not self.enabled:
            return 0.0, 0.0
        scale = self.output_scale
        prosthesis_A *= scale
        bowden_A *= scale
        ramp = self._limits.end_stop_ramp_rad
        alpha = f.ankle_angle_rad
        # plantarflexion end stop: positive (plantarflexing) currents of both actuators fade
        to_plantar_stop = alpha - self._ankle_min_rad
        if to_plantar_stop < ramp:
            fade = max(to_plantar_stop, 0.0) / ramp
            if prosthesis_A > 0.0:
                prosthesis_A *= fade
            if bowden_A > 0.0:
                bowden_A *= fade
        # dorsiflexion end stop: the prosthesis's negative (dorsiflexing) current fades
        to_dorsal_stop = self._ankle_max_rad - alpha
        if to_dorsal_stop < ramp and prosthesis_A < 0.0:
            prosthesis_A *= max(to_dorsal_stop, 0.0) / ramp
        return (
            saturate_current(prosthesis_A, self._prosthesis_limit_A),
            saturate_current(bowden_A, self._bowden_limit_A),
        )

    def check(
        self,
        f: SensorFrame,
        lateness_s: float,
        oldest_age_s: float,
        oldest_device: str,
        missed_ticks: int,
    ) -> FaultCode | None:
        """The fault this tick shows, if any; `fault_detail` says what exactly.

        `oldest_age_s` is the age of the oldest reading of this tick, `oldest_device`
        the device it came from, `missed_ticks` how many reads in a row found nothing new
        of it (server/sensing.py, `SensorReader.oldest_sample`)."""
        return (
            self._check_timing(lateness_s)
            or self._check_readings(f, oldest_age_s, oldest_device, missed_ticks)
            or self._check_limits(f)
        )

    def _check_timing(self, lateness_s: float) -> FaultCode | None:
        limits = self._limits
        if lateness_s <= limits.overrun_threshold_s:
            self.consecutive_overruns = 0
            return None
        self.consecutive_overruns += 1
        if lateness_s > limits.stall_limit_s:
            self.fault_detail = (
                f"the loop woke {lateness_s * 1e3:.1f} ms late "
                f"(stall limit {limits.stall_limit_s * 1e3:.0f} ms)"
            )
            return FaultCode.OVERRUNS
        if self.consecutive_overruns <= limits.max_consecutive_overruns:
            return None
        self.fault_detail = (
            f"{self.consecutive_overruns} consecutive ticks woke more than "
            f"{limits.overrun_threshold_s * 1e6:.0f} us late"
        )
        return FaultCode.OVERRUNS

    def _check_readings(
        self, f: SensorFrame, oldest_age_s: float, oldest_device: str, missed_ticks: int
    ) -> FaultCode | None:
        limit_s = self._limits.stale_after_s
        # first: a stale device's value is no reading
        if missed_ticks >= self._stale_ticks:
            self.fault_detail = (
                f"{oldest_device}: newest sample is {oldest_age_s * 1e3:.1f} ms old, "
                f"none new in {missed_ticks} ticks (limit {limit_s * 1e3:.1f} ms)"
            )
            return FaultCode.STALE_SENSOR
        for name in _FRAME_FIELDS:
            if not math.isfinite(getattr(f, name)):
                self.fault_detail = f"{name} is {getattr(f, name)!r}"
                return FaultCode.NON_FINITE_SENSOR
        # the angle before the torque: an encoder off its range makes the torque absurd too
        margin = self._limits.ankle_range_margin_rad
        alpha = f.ankle_angle_rad
        if not self._ankle_min_rad - margin <= alpha <= self._ankle_max_rad + margin:
            self.fault_detail = (
                f"ankle angle {math.degrees(alpha):.1f} deg outside the end stops "
                f"[{math.degrees(self._ankle_min_rad):.0f}, "
                f"{math.degrees(self._ankle_max_rad):.0f}] deg"
            )
            return FaultCode.ANKLE_RANGE
        return None

    def _check_limits(self, f: SensorFrame) -> FaultCode | None:
        limits = self._limits
        if abs(f.prosthesis_torque_Nm) > limits.prosthesis_torque_limit_Nm:
            self.fault_detail = (
                f"prosthesis torque {f.prosthesis_torque_Nm:.1f} Nm beyond "
                f"{limits.prosthesis_torque_limit_Nm:g} Nm"
            )
            return FaultCode.TORQUE_LIMIT
        if f.bowden_force_N > limits.bowden_force_limit_N:
            self.fault_detail = (
                f"cable force {f.bowden_force_N:.0f} N beyond {limits.bowden_force_limit_N:g} N"
            )
            return FaultCode.CABLE_FORCE_LIMIT
        return None


_FRAME_FIELDS = (
    "ankle_angle_rad",
    "knee_angle_rad",
    "prosthesis_torque_Nm",
    "prosthesis_velocity_rad_s",
    "prosthesis_current_A",
    "bowden_force_N",
    "bowden_velocity_m_s",
    "bowden_current_A",
    "shank_angular_velocity_rad_s",
)
"""The readings of a SensorFrame that come straight from devices."""
