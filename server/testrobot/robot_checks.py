"""The hip test robot's safety checks of one reading, before anything is written.

Each check looks at this tick's reading (and the references the last tick drove to) and
names the first fault it finds: a reading that is not finite, a reading too old, an end
switch closed while the robot walks or stops, a stage too far from its reference, a
ground force beyond the rig's limit. What each applies to depends on the state: idle,
nothing moves, and only a broken reading matters; while homing, the stages run onto
their switches on purpose, so the switches and the tracking are homing's own business.
Dataflow position: after `read sensors`, before the controllers and the write.
"""

from __future__ import annotations

import math

from contract.states import FaultCode, RigState
from contract.testrobot import LOWER_LIMIT_SWITCH, ROTARY_LIMIT_SWITCH, UPPER_LIMIT_SWITCH
from drivers.interfaces import RobotReadings
from server.testrobot.settings import TestRobotSettings

DRIVING = (RigState.HOMING, RigState.RUNNING, RigState.STOPPING)
"""The states in which the amplifiers drive the stages."""
WALKING = (RigState.RUNNING, RigState.STOPPING)
"""The states in which the stages follow the walking references (or the stop's)."""
_SWITCHES = (
    (UPPER_LIMIT_SWITCH, "the upper end switch"),
    (LOWER_LIMIT_SWITCH, "the lower end switch"),
    (ROTARY_LIMIT_SWITCH, "the rotary home switch"),
)


def check_reading(
    settings: TestRobotSettings,
    state: RigState,
    r: RobotReadings,
    age_s: float,
    force_N: float,
    q1_error_m: float,
    q2_error_rad: float,
) -> tuple[FaultCode, str] | None:
    """The first fault in this reading, or None. `force_N` is the tared load cell, the
    errors are the last references minus this reading's joints."""
    found = _broken(r)
    if found is None and state in DRIVING:
        found = _driving(settings, age_s, force_N)
    if found is None and state in WALKING:
        found = _walking(settings, state, r.limit_switches, q1_error_m, q2_error_rad)
    return found


def _broken(r: RobotReadings) -> tuple[FaultCode, str] | None:
    if (
        math.isfinite(r.load_cell_N)
        and math.isfinite(r.vertical_counts_per_s)
        and math.isfinite(r.rotary_counts_per_s)
        and math.isfinite(r.knee_counts_per_s)
    ):
        return None
    return FaultCode.NON_FINITE_SENSOR, (
        f"a reading is not finite (load cell {r.load_cell_N!r} N, rates "
        f"{r.vertical_counts_per_s!r}, {r.rotary_counts_per_s!r}, "
        f"{r.knee_counts_per_s!r} counts/s)"
    )


def _driving(
    settings: TestRobotSettings, age_s: float, force_N: float
) -> tuple[FaultCode, str] | None:
    if not age_s <= settings.stale_after_s:
        return FaultCode.STALE_SENSOR, (
            f"the newest reading is {age_s * 1e3:.1f} ms old "
            f"(limit {settings.stale_after_s * 1e3:.1f} ms)"
        )
    if force_N > settings.ground_force_limit_N:
        return FaultCode.GROUND_FORCE_LIMIT, (
            f"the load cell reads {force_N:.0f} N (limit {settings.ground_force_limit_N:.0f} N)"
        )
    return None


def _walking(
    settings: TestRobotSettings,
    state: RigState,
    switches: int,
    q1_error_m: float,
    q2_error_rad: float,
) -> tuple[FaultCode, str] | None:
    if switches:
        closed = ", ".join(name for bit, name in _SWITCHES if switches & bit)
        return FaultCode.LIMIT_SWITCH, f"{closed} closed while {state}"
    if abs(q1_error_m) > settings.tracking_error_limit_m:
        return FaultCode.TRACKING_ERROR, (
            f"the carriage is {q1_error_m * 1e3:+.1f} mm from its reference "
            f"(limit {settings.tracking_error_limit_m * 1e3:.1f} mm)"
        )
    if abs(q2_error_rad) > settings.tracking_error_limit_rad:
        return FaultCode.TRACKING_ERROR, (
            f"the thigh is {math.degrees(q2_error_rad):+.1f} deg from its reference "
            f"(limit {math.degrees(settings.tracking_error_limit_rad):.1f} deg)"
        )
    return None
