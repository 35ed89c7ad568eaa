"""The knee damper's b_k for flexion and extension, eq. (9)-(10), from the knee's decay.

Sec. 4.4 regressed the damper's force on its numerically differentiated velocity, in a
fixture, for each direction. Here the damper stays on the knee: with the thigh held and
the shank released, the knee's row of eq. (13) (carriage at rest) gives the damper's
torque from the encoders,

    B(3) = g m_3 c_3 cos(q2 + q3) - J_k (q2'' + q3'') - h (cos q3 q2'' + sin q3 q2'^2),

J_k = I_3z + m_3 c_3^2 and h = m_3 l_2 c_3 (appendix A), and eq. (10) makes it linear in
b_k,

    B(3) = b_k psi,   psi = o_d^2 r_d^2 cos^2(q3) q3' / l_d^2,
    l_d^2 = o_d^2 + r_d^2 - 2 o_d r_d sin(q3),

so b_k is the least-squares slope through the origin, separately over the samples with
q3' > 0 (flexion) and q3' < 0 (extension), leaving out the slowest, where the
direction is uncertain. Derivatives: a Savitzky-Golay filter of the encoders.
Dataflow position: decay recordings and the pendulum's J_k, m_3 c_3 in -> `fit_damper`
-> b_k (chain.py).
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
    derivatives,
    edge_samples,
    not_flat,
    same_length,
    sample_period_s,
)

EXPERIMENT = "damper"
MIN_SPEED_rad_per_s = 0.1
"""Below this knee speed a sample's direction is left undecided."""
MIN_SAMPLES_PER_DIRECTION = 100
MIN_SWING_rad = 0.05
MAX_NRMSE = 0.2
"""Per direction, the residual over the damper torque's range: the knee encoder's 1.6 mrad
steps, twice differentiated, leave a few per cent."""


@dataclass(frozen=True, slots=True)
class Decay:
    t_s: FloatArray
    q2_rad: FloatArray
    q3_rad: FloatArray


@dataclass(frozen=True, slots=True)
class KneeGeometry:
    """What eq. (10) and the knee's row of eq. (13) need besides b_k."""

    pivot_inertia_kg_m2: float
    """J_k, from the pendulum."""
    mass_moment_kg_m: float
    """m_3 c_3, from the pendulum."""
    thigh_length_m: float
    damper_offset_m: float
    damper_swing_radius_m: float
    gravity_m_per_s2: float


@dataclass(frozen=True, slots=True)
class DamperFit:
    flexion_N_s_per_m: float
    extension_N_s_per_m: float
    samples: tuple[int, int]
    """Used for flexion and extension."""
    nrmse: tuple[float, float]


def _torque_and_regressor(
    decay: Decay, knee: KneeGeometry
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """B(3) from the knee's row, psi of eq. (10), and q3', over the filter's inner samples."""
    t = as_series(EXPERIMENT, "time", decay.t_s, 200)
    q2 = as_series(EXPERIMENT, "thigh angle", decay.q2_rad, 200)
    q3 = as_series(EXPERIMENT, "knee angle", decay.q3_rad, 200)
    same_length(EXPERIMENT, time=t, thigh=q2, knee=q3)
    not_flat(EXPERIMENT, "the knee's swing", q3, MIN_SWING_rad, "rad")
    period = sample_period_s(EXPERIMENT, t)
    q2_s, w2, a2 = derivatives(q2, period)
    q3_s, w3, a3 = derivatives(q3, period)
    b, g = knee.mass_moment_kg_m, knee.gravity_m_per_s2
    h = b * knee.thigh_length_m
    torque = (
        g * b * np.cos(q2_s + q3_s)
        - knee.pivot_inertia_kg_m2 * (a2 + a3)
        - h * (np.cos(q3_s) * a2 + np.sin(q3_s) * w2**2)
    )
    od, rd = knee.damper_offset_m, knee.damper_swing_radius_m
    length_sq = od**2 + rd**2 - 2.0 * od * rd * np.sin(q3_s)
    psi = (od * rd) ** 2 * np.cos(q3_s) ** 2 * w3 / length_sq
    edge = edge_samples(period)
    inner = slice(edge, len(t) - edge)
    return torque[inner], psi[inner], w3[inner]


def fit_damper(decays: Sequence[Decay], knee: KneeGeometry) -> DamperFit:
    """b_k in flexion and in extension over all decays."""
    if not decays:
        raise IdentificationError(f"{EXPERIMENT}: no decay recorded")
    parts = [_torque_and_regressor(d, knee) for d in decays]
    torque = np.concatenate([p[0] for p in parts])
    psi = np.concatenate([p[1] for p in parts])
    rate = np.concatenate([p[2] for p in parts])
    values, counts, errors = [], [], []
    for name, chosen in (
        ("flexion", rate > MIN_SPEED_rad_per_s),
        ("extension", rate < -MIN_SPEED_rad_per_s),
    ):
        n = int(chosen.sum())
        if n < MIN_SAMPLES_PER_DIRECTION:
            raise IdentificationError(
                f"{EXPERIMENT}: {n} samples in {name} faster than {MIN_SPEED_rad_per_s:g} "
                f"rad/s, at least {MIN_SAMPLES_PER_DIRECTION} are needed"
            )
        x, y = psi[chosen], torque[chosen]
        coefficient = float(x @ y / (x @ x))
        spread = float(np.ptp(y))
        nrmse = float(np.sqrt(np.mean((coefficient * x - y) ** 2)) / spread) if spread else math.inf
        if not (coefficient > 0.0 and nrmse <= MAX_NRMSE):
            raise IdentificationError(
                f"{EXPERIMENT}: eq. (10) does not fit in {name} (b_k = {coefficient:.3g} N s/m, "
                f"nrmse {nrmse:.3f})"
            )
        values.append(coefficient)
        counts.append(n)
        errors.append(nrmse)
    return DamperFit(values[0], values[1], (counts[0], counts[1]), (errors[0], errors[1]))
