"""Nominal parameters of the 6-axis IMU in the prosthesis shank (sagittal part)."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class ShankImuParams:
    """Noise figures of a MEMS IMU sampled at 1 kHz."""

    gyro_noise_rad_s: float = 0.02
    """White noise per sample (about 0.05 deg/s/sqrt(Hz) over a 500 Hz band)."""
    gyro_bias_max_rad_s: float = 0.02
    """Turn-on bias; each simulated run draws one within +/- this."""
    accel_noise_m_s2: float = 0.05
    distance_below_knee_m: float = 0.20
    """Mounting point on the shank, from the knee axis."""
