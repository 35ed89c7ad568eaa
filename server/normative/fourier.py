"""Fourier series over gait phase, the form in which normative curves are stored and sampled.

Normative curves feed the reference generator (eq. 24 of Zeiss et al. 2020) and the simulated
wearer; both need a curve and its phase derivatives on a grid. A truncated Fourier series is
periodic by construction and differentiates analytically, so no curve jumps at heel strike and
no derivative carries finite-difference noise. ``tools/fit_normative.py`` fits with this module,
so the fit and the evaluation cannot disagree on the basis.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

Derivative = Literal[0, 1, 2]


@dataclass(frozen=True, slots=True)
class FourierSeries:
    """f(phase) = mean + sum_h cos_h cos(2 pi h phase) + sin_h sin(2 pi h phase), h = 1..H.

    Phase is the fraction of the stride, 0 = heel strike, period 1.
    """

    mean: float
    cos: NDArray[np.float64]
    sin: NDArray[np.float64]

    def __post_init__(self) -> None:
        if self.cos.shape != self.sin.shape or self.cos.ndim != 1:
            msg = f"cos and sin need the same 1-D shape, got {self.cos.shape} and {self.sin.shape}"
            raise ValueError(msg)

    @classmethod
    def from_lists(cls, mean: float, cos: ArrayLike, sin: ArrayLike) -> FourierSeries:
        return cls(float(mean), _readonly(cos), _readonly(sin))

    @classmethod
    def fit(cls, phase: ArrayLike, values: ArrayLike, harmonics: int) -> FourierSeries:
        """Least-squares fit; on a uniform grid of N > 2H samples this is the truncated DFT."""
        phase_arr = np.asarray(phase, dtype=np.float64)
        basis = PhaseBasis.at(phase_arr, harmonics)
        design = np.hstack([np.ones((phase_arr.size, 1)), basis.cos, basis.sin])
        solution, *_ = np.linalg.lstsq(design, np.asarray(values, dtype=np.float64), rcond=None)
        return cls.from_lists(solution[0], solution[1 : harmonics + 1], solution[harmonics + 1 :])

    @property
    def harmonics(self) -> int:
        return int(self.cos.size)

    def __add__(self, other: FourierSeries) -> FourierSeries:
        """Sum of two series; speed interpolation is a weighted sum of coefficients."""
        if other.harmonics != self.harmonics:
            msg = f"cannot add series of {self.harmonics} and {other.harmonics} harmonics"
            raise ValueError(msg)
        return FourierSeries.from_lists(
            self.mean + other.mean, self.cos + other.cos, self.sin + other.sin
        )

    def __mul__(self, factor: float) -> FourierSeries:
        return FourierSeries.from_lists(self.mean * factor, self.cos * factor, self.sin * factor)

    __rmul__ = __mul__

    def evaluate(self, phase: ArrayLike, derivative: Derivative = 0) -> NDArray[np.float64]:
        """The series, or its first or second derivative with respect to phase."""
        phase_arr = np.asarray(phase, dtype=np.float64)
        flat = PhaseBasis.at(phase_arr.reshape(-1), self.harmonics)
        return flat.evaluate(self, derivative).reshape(phase_arr.shape)


@dataclass(frozen=True, slots=True)
class PhaseBasis:
    """cos(2 pi h phase) and sin(2 pi h phase) for h = 1..H, computed once per grid.

    Sampling several series (and their derivatives) on one grid reuses these matrices; a
    series with fewer harmonics uses the leading columns.
    """

    cos: NDArray[np.float64]  # shape (samples, H)
    sin: NDArray[np.float64]
    omega_rad: NDArray[np.float64]  # 2 pi h, the angular frequency per unit phase

    @classmethod
    def at(cls, phase: NDArray[np.float64], harmonics: int) -> PhaseBasis:
        omega_rad = 2.0 * np.pi * np.arange(1, harmonics + 1, dtype=np.float64)
        angle_rad = np.outer(phase, omega_rad)
        return cls(np.cos(angle_rad), np.sin(angle_rad), omega_rad)

    @classmethod
    def uniform(cls, samples: int, harmonics: int) -> PhaseBasis:
        """Basis on phase_k = k / samples, k = 0..samples-1."""
        return cls.at(np.arange(samples, dtype=np.float64) / samples, harmonics)

    def evaluate(self, series: FourierSeries, derivative: Derivative = 0) -> NDArray[np.float64]:
        h = series.harmonics
        if h > self.omega_rad.size:
            msg = f"basis has {self.omega_rad.size} harmonics, series needs {h}"
            raise ValueError(msg)
        cos, sin, omega = self.cos[:, :h], self.sin[:, :h], self.omega_rad[:h]
        if derivative == 0:
            return series.mean + cos @ series.cos + sin @ series.sin
        if derivative == 1:
            return cos @ (omega * series.sin) - sin @ (omega * series.cos)
        omega2 = omega * omega
        return -(cos @ (omega2 * series.cos) + sin @ (omega2 * series.sin))


def _readonly(values: ArrayLike) -> NDArray[np.float64]:
    array = np.array(values, dtype=np.float64)
    array.flags.writeable = False
    return array
