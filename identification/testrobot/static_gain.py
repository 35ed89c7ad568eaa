"""The amplifiers' static gains k_1 and k_2 of sec. 4.2-4.3, against the foot's load cell.

Sec. 4.2 loads the carriage against a load cell and fits the voltage-force line, k_1 its
slope; sec. 4.3 does the same for k_2 with a bar on the rotary stage. Here the leg is
the bar. A slow voltage ramp, up and down, keeps the stage quasi-static, so the load
(the force on the load cell, or that force times its lever on the thigh) is

    load = k u + c_+    while the stage moves one way,
    load = k u + c_-    while it moves the other way,

one slope and an offset per direction: on the vertical stage the guides' friction
(eq. 11) shifts the line by -f or +f, and c_+ + c_- is twice the weight; samples with the
stage at rest (sticking at a reversal, between the two lines) are left out. The
direction comes from the stage's own encoder (`motion_direction`).
Dataflow position: static recordings in -> `fit_static_gain` -> k_1, k_2 (chain.py).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from identification.errors import IdentificationError
from identification.testrobot.signals import (
    FloatArray,
    as_series,
    not_flat,
    same_length,
    sample_period_s,
)

MIN_SAMPLES = 10
MIN_VOLTAGE_RANGE_V = 0.2
MIN_DIRECTION_SAMPLES = 5
"""Readings (samples of a ramp, holds of a staircase) per direction to fit its offset."""
MAX_NRMSE = 0.05
"""RMS residual over the load's range: the load cell's 2 N noise on a 100 N range is 2 %."""
MOTION_WINDOW_s = 0.5
"""The stage's speed is its displacement over 0.5 s: two cycles of the carriage's
stick-slip on the belt's spring, and many counts even at a fraction of a mm/s."""


@dataclass(frozen=True, slots=True)
class StaticGainFit:
    gain: float
    """k, load per volt: N/V (k_1) or Nm/V (k_2)."""
    offset_positive: float | None
    """c_+ while the position grows (the carriage descends: q1 along z0)."""
    offset_negative: float | None
    samples_used: int
    nrmse: float
    """RMS residual over the load's range."""

    @property
    def half_gap(self) -> float | None:
        """(c_- - c_+) / 2: the friction f on the vertical stage."""
        if self.offset_positive is None or self.offset_negative is None:
            return None
        return 0.5 * (self.offset_negative - self.offset_positive)

    @property
    def mean_offset(self) -> float:
        offsets = [c for c in (self.offset_positive, self.offset_negative) if c is not None]
        return float(np.mean(offsets))


def motion_direction(
    experiment: str, t_s: object, position: object, min_speed: float
) -> NDArray[np.int64]:
    """+1 where the stage moves towards larger positions faster than `min_speed`, -1 the
    other way, 0 at rest or turning.

    The speed is the displacement over MOTION_WINDOW_s: a slipping and sticking carriage
    still moves over it. A sample counts only if the whole window about it moves the same
    way, which leaves out the sticking before and after each reversal.
    """
    t = as_series(experiment, "time", t_s, MIN_SAMPLES)
    x = as_series(experiment, "position", position, MIN_SAMPLES)
    same_length(experiment, time=t, position=x)
    period = sample_period_s(experiment, t)
    half = max(1, round(0.5 * MOTION_WINDOW_s / period))
    if len(x) < 4 * half + 1:
        raise IdentificationError(
            f"{experiment}: {len(x)} samples, too short to tell the stage's motion over "
            f"{MOTION_WINDOW_s:g} s"
        )
    speed = np.zeros(len(x))
    speed[half:-half] = (x[2 * half :] - x[: -2 * half]) / (2 * half * period)
    raw = np.where(speed > min_speed, 1, np.where(speed < -min_speed, -1, 0))
    direction = np.zeros(len(x), dtype=np.int64)
    for sign in (1, -1):
        # erosion: every sample within +-half moves this way
        inside = np.convolve((raw == sign).astype(np.float64), np.ones(2 * half + 1), "same")
        direction[inside > 2 * half + 0.5] = sign
    return direction


@dataclass(frozen=True, slots=True)
class StepReadings:
    """One reading per held voltage of a staircase."""

    voltage_V: FloatArray
    load: FloatArray
    """The mean load over the last part of each hold, once the stage has come to rest."""
    direction: NDArray[np.int64]
    """The way the stage moved during the hold, 0 if by less than `min_travel`."""


def step_readings(
    experiment: str,
    t_s: object,
    voltage_V: object,
    position: object,
    load: object,
    min_travel: float,
    settled_s: float = 0.08,
) -> StepReadings:
    """Cut a voltage staircase into its holds and read each one's settled end.

    After each step the guides' friction lets the carriage slide for half a period of
    its mass on the belt's spring and then holds it: the last `settled_s` of a hold read
    a static force.
    """
    t = as_series(experiment, "time", t_s, MIN_SAMPLES)
    u = as_series(experiment, "voltage", voltage_V, MIN_SAMPLES)
    x = as_series(experiment, "position", position, MIN_SAMPLES)
    y = as_series(experiment, "load", load, MIN_SAMPLES)
    same_length(experiment, time=t, voltage=u, position=x, load=y)
    period = sample_period_s(experiment, t)
    starts = np.concatenate([[0], np.flatnonzero(np.diff(u) != 0.0) + 1, [len(u)]])
    tail = max(1, round(settled_s / period))
    volts, loads, dirs = [], [], []
    for lo, hi in itertools.pairwise(starts):
        if hi - lo < 2 * tail:
            continue
        volts.append(u[lo])
        loads.append(float(np.mean(y[hi - tail : hi])))
        moved = float(x[hi - 1] - x[lo])
        dirs.append(0 if abs(moved) < min_travel else (1 if moved > 0 else -1))
    if len(volts) < MIN_SAMPLES:
        raise IdentificationError(
            f"{experiment}: {len(volts)} held voltages, at least {MIN_SAMPLES} are needed"
        )
    return StepReadings(np.array(volts), np.array(loads), np.array(dirs, dtype=np.int64))


def rotary_load_torque_Nm(
    force_N: object,
    q2_rad: object,
    q3_rad: object,
    thigh_length_m: float,
    foot_from_knee_m: float,
) -> FloatArray:
    """F_GV J_z(2) of appendix A: the foot's vertical force times its lever about the hip,
    l_2 cos q2 + l_f cos(q2 + q3), from the encoders."""
    f = np.asarray(force_N, dtype=np.float64)
    q2 = np.asarray(q2_rad, dtype=np.float64)
    q3 = np.asarray(q3_rad, dtype=np.float64)
    lever = thigh_length_m * np.cos(q2) + foot_from_knee_m * np.cos(q2 + q3)
    return np.asarray(f * lever, dtype=np.float64)


def fit_static_gain(
    experiment: str, voltage_V: object, load: object, direction: object
) -> StaticGainFit:
    """k and the two offsets, by least squares over the moving samples."""
    u = as_series(experiment, "voltage", voltage_V, MIN_SAMPLES)
    y = as_series(experiment, "load", load, MIN_SAMPLES)
    d = np.asarray(direction, dtype=np.int64)
    same_length(experiment, voltage=u, load=y, direction=d.astype(np.float64))
    moving = d != 0
    if int(moving.sum()) < MIN_DIRECTION_SAMPLES:
        raise IdentificationError(
            f"{experiment}: the stage moved in {int(moving.sum())} samples, at least "
            f"{MIN_DIRECTION_SAMPLES} are needed"
        )
    not_flat(experiment, "the voltage", u[moving], MIN_VOLTAGE_RANGE_V, "V")
    not_flat(experiment, "the load", y[moving], 1e-9, "(load units)")
    signs = [s for s in (1, -1) if int((d == s).sum()) >= MIN_DIRECTION_SAMPLES]
    columns = [u[moving]] + [(d[moving] == s).astype(np.float64) for s in signs]
    basis = np.column_stack(columns)
    coef, *_ = np.linalg.lstsq(basis, y[moving], rcond=None)
    residual = basis @ coef - y[moving]
    nrmse = float(np.sqrt(np.mean(residual**2)) / np.ptp(y[moving]))
    gain = float(coef[0])
    if not (math.isfinite(gain) and gain > 0.0):
        raise IdentificationError(f"{experiment}: non-physical gain {gain:.3g} per volt")
    if not nrmse <= MAX_NRMSE:
        raise IdentificationError(
            f"{experiment}: the load is not linear in the voltage (nrmse {nrmse:.3f} > {MAX_NRMSE})"
        )
    offsets = dict(zip(signs, (float(c) for c in coef[1:]), strict=True))
    return StaticGainFit(gain, offsets.get(1), offsets.get(-1), int(moving.sum()), nrmse)
