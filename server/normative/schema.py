"""Declaration of ``fits.json``, the shipped fits of the normative gait curves.

Normative curves feed the reference generator (eq. 24 of Zeiss et al. 2020) and the simulated
wearer. ``tools/fit_normative.py`` writes this file and the package reads it; both use these
structs, so the writer and the reader cannot drift apart. Decoding fails with a message naming
the field.
"""

# Unit suffixes such as _Nm_per_kg keep their SI capitals (house style).

from __future__ import annotations

from itertools import pairwise

import msgspec


class Citation(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    reference: str
    doi: str
    licence: str
    source_file: str
    what_is_shipped: str


class Coefficients(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    """One Fourier series: mean + sum_h cos[h-1] cos(2 pi h phase) + sin[h-1] sin(2 pi h phase)."""

    mean: float
    cos: list[float]
    sin: list[float]

    def __post_init__(self) -> None:
        if len(self.cos) != len(self.sin):
            msg = f"cos has {len(self.cos)} terms but sin has {len(self.sin)}"
            raise ValueError(msg)


class MooreResidual(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    """Shipped series minus the 100-sample group mean at one speed."""

    speed_m_s: float
    ankle_angle_rms_deg: float
    ankle_angle_max_abs_deg: float
    ankle_angle_rms_pct_of_range: float
    ankle_moment_rms_Nm_per_kg: float
    ankle_moment_max_abs_Nm_per_kg: float
    ankle_moment_rms_pct_of_range: float


class MooreFit(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    """Right-ankle group means, one series per speed; phase 0 = heel strike."""

    citation: Citation
    harmonics: int
    speeds_m_s: list[float]
    ankle_angle_rad: list[Coefficients]  # dorsiflexion positive
    ankle_moment_Nm_per_kg: list[Coefficients]  # plantarflexion positive
    residuals: list[MooreResidual]

    def __post_init__(self) -> None:
        n = len(self.speeds_m_s)
        if n < 2 or any(b <= a for a, b in pairwise(self.speeds_m_s)):
            msg = "speeds_m_s must hold at least two strictly increasing speeds"
            raise ValueError(msg)
        for series in (*self.ankle_angle_rad, *self.ankle_moment_Nm_per_kg):
            if len(series.cos) != self.harmonics:
                msg = f"every series needs {self.harmonics} harmonics, one has {len(series.cos)}"
                raise ValueError(msg)
        if len(self.ankle_angle_rad) != n or len(self.ankle_moment_Nm_per_kg) != n:
            msg = f"need one ankle angle and one ankle moment series per speed ({n})"
            raise ValueError(msg)


class LinearInSpeed(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    """Every Fourier coefficient is at_zero_speed + per_m_s * v."""

    at_zero_speed: Coefficients
    per_m_s: Coefficients

    def __post_init__(self) -> None:
        if len(self.at_zero_speed.cos) != len(self.per_m_s.cos):
            msg = "at_zero_speed and per_m_s need the same number of harmonics"
            raise ValueError(msg)


class BoviResidual(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    """Speed model minus the 101-sample class mean curve.

    Only summaries: signed residuals at the class speeds would give the source tables back.
    """

    condition: str
    thigh_angle_rms_deg: float
    thigh_angle_max_abs_deg: float
    knee_angle_rms_deg: float
    knee_angle_max_abs_deg: float


class BoviFit(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    """Thigh and knee angles as Fourier coefficients regressed on speed over the adult classes."""

    citation: Citation
    harmonics: int
    speed_range_m_s: tuple[float, float]
    thigh_angle_rad: LinearInSpeed  # distal end anterior positive
    knee_angle_rad: LinearInSpeed  # flexion positive
    residuals: list[BoviResidual]

    def __post_init__(self) -> None:
        low, high = self.speed_range_m_s
        if not low < high:
            msg = f"speed_range_m_s must be increasing, got {self.speed_range_m_s}"
            raise ValueError(msg)
        for model in (self.thigh_angle_rad, self.knee_angle_rad):
            if len(model.at_zero_speed.cos) != self.harmonics:
                msg = f"every series needs {self.harmonics} harmonics"
                raise ValueError(msg)


class TimingFit(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    """T(v) = stride_time_coefficient_s * v**stride_time_exponent; toe-off = a + b v."""

    citation: Citation
    speed_range_m_s: tuple[float, float]
    stride_time_coefficient_s: float
    stride_time_exponent: float
    toe_off_phase_at_zero_speed: float
    toe_off_phase_per_m_s: float
    # Over the class means; summaries only, for the reason given at BoviResidual.
    stride_time_rms_residual_s: float
    stride_time_max_abs_residual_s: float
    toe_off_phase_rms_residual: float
    toe_off_phase_max_abs_residual: float


class FitsFile(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    about: str
    input_sha256: dict[str, str]
    moore2015_ankle: MooreFit
    bovi2011_thigh_knee: BoviFit
    bovi2011_timing: TimingFit
