"""The free-fall test of sec. 4.2: the vertically moving mass and the guides' friction.

With the amplifier off the carriage falls under eq. (20) of Richter et al. 2014,

    (m + J / (gamma l)) v' = m g - f,

so its acceleration is constant. The paper differentiated the captured velocity; here a
parabola q1 = q0 + v0 t + a t^2 / 2 is fitted to the encoder's positions by least
squares, which needs no differentiation. One fall gives one equation in m and f: a
second fall with a known weight dm bolted to the carriage gives another,

    m (g - a_i) - f = dm_i (a_i - g) + m_0 a_i,    m_0 = J / (gamma l) known (sec. 4.2),

solved by least squares over all falls. m is everything gravity pulls on the carriage
with: m_1 + m_2 + m_3 with the leg attached.
Dataflow position: free-fall recordings in -> `fit_free_fall` -> m, f (chain.py).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from identification.errors import IdentificationError
from identification.testrobot.signals import FloatArray, as_series, not_flat, same_length

EXPERIMENT = "free-fall"
MIN_SAMPLES = 50
MIN_FALL_m = 0.01
"""A fall shorter than 1 cm (3000 encoder counts) is not a fall."""
MAX_NRMSE = 1e-3
"""The parabola's residual against the fall's length: a fall with slip or a catch in it
is not the constant acceleration of eq. (20)."""
MIN_MASS_SPREAD_kg = 1.0


@dataclass(frozen=True, slots=True)
class Fall:
    t_s: FloatArray
    q1_m: FloatArray
    """The carriage's encoder, positive down (z0)."""
    added_mass_kg: float
    """The known weight bolted to the carriage for this fall."""


@dataclass(frozen=True, slots=True)
class FreeFallFit:
    moving_mass_kg: float
    """m of eq. (20): all that gravity pulls down with the carriage."""
    friction_N: float
    """f of eq. (20) and (11)."""
    accelerations_m_per_s2: tuple[float, ...]
    """a of each fall, in the order given."""
    nrmse: float
    """The worst parabola's RMSE over its fall's length."""


def fall_acceleration_m_per_s2(t_s: object, q1_m: object) -> tuple[float, float]:
    """The constant acceleration of one fall and the parabola's nrmse."""
    t = as_series(EXPERIMENT, "time", t_s, MIN_SAMPLES)
    q = as_series(EXPERIMENT, "carriage position", q1_m, MIN_SAMPLES)
    same_length(EXPERIMENT, time=t, position=q)
    not_flat(EXPERIMENT, "the carriage's fall", q, MIN_FALL_m, "m")
    tau = t - t[0]
    basis = np.column_stack([np.ones_like(tau), tau, 0.5 * tau**2])
    coef, *_ = np.linalg.lstsq(basis, q, rcond=None)
    nrmse = float(np.sqrt(np.mean((basis @ coef - q) ** 2)) / np.ptp(q))
    if not nrmse <= MAX_NRMSE:
        raise IdentificationError(
            f"{EXPERIMENT}: the fall is not at constant acceleration (nrmse {nrmse:.2g})"
        )
    return float(coef[2]), nrmse


def fit_free_fall(
    falls: Sequence[Fall], reflected_mass_kg: float, gravity_m_per_s2: float
) -> FreeFallFit:
    """m and f of eq. (20) from falls with at least two different known weights."""
    if len(falls) < 2:
        raise IdentificationError(
            f"{EXPERIMENT}: {len(falls)} fall(s); two with different weights separate m from f"
        )
    added = np.array([fall.added_mass_kg for fall in falls])
    if not np.ptp(added) >= MIN_MASS_SPREAD_kg:
        raise IdentificationError(
            f"{EXPERIMENT}: the falls' added weights differ by {np.ptp(added):.3g} kg, at least "
            f"{MIN_MASS_SPREAD_kg:g} kg is needed to separate m from f"
        )
    fits = [fall_acceleration_m_per_s2(fall.t_s, fall.q1_m) for fall in falls]
    a = np.array([acc for acc, _ in fits])
    g = gravity_m_per_s2
    if not np.all((a > 0.0) & (a < g)):
        raise IdentificationError(
            f"{EXPERIMENT}: accelerations {np.round(a, 3).tolist()} m/s^2 are not a fall "
            f"against friction (between 0 and g)"
        )
    rows = np.column_stack([g - a, -np.ones_like(a)])
    target = added * (a - g) + reflected_mass_kg * a
    (mass, friction), *_ = np.linalg.lstsq(rows, target, rcond=None)
    if not (math.isfinite(mass) and mass > 0.0 and friction >= 0.0):
        raise IdentificationError(
            f"{EXPERIMENT}: non-physical fit, m = {mass:.3g} kg, f = {friction:.3g} N"
        )
    return FreeFallFit(
        float(mass), float(friction), tuple(float(v) for v in a), max(n for _, n in fits)
    )
