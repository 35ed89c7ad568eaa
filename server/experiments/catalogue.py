"""The experiments the server runs, with the limits of their amplitudes.

One `ExperimentInfo` per experiment (contract/experiments.py): what it does, what a fit
of it determines, the pose of each part, its amplitude's default and the largest the
server accepts. The server is the authority on these limits: a request beyond them is
refused, whatever a console offered. Dataflow position: the server's command handling
and its description.
"""

from __future__ import annotations

import math

from contract.experiments import ExperimentInfo, ExperimentName, Pose

ANKLE_STEP_FRACTIONS = (0.5, 0.75, 1.0)
"""The step heights, as fractions of the amplitude; each is stepped in both directions."""
ANKLE_STEP_S = 0.3
"""Long enough to see the time constant J/d (about 0.4 s), short enough that the free
foot stays within `ANKLE_EXCURSION_rad` of rest at the nominal amplitude."""
ANKLE_EXCURSION_rad = math.radians(14.0)
"""A step ends early when the ankle has turned this far from rest: the end stops are
30 deg plantar and 22 deg dorsal of neutral, their ramps 5 deg wide."""
BOWDEN_STEP_S = 1.0
"""About three time constants J_B/d_B: the velocity settles."""
CABLE_PRETENSION_N = 10.0
"""Where each force triangle starts and ends: the cable just taut."""
CABLE_RAMP_S = 2.0
"""Each flank of a triangle."""
CABLE_REPETITIONS = 3
"""Triangles per knee pose."""

EXPERIMENTS: dict[ExperimentName, ExperimentInfo] = {
    info.name: info
    for info in (
        ExperimentInfo(
            name=ExperimentName.ANKLE_STEPS,
            title="Prosthesis current steps",
            summary="With the foot off the ground, six current steps of the prosthesis motor "
            "(half, three quarters and all of the amplitude, each way), each from rest for "
            f"{ANKLE_STEP_S:g} s or until the ankle has turned "
            f"{math.degrees(ANKLE_EXCURSION_rad):.0f} deg, then back to rest.",
            fits="J_P, d_P and M_C,P relative to the torque constant c_P (eq. 3-4)",
            poses=[Pose.FOOT_UNLOADED],
            amplitude_unit="A",
            amplitude_default=0.4,
            amplitude_max=1.5,
            duration_s=10.0,
        ),
        ExperimentInfo(
            name=ExperimentName.BOWDEN_STEPS,
            title="Bowden actuator current steps",
            summary="With the cable detached, six current steps of the Bowden motor (half, "
            f"three quarters and all of the amplitude, each way) of {BOWDEN_STEP_S:g} s, each "
            "from rest, braked back to rest.",
            fits="J_B, d_B and M_C,B relative to the torque constant c_B (eq. 5)",
            poses=[Pose.CABLE_DETACHED],
            amplitude_unit="A",
            amplitude_default=0.6,
            amplitude_max=2.0,
            duration_s=12.0,
        ),
        ExperimentInfo(
            name=ExperimentName.CABLE_SPRING,
            title="Cable spring",
            summary=f"Standing still, the cable's force follows {CABLE_REPETITIONS} triangles "
            f"from {CABLE_PRETENSION_N:g} N to the amplitude and back ({CABLE_RAMP_S:g} s each "
            "way) with the knee straight, then with the knee bent; the prosthesis holds zero "
            "torque.",
            fits="a and b of the quadratic cable spring (eq. 7), and its hysteresis (Fig. 5)",
            poses=[Pose.STANDING_KNEE_STRAIGHT, Pose.STANDING_KNEE_BENT],
            amplitude_unit="N",
            amplitude_default=200.0,
            amplitude_max=600.0,
            duration_s=30.0,
        ),
    )
}


def amplitude_refusal(info: ExperimentInfo, amplitude: float) -> str:
    """Why an amplitude is refused for an experiment; empty if it is accepted."""
    unit = info.amplitude_unit
    if not math.isfinite(amplitude):
        return f"{info.name} refused: amplitude must be finite, got {amplitude!r}"
    if not 0.0 < amplitude <= info.amplitude_max:
        return (
            f"{info.name} refused: amplitude {amplitude:g} {unit} is outside "
            f"(0, {info.amplitude_max:g}] {unit}"
        )
    return ""


def experiment_names() -> str:
    return ", ".join(EXPERIMENTS)
