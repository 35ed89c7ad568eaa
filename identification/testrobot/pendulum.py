"""The shank as a compound pendulum, sec. 4.4: I_3z and c_3 from periods of small swings.

The period formula T = 2 pi sqrt(J_k / (g m c)) of a body of mass m swinging about a
pivot at c from its centre of mass, J_k = I + m c^2 its inertia about the pivot, fixes
only the equivalent length L = J_k / (m c) = g T^2 / (4 pi^2). The paper took c_3 from
a knife edge; here a second swing with a known weight dm clamped at r_w from the knee
gives a second length, and

    J_k + dm_i r_i^2 = L_i (m_3 c_3 + dm_i r_i)

is linear in J_k and m_3 c_3 over all swings. With m_3 weighed (sec. 4.4),
c_3 = (m_3 c_3) / m_3 and I_3z = J_k - m_3 c_3^2. The period of one swing is twice the
slope of its zero crossings (linear interpolation on the smoothed angle) against their
count; the finite amplitude theta_0 is taken out to first order, T_0 = T / (1 + theta_0^2 / 16).
Dataflow position: swing recordings in -> `fit_pendulum` -> I_3z, c_3 (chain.py).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from identification.errors import IdentificationError
from identification.testrobot.signals import (
    FloatArray,
    as_series,
    edge_samples,
    not_flat,
    same_length,
    sample_period_s,
    smoothed,
)

EXPERIMENT = "pendulum"
MIN_SWING_rad = 0.01
MIN_CROSSINGS = 6
"""Three full periods at least."""
MAX_CROSSING_JITTER = 0.01
"""Crossings off their regression line by more than 1 % of a period: not a pendulum."""


@dataclass(frozen=True, slots=True)
class Swing:
    t_s: FloatArray
    angle_rad: FloatArray
    """The shank's angle from the vertical, q2 + q3 - pi/2, from the encoders."""
    added_mass_kg: float
    added_radius_m: float


@dataclass(frozen=True, slots=True)
class SwingPeriod:
    period_s: float
    amplitude_rad: float
    small_swing_period_s: float
    """T_0, the period with the amplitude taken out."""
    crossings: int


@dataclass(frozen=True, slots=True)
class PendulumFit:
    pivot_inertia_kg_m2: float
    """J_k = I_3z + m_3 c_3^2, the shank about the knee: M(3,3) of eq. (14)."""
    mass_moment_kg_m: float
    """m_3 c_3."""
    com_m: float
    """c_3."""
    inertia_kg_m2: float
    """I_3z at the centre of mass."""
    periods: tuple[SwingPeriod, ...]


def swing_period(t_s: object, angle_rad: object) -> SwingPeriod:
    """The period of one free swing from its zero crossings."""
    t = as_series(EXPERIMENT, "time", t_s, 100)
    x = as_series(EXPERIMENT, "shank angle", angle_rad, 100)
    same_length(EXPERIMENT, time=t, angle=x)
    not_flat(EXPERIMENT, "the shank's swing", x, MIN_SWING_rad, "rad")
    period = sample_period_s(EXPERIMENT, t)
    edge = edge_samples(period)
    xs = smoothed(x, period)[edge:-edge]
    ts = t[edge:-edge]
    xs = xs - 0.5 * (xs.max() + xs.min())
    sign = np.signbit(xs)
    k = np.flatnonzero(sign[1:] != sign[:-1])
    if len(k) < MIN_CROSSINGS:
        raise IdentificationError(
            f"{EXPERIMENT}: {len(k)} zero crossings, at least {MIN_CROSSINGS} are needed"
        )
    crossing_s = ts[k] - xs[k] * (ts[k + 1] - ts[k]) / (xs[k + 1] - xs[k])
    index = np.arange(len(k), dtype=np.float64)
    slope, offset = np.polyfit(index, crossing_s, 1)
    jitter = float(np.max(np.abs(crossing_s - (slope * index + offset))))
    full = 2.0 * float(slope)
    if not (full > 0.0 and jitter <= MAX_CROSSING_JITTER * full):
        raise IdentificationError(
            f"{EXPERIMENT}: the crossings are not periodic (off by {jitter:.3g} s)"
        )
    amplitude = 0.5 * float(np.ptp(xs))
    return SwingPeriod(full, amplitude, full / (1.0 + amplitude**2 / 16.0), len(k))


def fit_pendulum(
    swings: Sequence[Swing], shank_mass_kg: float, gravity_m_per_s2: float
) -> PendulumFit:
    """J_k and m_3 c_3 from two or more swings with different clamped weights."""
    if len({(s.added_mass_kg, s.added_radius_m) for s in swings}) < 2:
        raise IdentificationError(
            f"{EXPERIMENT}: the period gives J_k / (m_3 c_3) only; two swings with different "
            "clamped weights are needed"
        )
    periods = tuple(swing_period(s.t_s, s.angle_rad) for s in swings)
    length_m = np.array(
        [gravity_m_per_s2 * (p.small_swing_period_s / (2.0 * math.pi)) ** 2 for p in periods]
    )
    dm = np.array([s.added_mass_kg for s in swings])
    r = np.array([s.added_radius_m for s in swings])
    rows = np.column_stack([np.ones_like(dm), -length_m])
    target = dm * (length_m * r - r**2)
    (pivot, moment), *_ = np.linalg.lstsq(rows, target, rcond=None)
    com = float(moment) / shank_mass_kg
    inertia = float(pivot) - shank_mass_kg * com**2
    if not (moment > 0.0 and inertia > 0.0):
        raise IdentificationError(
            f"{EXPERIMENT}: non-physical fit, m_3 c_3 = {moment:.3g} kg m, I_3z = {inertia:.3g} "
            "kg m^2"
        )
    return PendulumFit(float(pivot), float(moment), com, inertia, periods)
