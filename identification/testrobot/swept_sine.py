"""The rotary stage's swept sine of sec. 4.3: eq. (8) and (21) with the leg's gravity.

Eq. (8) of Richter et al. 2014 is the stage alone, G_2(s) = k_2 / ((J_o + i^2 J_m) s + b_r),
measured as G_2(s) = 1 / (0.1 s + 0.65) (eq. 21). With the leg on it, knee locked, the
stage swings a rigid pendulum; its row of eq. (13) is

    (J / k_2) q2'' + (b_r / k_2) q2' - (K / k_2) cos q2 = u_2,      K = g (a + b),

J the whole inertia about the hip (M(2,2) at q3 = 0, eq. 14), a and b the mass moments
of the thigh and the shank. Like eq. (21), the sweep fixes the ratios to k_2 only. The
fit is an equation error: q2' and q2'' of the encoder by a Savitzky-Golay filter, u_2
and cos q2 through the same filter, and theta = [J, b_r, K] / k_2 by linear least
squares. Quality: the RMS of the equation's residual over that of u_2.
Dataflow position: sweep recording in -> `fit_swept_sine` -> J / k_2, b_r / k_2 (chain.py).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from identification.errors import IdentificationError
from identification.testrobot.signals import (
    as_series,
    derivatives,
    edge_samples,
    held_input,
    not_flat,
    same_length,
    sample_period_s,
    smoothed,
)

EXPERIMENT = "swept-sine"
MIN_DURATION_s = 5.0
MIN_SWING_rad = 0.01
MIN_VOLTAGE_RANGE_V = 0.05
MAX_NRMSE = 0.05


@dataclass(frozen=True, slots=True)
class SweptSineFit:
    inertia_per_gain: float
    """J / k_2, V s^2 / rad: eq. (21)'s 0.1 for the stage alone."""
    damping_per_gain: float
    """b_r / k_2, V s / rad: eq. (21)'s 0.65."""
    gravity_per_gain: float
    """K / k_2 = g (a + b) / k_2, V."""
    nrmse: float

    def inertia_kg_m2(self, gain_Nm_per_V: float) -> float:
        return self.inertia_per_gain * gain_Nm_per_V

    def damping_Nm_s_per_rad(self, gain_Nm_per_V: float) -> float:
        return self.damping_per_gain * gain_Nm_per_V


def fit_swept_sine(t_s: object, u2_V: object, q2_rad: object) -> SweptSineFit:
    """theta = [J, b_r, K] / k_2 of the rigid leg on the rotary stage."""
    t = as_series(EXPERIMENT, "time", t_s, 10)
    period = sample_period_s(EXPERIMENT, t)
    min_samples = int(MIN_DURATION_s / period)
    u = as_series(EXPERIMENT, "voltage", u2_V, min_samples)
    q = as_series(EXPERIMENT, "thigh angle", q2_rad, min_samples)
    same_length(EXPERIMENT, time=t, voltage=u, angle=q)
    not_flat(EXPERIMENT, "the voltage", u, MIN_VOLTAGE_RANGE_V, "V")
    not_flat(EXPERIMENT, "the thigh angle", q, MIN_SWING_rad, "rad")
    q_s, q_d, q_dd = derivatives(q, period)
    rhs = smoothed(held_input(u), period)
    edge = edge_samples(period)
    inner = slice(edge, len(q) - edge)
    basis = np.column_stack([q_dd, q_d, -np.cos(q_s)])[inner]
    coef, *_ = np.linalg.lstsq(basis, rhs[inner], rcond=None)
    residual = basis @ coef - rhs[inner]
    spread = float(np.std(rhs[inner]))
    nrmse = float(np.sqrt(np.mean(residual**2)) / spread) if spread > 0.0 else math.inf
    inertia, damping, gravity = (float(c) for c in coef)
    if not (inertia > 0.0 and damping > 0.0):
        raise IdentificationError(
            f"{EXPERIMENT}: non-physical fit, J/k2 = {inertia:.3g}, b_r/k2 = {damping:.3g}"
        )
    if not nrmse <= MAX_NRMSE:
        raise IdentificationError(
            f"{EXPERIMENT}: eq. (8) does not describe the sweep (nrmse {nrmse:.3f} > {MAX_NRMSE})"
        )
    return SweptSineFit(inertia, damping, gravity, nrmse)
