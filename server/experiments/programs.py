"""The experiments of sec. 3 of Zeiss et al. 2020, one program per part.

- `ankle_steps`: current steps i_P = I sigma(t) of three heights, each way, with the foot
  free (eq. 3): each from rest, cut when the ankle nears its range, then back to rest.
- `bowden_steps`: the same for the Bowden actuator with the cable detached (eq. 5).
- `cable_spring`: standing still, the force cascade tracks triangles of cable force
  while the prosthesis holds zero torque; one part per knee pose (eq. 7, Fig. 5).
Each program starts where the part's pose left the rig, and ends at rest at zero current.
Dataflow position: `step controllers`, in the experiment state.
"""

from __future__ import annotations

from server.experiments.catalogue import (
    ANKLE_STEP_FRACTIONS,
    ANKLE_STEP_S,
    BOWDEN_STEP_S,
    CABLE_PRETENSION_N,
    CABLE_RAMP_S,
    CABLE_REPETITIONS,
    ANKLE_EXCURSION_rad,
)
from server.experiments.context import ExperimentAbortError, ExperimentContext, Program
from server.experiments.motions import (
    ForceCascade,
    ankle_to_rest,
    bowden_to_rest,
    hold_zero,
)

SETTLE_S = 0.3
"""Zero current before the first step: the rig at rest in its pose."""
TIGHTEN_TIMEOUT_S = 5.0
"""The cable must be taut this soon after the cascade starts pulling."""


def step_heights(amplitude: float) -> list[float]:
    """+h, -h for each fraction of the amplitude, smallest first."""
    return [sign * f * amplitude for f in ANKLE_STEP_FRACTIONS for sign in (1.0, -1.0)]


def ankle_steps(ctx: ExperimentContext, amplitude_A: float) -> Program:
    yield from hold_zero(ctx, SETTLE_S)
    rest_angle = ctx.frame.prosthesis_motor_angle_rad
    rest_alpha = ctx.frame.ankle_angle_rad
    heights = step_heights(amplitude_A)
    n = len(heights)
    for k, current in enumerate(heights, 1):
        ctx.step(k, n, current, ANKLE_STEP_S, f"{current:+.3f} A for {ANKLE_STEP_S:g} s")
        for _ in range(ctx.ticks(ANKLE_STEP_S)):
            if abs(ctx.frame.ankle_angle_rad - rest_alpha) > ANKLE_EXCURSION_rad:
                break
            yield current, 0.0
        ctx.rest(k, n, "back to rest")
        yield from ankle_to_rest(ctx, rest_angle, amplitude_A)


def bowden_steps(ctx: ExperimentContext, amplitude_A: float) -> Program:
    yield from hold_zero(ctx, SETTLE_S)
    heights = step_heights(amplitude_A)
    n = len(heights)
    for k, current in enumerate(heights, 1):
        ctx.step(k, n, current, BOWDEN_STEP_S, f"{current:+.3f} A for {BOWDEN_STEP_S:g} s")
        for _ in range(ctx.ticks(BOWDEN_STEP_S)):
            yield 0.0, current
        ctx.rest(k, n, "braking to rest")
        yield from bowden_to_rest(ctx, 2.0 * amplitude_A)


def cable_limit_A(ctx: ExperimentContext, peak_N: float) -> float:
    """The cascade's current limit: half again the static current of the peak force,
    plus the friction the inner loop's integrator carries."""
    b = ctx.bowden
    static = b.gear_ratio_m_per_rad * peak_N / b.torque_constant_Nm_per_A
    friction = b.motor_coulomb_Nm / b.torque_constant_Nm_per_A
    return 1.5 * static + 2.0 * friction


def cable_spring(ctx: ExperimentContext, peak_N: float) -> Program:
    """One knee pose: tighten, `CABLE_REPETITIONS` triangles, release."""
    f = ctx.frame
    cascade = ForceCascade(ctx, cable_limit_A(ctx, peak_N))
    zero_torque = ctx.ankle_torque_controller
    zero_torque.reset(f.prosthesis_torque_Nm, f.prosthesis_velocity_rad_s, -f.ankle_angle_rad)

    def currents(force_ref_N: float) -> tuple[float, float]:
        f = ctx.frame
        ctx.bowden_force_des_N = force_ref_N
        ankle_A = zero_torque.step(
            0.0,
            f.prosthesis_torque_Nm,
            f.prosthesis_velocity_rad_s,
            -f.ankle_angle_rad,
            -f.ankle_velocity_rad_s,
            -f.ankle_acceleration_rad_s2,
        )
        bowden_A = cascade.current_A(force_ref_N, f.bowden_force_N, f.bowden_motor_velocity_rad_s)
        return ankle_A, bowden_A

    # tighten: the cascade winds the slack in until the cable carries the pretension
    # (the load cell's noise, 1.5 N, is filtered over 20 ms first)
    taut, force_N, smoothing, held = 0, 0.0, ctx.period_s / 0.02, ctx.ticks(0.2)
    for _ in range(ctx.ticks(TIGHTEN_TIMEOUT_S)):
        force_N += smoothing * (ctx.frame.bowden_force_N - force_N)
        taut = taut + 1 if force_N > 0.7 * CABLE_PRETENSION_N else 0
        if taut >= held:
            break
        yield currents(CABLE_PRETENSION_N)
    else:
        raise ExperimentAbortError(
            f"the cable did not tighten to {CABLE_PRETENSION_N:g} N within "
            f"{TIGHTEN_TIMEOUT_S:g} s: is it attached?"
        )
    ramp = ctx.ticks(CABLE_RAMP_S)
    rise = (peak_N - CABLE_PRETENSION_N) / ramp
    for k in range(1, CABLE_REPETITIONS + 1):
        ctx.step(k, CABLE_REPETITIONS, peak_N, 2.0 * CABLE_RAMP_S, f"triangle to {peak_N:g} N")
        for i in range(2 * ramp):
            up = i if i < ramp else 2 * ramp - i
            yield currents(CABLE_PRETENSION_N + rise * up)
    ctx.rest(CABLE_REPETITIONS, CABLE_REPETITIONS, "releasing the cable")
    release = ctx.ticks(0.5)
    for i in range(release):
        yield currents(CABLE_PRETENSION_N * (1.0 - (i + 1) / release))
    ctx.bowden_force_des_N = 0.0
    yield from hold_zero(ctx, 0.2)
