"""Normative gait curves at one walking speed: ankle (Moore 2015), knee and thigh (Bovi 2011).

Normative curves feed the reference generator (eq. 24 of Zeiss et al. 2020) and the simulated
wearer. The fits are read once from the package's ``fits.json`` (written by
``tools/fit_normative.py``) and sampled here on a uniform phase grid, with derivatives taken
analytically from the Fourier series.
"""

# Unit suffixes such as _Nm_per_kg keep their SI capitals (house style).

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from importlib import resources

import msgspec
import numpy as np
from numpy.typing import NDArray

from server.normative.fourier import Derivative, FourierSeries, PhaseBasis
from server.normative.schema import Coefficients, FitsFile, LinearInSpeed

NORMATIVE_SPEED_RANGE_M_S: tuple[float, float] = (0.8, 1.6)
"""Speeds where the ankle curves are Moore et al. 2015 data; outside, the nearest is held."""

SUPPORTED_SPEED_RANGE_M_S: tuple[float, float] = (0.3, 2.0)
"""Speeds that normative_curves accepts; anything else raises ValueError."""

TIMING_SPEED_RANGE_M_S: tuple[float, float] = (0.5, 1.95)
"""Stride time and toe-off are evaluated with speed clamped here: the Bovi fit spans
0.84-1.95 m/s, and the power law is trusted down to 0.5 m/s but not to a standstill."""

MIN_SAMPLES = 100
FITS_RESOURCE = "fits.json"


@dataclass(frozen=True, slots=True)
class GaitCurves:
    """Normative curves for one gait speed, sampled on a uniform phase grid.

    phase_k = k / samples, k = 0..samples-1; phase 0 = heel strike.
    """

    speed_m_s: float
    stride_time_s: float
    toe_off_phase: float  # fraction of the stride, e.g. 0.64
    ankle_angle_rad: NDArray[np.float64]  # alpha_H, dorsiflexion positive
    ankle_moment_Nm_per_kg: NDArray[np.float64]  # M_H / user mass, plantarflexion positive
    knee_angle_rad: NDArray[np.float64]  # knee flexion positive
    knee_angle_rad_per_phase: NDArray[np.float64]  # d/d(phase)
    knee_angle_rad_per_phase2: NDArray[np.float64]  # d^2/d(phase)^2
    thigh_angle_rad: NDArray[np.float64]  # thigh segment angle, distal end anterior positive
    thigh_angle_rad_per_phase: NDArray[np.float64]
    thigh_angle_rad_per_phase2: NDArray[np.float64]
    ankle_angle_rad_per_phase: NDArray[np.float64]
    ankle_angle_rad_per_phase2: NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class _Model:
    """fits.json turned into Fourier series, ready to interpolate."""

    moore_speeds_m_s: tuple[float, ...]
    ankle_angle_rad: tuple[FourierSeries, ...]
    ankle_moment_Nm_per_kg: tuple[FourierSeries, ...]
    bovi_speed_range_m_s: tuple[float, float]
    thigh_angle_rad: tuple[FourierSeries, FourierSeries]  # (at zero speed, per m/s)
    knee_angle_rad: tuple[FourierSeries, FourierSeries]
    stride_time_coefficient_s: float
    stride_time_exponent: float
    toe_off_phase_at_zero_speed: float
    toe_off_phase_per_m_s: float


def decode_fits(data: bytes) -> _Model:
    """Decode fits.json; a malformed file fails with the field's path in the message."""
    fits = msgspec.json.decode(data, type=FitsFile)
    moore, bovi, timing = fits.moore2015_ankle, fits.bovi2011_thigh_knee, fits.bovi2011_timing
    span = (moore.speeds_m_s[0], moore.speeds_m_s[-1])
    if span != NORMATIVE_SPEED_RANGE_M_S:
        msg = f"moore2015_ankle.speeds_m_s spans {span}, expected {NORMATIVE_SPEED_RANGE_M_S}"
        raise ValueError(msg)
    return _Model(
        moore_speeds_m_s=tuple(moore.speeds_m_s),
        ankle_angle_rad=tuple(_series(c) for c in moore.ankle_angle_rad),
        ankle_moment_Nm_per_kg=tuple(_series(c) for c in moore.ankle_moment_Nm_per_kg),
        bovi_speed_range_m_s=bovi.speed_range_m_s,
        thigh_angle_rad=_linear(bovi.thigh_angle_rad),
        knee_angle_rad=_linear(bovi.knee_angle_rad),
        stride_time_coefficient_s=timing.stride_time_coefficient_s,
        stride_time_exponent=timing.stride_time_exponent,
        toe_off_phase_at_zero_speed=timing.toe_off_phase_at_zero_speed,
        toe_off_phase_per_m_s=timing.toe_off_phase_per_m_s,
    )


@functools.cache
def model() -> _Model:
    """The shipped fits, read on first use so that importing the package costs nothing."""
    return decode_fits(resources.files("server.normative").joinpath(FITS_RESOURCE).read_bytes())


def check_speed(speed_m_s: float) -> float:
    low, high = SUPPORTED_SPEED_RANGE_M_S
    speed = float(speed_m_s)
    if not (math.isfinite(speed) and low <= speed <= high):
        msg = f"speed_m_s must be finite and within [{low}, {high}] m/s, got {speed_m_s!r}"
        raise ValueError(msg)
    return speed


def check_samples(samples: int) -> None:
    if samples < MIN_SAMPLES:
        msg = f"samples must be at least {MIN_SAMPLES}, got {samples!r}"
        raise ValueError(msg)


def held_ankle_speed_m_s(speed_m_s: float) -> float:
    """The speed whose Moore curve is used: outside 0.8-1.6 m/s the nearest end is held."""
    return min(max(speed_m_s, NORMATIVE_SPEED_RANGE_M_S[0]), NORMATIVE_SPEED_RANGE_M_S[1])


def ankle_series(speed_m_s: float) -> tuple[FourierSeries, FourierSeries]:
    """Ankle angle (rad) and moment (Nm/kg) series, piecewise linear in speed between the
    Moore speeds 0.8, 1.2 and 1.6 m/s, held at the nearest of them outside that range."""
    fits = model()
    speeds = fits.moore_speeds_m_s
    speed = held_ankle_speed_m_s(speed_m_s)
    upper = min(int(np.searchsorted(speeds, speed, side="right")), len(speeds) - 1)
    lower = upper - 1
    weight = (speed - speeds[lower]) / (speeds[upper] - speeds[lower])
    angle = fits.ankle_angle_rad[lower] * (1.0 - weight) + fits.ankle_angle_rad[upper] * weight
    moment = (
        fits.ankle_moment_Nm_per_kg[lower] * (1.0 - weight)
        + fits.ankle_moment_Nm_per_kg[upper] * weight
    )
    return angle, moment


def normative_curves(speed_m_s: float, samples: int = 1000) -> GaitCurves:
    """Normative curves for walking at speed_m_s.

    Ankle angle and moment are Moore et al. 2015 (treadmill), interpolated linearly in speed
    between 0.8, 1.2 and 1.6 m/s; below 0.8 m/s the 0.8 m/s curve is held and above 1.6 m/s
    the 1.6 m/s curve, since there are no data to extrapolate from. Knee and thigh angles are
    the Bovi et al. 2011 speed model (overground), with speed clamped to its fitted range
    (0.84-1.97 m/s). Stride time and toe-off use speed clamped to TIMING_SPEED_RANGE_M_S.
    Derivatives are with respect to phase: d/dt = (1 / stride_time_s) d/dphase.

    Raises ValueError for a speed outside SUPPORTED_SPEED_RANGE_M_S (or NaN, inf) and for
    fewer than 100 samples.
    """
    speed = check_speed(speed_m_s)
    check_samples(samples)
    fits = model()
    ankle_angle, ankle_moment = ankle_series(speed)
    bovi_speed = min(max(speed, fits.bovi_speed_range_m_s[0]), fits.bovi_speed_range_m_s[1])
    knee = fits.knee_angle_rad[0] + fits.knee_angle_rad[1] * bovi_speed
    thigh = fits.thigh_angle_rad[0] + fits.thigh_angle_rad[1] * bovi_speed
    harmonics = max(ankle_angle.harmonics, ankle_moment.harmonics, knee.harmonics)
    basis = PhaseBasis.uniform(samples, harmonics)
    return GaitCurves(
        speed_m_s=speed,
        stride_time_s=stride_time_s(speed),
        toe_off_phase=toe_off_phase(speed),
        ankle_angle_rad=_sample(basis, ankle_angle, 0),
        ankle_moment_Nm_per_kg=_sample(basis, ankle_moment, 0),
        knee_angle_rad=_sample(basis, knee, 0),
        knee_angle_rad_per_phase=_sample(basis, knee, 1),
        knee_angle_rad_per_phase2=_sample(basis, knee, 2),
        thigh_angle_rad=_sample(basis, thigh, 0),
        thigh_angle_rad_per_phase=_sample(basis, thigh, 1),
        thigh_angle_rad_per_phase2=_sample(basis, thigh, 2),
        ankle_angle_rad_per_phase=_sample(basis, ankle_angle, 1),
        ankle_angle_rad_per_phase2=_sample(basis, ankle_angle, 2),
    )


def stride_time_s(speed_m_s: float) -> float:
    """Stride time T = a v^b (power law fitted to the Bovi et al. 2011 adult class means).

    Speed is clamped to TIMING_SPEED_RANGE_M_S (0.5-1.95 m/s): at 0.3 m/s this returns the
    0.5 m/s value rather than an ever longer stride. Raises ValueError like normative_curves.
    """
    speed = _timing_speed(speed_m_s)
    fits = model()
    return float(fits.stride_time_coefficient_s * speed**fits.stride_time_exponent)


def toe_off_phase(speed_m_s: float) -> float:
    """Toe-off as a fraction of the stride, linear in speed (Bovi et al. 2011 adults).

    Speed is clamped to TIMING_SPEED_RANGE_M_S (0.5-1.95 m/s). Raises ValueError like
    normative_curves.
    """
    speed = _timing_speed(speed_m_s)
    fits = model()
    return fits.toe_off_phase_at_zero_speed + fits.toe_off_phase_per_m_s * speed


def _timing_speed(speed_m_s: float) -> float:
    speed = check_speed(speed_m_s)
    return min(max(speed, TIMING_SPEED_RANGE_M_S[0]), TIMING_SPEED_RANGE_M_S[1])


def _sample(
    basis: PhaseBasis, series: FourierSeries, derivative: Derivative
) -> NDArray[np.float64]:
    values = basis.evaluate(series, derivative)
    values.flags.writeable = False
    return values


def _series(coefficients: Coefficients) -> FourierSeries:
    return FourierSeries.from_lists(coefficients.mean, coefficients.cos, coefficients.sin)


def _linear(model_in_speed: LinearInSpeed) -> tuple[FourierSeries, FourierSeries]:
    return _series(model_in_speed.at_zero_speed), _series(model_in_speed.per_m_s)
