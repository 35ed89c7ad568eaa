"""Sec. 4 in the paper's order: each fit on its recording, each value from the ones before.

The free fall gives m and f (eq. 20), the static ramps k_1 and k_2, the pendulum J_k and
m_3 c_3, and with those the swept sine's ratios (eq. 21) become J and b_r and the
damper's torque becomes b_k (eq. 10). What the paper weighed, measured or took from data
sheets comes in as `KnownConstants`. The recordings are read through protocols, so any
object with these arrays will do (server/testrobot/identify_experiments.py makes them).
Dataflow position: recordings in -> `identify_testrobot` -> `TestRobotIdentification`
(report.py, `biartic identify --rig-type testrobot`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

from identification.testrobot.damper import DamperFit, Decay, KneeGeometry, fit_damper
from identification.testrobot.free_fall import Fall, FreeFallFit, fit_free_fall
from identification.testrobot.pendulum import PendulumFit, Swing, fit_pendulum
from identification.testrobot.signals import FloatArray
from identification.testrobot.static_gain import (
    StaticGainFit,
    fit_static_gain,
    motion_direction,
    rotary_load_torque_Nm,
    step_readings,
)
from identification.testrobot.swept_sine import SweptSineFit, fit_swept_sine

CARRIAGE_MIN_TRAVEL_m = 5e-5
"""A step of the staircase moves the carriage 0.4 mm on the belt's spring; one that
moves it less than 16 counts left it held by the guides' friction."""
THIGH_MIN_SPEED_rad_per_s = 1e-4
"""The rotary ramp turns the thigh at about 0.3 mrad/s on the stand's spring."""


class FallData(Protocol):
    @property
    def t_s(self) -> FloatArray: ...
    @property
    def q1_m(self) -> FloatArray: ...
    @property
    def added_mass_kg(self) -> float: ...


class RampData(Protocol):
    @property
    def t_s(self) -> FloatArray: ...
    @property
    def voltage_V(self) -> FloatArray: ...
    @property
    def q1_m(self) -> FloatArray: ...
    @property
    def q2_rad(self) -> FloatArray: ...
    @property
    def q3_rad(self) -> FloatArray: ...
    @property
    def force_N(self) -> FloatArray: ...


class SweepData(Protocol):
    @property
    def t_s(self) -> FloatArray: ...
    @property
    def u2_V(self) -> FloatArray: ...
    @property
    def q2_rad(self) -> FloatArray: ...


class SwingData(Protocol):
    @property
    def t_s(self) -> FloatArray: ...
    @property
    def q2_rad(self) -> FloatArray: ...
    @property
    def q3_rad(self) -> FloatArray: ...
    @property
    def added_mass_kg(self) -> float: ...
    @property
    def added_radius_m(self) -> float: ...


class TestRobotRecordings(Protocol):
    @property
    def falls(self) -> Sequence[FallData]: ...
    @property
    def vertical_ramp(self) -> RampData: ...
    @property
    def rotary_ramp(self) -> RampData: ...
    @property
    def sweep(self) -> SweepData: ...
    @property
    def swings(self) -> Sequence[SwingData]: ...
    @property
    def decays(self) -> Sequence[SwingData]: ...


@dataclass(frozen=True, slots=True)
class KnownConstants:
    """Weighed, measured or from data sheets (sec. 2, 4.2, 4.4, Table 1)."""

    reflected_mass_kg: float
    """m_0 = J / (gamma l), eq. (7): J from the motor's data sheet and the ballscrew."""
    thigh_mass_kg: float
    shank_mass_kg: float
    thigh_length_m: float
    shank_length_m: float
    """l_3: the load cell at the foot, this far from the knee."""
    thigh_com_offset_m: float
    """c_2 (the centre of mass at l_2 + c_2 from the hip)."""
    rotary_motor_inertia_kg_m2: float
    gear_ratio: float
    rod_inertia_kg_m2: float
    """J_r of sec. 4.4, the connecting rod and nuts (SolidWorks): I_2z = J_o + J_r."""
    damper_offset_m: float
    damper_swing_radius_m: float
    gravity_m_per_s2: float


@dataclass(frozen=True, slots=True)
class TestRobotIdentification:
    free_fall: FreeFallFit
    vertical_gain: StaticGainFit
    rotary_gain: StaticGainFit
    sweep: SweptSineFit
    pendulum: PendulumFit
    damper: DamperFit
    known: KnownConstants

    def values(self) -> dict[str, float]:
        """The identified parameters, by their TestRobotParams names."""
        k = self.known
        k2 = self.rotary_gain.gain
        return {
            "vertical_mass_kg": self.free_fall.moving_mass_kg - k.thigh_mass_kg - k.shank_mass_kg,
            "guide_friction_N": self.free_fall.friction_N,
            "vertical_gain_N_per_V": self.vertical_gain.gain,
            "rotary_gain_Nm_per_V": k2,
            "rotary_viscous_Nm_s_per_rad": self.sweep.damping_Nm_s_per_rad(k2),
            "thigh_inertia_kg_m2": self.thigh_inertia_kg_m2,
            "shank_inertia_kg_m2": self.pendulum.inertia_kg_m2,
            "shank_com_m": self.pendulum.com_m,
            "damper_flexion_N_s_per_m": self.damper.flexion_N_s_per_m,
            "damper_extension_N_s_per_m": self.damper.extension_N_s_per_m,
        }

    @property
    def hip_inertia_kg_m2(self) -> float:
        """J of the sweep: M(2,2) of eq. (14) at q3 = 0, the rigid leg and the motor."""
        return self.sweep.inertia_kg_m2(self.rotary_gain.gain)

    @property
    def thigh_inertia_kg_m2(self) -> float:
        """I_2z = J - i^2 J_m - J_k - m_2 (l_2 + c_2)^2 - m_3 l_2^2 - 2 l_2 m_3 c_3."""
        k, p = self.known, self.pendulum
        l2 = k.thigh_length_m
        leg = (
            p.pivot_inertia_kg_m2
            + k.thigh_mass_kg * (l2 + k.thigh_com_offset_m) ** 2
            + k.shank_mass_kg * l2**2
            + 2.0 * l2 * p.mass_moment_kg_m
        )
        motor = k.gear_ratio**2 * k.rotary_motor_inertia_kg_m2
        return self.hip_inertia_kg_m2 - motor - leg

    @property
    def stage_transfer_function(self) -> tuple[float, float]:
        """Eq. (21)'s coefficients for the stage alone, (J_o + i^2 J_m) / k_2 and b_r / k_2,
        with J_o = I_2z - J_r (sec. 4.4): the paper's 0.1 and 0.65."""
        k = self.known
        k2 = self.rotary_gain.gain
        j_o = self.thigh_inertia_kg_m2 - k.rod_inertia_kg_m2
        stage = j_o + k.gear_ratio**2 * k.rotary_motor_inertia_kg_m2
        return stage / k2, self.sweep.damping_per_gain

    @property
    def weight_from_ramp_N(self) -> float:
        """(c_+ + c_-) / 2 of the vertical ramp: (m_1 + m_2 + m_3) g, a check on eq. (20)."""
        return self.vertical_gain.mean_offset


def _shank_angle(swing: SwingData) -> FloatArray:
    return swing.q2_rad + swing.q3_rad - 0.5 * math.pi


def identify_testrobot(
    recordings: TestRobotRecordings, known: KnownConstants
) -> TestRobotIdentification:
    """Every fit of sec. 4; an IdentificationError names the first that cannot."""
    g = known.gravity_m_per_s2
    free_fall = fit_free_fall(
        [Fall(f.t_s, f.q1_m, f.added_mass_kg) for f in recordings.falls],
        known.reflected_mass_kg,
        g,
    )
    ramp = recordings.vertical_ramp
    held = step_readings(
        "vertical-gain", ramp.t_s, ramp.voltage_V, ramp.q1_m, ramp.force_N, CARRIAGE_MIN_TRAVEL_m
    )
    vertical = fit_static_gain("vertical-gain", held.voltage_V, held.load, held.direction)
    ramp = recordings.rotary_ramp
    torque = rotary_load_torque_Nm(
        ramp.force_N, ramp.q2_rad, ramp.q3_rad, known.thigh_length_m, known.shank_length_m
    )
    rotary = fit_static_gain(
        "rotary-gain",
        ramp.voltage_V,
        torque,
        # the foot pressing harder lowers the thigh: q2 grows with the torque
        motion_direction("rotary-gain", ramp.t_s, ramp.q2_rad, THIGH_MIN_SPEED_rad_per_s),
    )
    sweep = fit_swept_sine(recordings.sweep.t_s, recordings.sweep.u2_V, recordings.sweep.q2_rad)
    pendulum = fit_pendulum(
        [
            Swing(s.t_s, _shank_angle(s), s.added_mass_kg, s.added_radius_m)
            for s in recordings.swings
        ],
        known.shank_mass_kg,
        g,
    )
    knee = KneeGeometry(
        pendulum.pivot_inertia_kg_m2,
        pendulum.mass_moment_kg_m,
        known.thigh_length_m,
        known.damper_offset_m,
        known.damper_swing_radius_m,
        g,
    )
    damper = fit_damper([Decay(d.t_s, d.q2_rad, d.q3_rad) for d in recordings.decays], knee)
    return TestRobotIdentification(free_fall, vertical, rotary, sweep, pendulum, damper, known)
