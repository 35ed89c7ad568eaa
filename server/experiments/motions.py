"""The small motions experiments are made of: holding still, coming back to rest, a
force cascade. Gains follow from the nominal parameters, so they suit any rig near them.
Dataflow position: `step controllers`, in the experiment state.
"""

from __future__ import annotations

import math

from server.experiments.context import ExperimentAbortError, ExperimentContext, Program

REST_VELOCITY_rad_s = 5.0
"""A motor turning slower than this (motor side) is at rest."""
REST_HOLD_S = 0.1
"""It must stay at rest this long."""
REST_TIMEOUT_S = 3.0
"""A motor not at rest after this long aborts the experiment."""
_RETURN_BANDWIDTH_rad_s = 2.0 * math.pi * 4.0
"""The prosthesis motor's position loop back to rest: critically damped at 4 Hz."""
_RETURN_TOLERANCE_rad = 3.0
"""Motor angle from rest that counts as back (0.01 rad at the ankle)."""
_BRAKE_BANDWIDTH_rad_s = 2.0 * math.pi * 5.0


def saturate(current_A: float, limit_A: float) -> float:
    return max(-limit_A, min(limit_A, current_A))


def ankle_to_rest(ctx: ExperimentContext, rest_angle_rad: float, limit_A: float) -> Program:
    """The prosthesis motor back to `rest_angle_rad` (motor side) and still there."""
    a = ctx.ankle
    inertia_A_s2 = a.motor_inertia_kg_m2 / a.torque_constant_Nm_per_A
    w = _RETURN_BANDWIDTH_rad_s
    kp, kd = inertia_A_s2 * w * w, 2.0 * inertia_A_s2 * w
    still, needed = 0, ctx.ticks(REST_HOLD_S)
    for _ in range(ctx.ticks(REST_TIMEOUT_S)):
        f = ctx.frame
        error = rest_angle_rad - f.prosthesis_motor_angle_rad
        velocity = f.prosthesis_motor_velocity_rad_s
        at_rest = abs(error) < _RETURN_TOLERANCE_rad and abs(velocity) < REST_VELOCITY_rad_s
        still = still + 1 if at_rest else 0
        if still >= needed:
            return
        yield saturate(kp * error - kd * velocity, limit_A), 0.0
    raise ExperimentAbortError(
        f"the prosthesis motor did not come back to rest within {REST_TIMEOUT_S:g} s "
        f"({ctx.frame.prosthesis_motor_angle_rad - rest_angle_rad:+.0f} rad from it)"
    )


def bowden_to_rest(ctx: ExperimentContext, limit_A: float) -> Program:
    """The Bowden motor braked to a standstill (the cable detached: no position to keep)."""
    b = ctx.bowden
    kd = b.motor_inertia_kg_m2 / b.torque_constant_Nm_per_A * _BRAKE_BANDWIDTH_rad_s
    still, needed = 0, ctx.ticks(REST_HOLD_S)
    for _ in range(ctx.ticks(REST_TIMEOUT_S)):
        velocity = ctx.frame.bowden_motor_velocity_rad_s
        still = still + 1 if abs(velocity) < REST_VELOCITY_rad_s else 0
        if still >= needed:
            return
        yield 0.0, saturate(-kd * velocity, limit_A)
    raise ExperimentAbortError(
        f"the Bowden motor did not come to rest within {REST_TIMEOUT_S:g} s "
        f"({ctx.frame.bowden_motor_velocity_rad_s:.0f} rad/s)"
    )


def hold_zero(ctx: ExperimentContext, duration_s: float) -> Program:
    """Zero current for a while: the rig settles."""
    for _ in range(ctx.ticks(duration_s)):
        yield 0.0, 0.0


class ForceCascade:
    """The paper's conservatively tuned cascade for the cable (sec. 3.2): an outer P
    loop on the force gives a motor velocity, an inner PI loop on it gives the current.
    The outer loop closes at about 2-4 Hz on the cable's 10-20 N per motor rad, the
    inner one at about 25 Hz."""

    __slots__ = (
        "_force_gain",
        "_integral_gain",
        "_limit_A",
        "_period_s",
        "_velocity_gain",
        "integrator_A",
    )

    def __init__(self, ctx: ExperimentContext, limit_A: float) -> None:
        b = ctx.bowden
        inertia_A_s2 = b.motor_inertia_kg_m2 / b.torque_constant_Nm_per_A
        self._force_gain = 1.5
        """rad/s of motor velocity per N of force error."""
        self._velocity_gain = inertia_A_s2 * 150.0
        self._integral_gain = self._velocity_gain * 20.0
        self._period_s = ctx.period_s
        self._limit_A = limit_A
        self.integrator_A = 0.0

    def current_A(self, force_ref_N: float, force_N: float, velocity_rad_s: float) -> float:
        velocity_ref = self._force_gain * (force_ref_N - force_N)
        error = velocity_ref - velocity_rad_s
        unlimited = self._velocity_gain * error + self.integrator_A
        if abs(unlimited) < self._limit_A:  # conditional integration: no wind-up
            self.integrator_A += self._integral_gain * error * self._period_s
        return saturate(unlimited, self._limit_A)
