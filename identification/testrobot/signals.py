"""Checks and derivatives shared by the test robot's fits.

Every fit first refuses data it cannot fit (too short, not finite, of unequal lengths,
a flat line) with an IdentificationError naming the experiment. Derivatives of encoder
positions come from a Savitzky-Golay filter: a local polynomial fitted by least squares,
which differentiates quantised positions without amplifying the counts' steps.
Dataflow position: under every fit of identification/testrobot.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy.signal import savgol_filter

from identification.errors import IdentificationError

FloatArray = NDArray[np.float64]

DERIVATIVE_WINDOW_s = 0.101
DERIVATIVE_ORDER = 5
"""A 101 ms window of fifth order: it passes the 3 Hz of the sweep within 0.1 % and
brings the knee encoder's 1.6 mrad steps down to a few mrad/s^2 in q''."""


def as_series(experiment: str, name: str, values: object, min_samples: int) -> FloatArray:
    """A one-dimensional finite float array of at least `min_samples` samples."""
    array = np.asarray(values, dtype=np.float64)
    if array.ndim != 1:
        raise IdentificationError(f"{experiment}: {name} is not one-dimensional")
    if len(array) < min_samples:
        raise IdentificationError(
            f"{experiment}: {name} has {len(array)} samples, at least {min_samples} are needed"
        )
    if not np.all(np.isfinite(array)):
        raise IdentificationError(f"{experiment}: {name} holds NaN or infinite values")
    return array


def same_length(experiment: str, **arrays: FloatArray) -> None:
    lengths = {name: len(a) for name, a in arrays.items()}
    if len(set(lengths.values())) > 1:
        listed = ", ".join(f"{name} {n}" for name, n in lengths.items())
        raise IdentificationError(f"{experiment}: the series differ in length ({listed})")


def not_flat(experiment: str, name: str, values: FloatArray, min_range: float, unit: str) -> None:
    """Refuse a signal that barely moves: nothing can be fitted to a flat line."""
    spread = float(np.ptp(values))
    if not spread >= min_range:
        raise IdentificationError(
            f"{experiment}: {name} spans {spread:.3g} {unit}, at least {min_range:g} {unit} "
            "is needed (a flat line)"
        )


def sample_period_s(experiment: str, t_s: FloatArray) -> float:
    """The uniform sampling period of `t_s`; uneven or non-increasing time is refused."""
    steps = np.diff(t_s)
    period = float(np.median(steps))
    if not period > 0.0 or np.any(np.abs(steps - period) > 1e-6 * period + 1e-12):
        raise IdentificationError(f"{experiment}: the samples are not evenly spaced in time")
    return period


def derivatives(
    values: FloatArray, period_s: float, window_s: float = DERIVATIVE_WINDOW_s
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """The smoothed signal and its first and second derivatives (Savitzky-Golay)."""
    window = max(round(window_s / period_s) | 1, DERIVATIVE_ORDER + 2)
    return (
        np.asarray(savgol_filter(values, window, DERIVATIVE_ORDER), dtype=np.float64),
        np.asarray(
            savgol_filter(values, window, DERIVATIVE_ORDER, deriv=1, delta=period_s),
            dtype=np.float64,
        ),
        np.asarray(
            savgol_filter(values, window, DERIVATIVE_ORDER, deriv=2, delta=period_s),
            dtype=np.float64,
        ),
    )


def smoothed(
    values: FloatArray, period_s: float, window_s: float = DERIVATIVE_WINDOW_s
) -> FloatArray:
    """The same Savitzky-Golay smoothing as `derivatives`, for the other terms of an
    equation, so every term of it passes the same filter."""
    window = max(round(window_s / period_s) | 1, DERIVATIVE_ORDER + 2)
    return np.asarray(savgol_filter(values, window, DERIVATIVE_ORDER), dtype=np.float64)


def edge_samples(period_s: float, window_s: float = DERIVATIVE_WINDOW_s) -> int:
    """Samples at each end where the filter's window runs off the data."""
    return round(window_s / period_s) // 2 + 1


def held_input(values: FloatArray) -> FloatArray:
    """A zero-order-held input at the sample instants: the mean of the value held into
    the sample and the value held out of it, which removes the hold's half-sample delay."""
    out = values.copy()
    out[1:] = 0.5 * (values[1:] + values[:-1])
    return out
