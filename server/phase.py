"""Gait phase t_g from the shank gyroscope: eq. (23) of Zeiss et al. 2020.

Dataflow position: the first block of `step controllers`. It reads the shank IMU's
sagittal angular velocity and gives the phase that the reference torque M_ref(t_g),
eq. (24), is looked up with.

Signal convention: `shank_angular_velocity_rad_s` is the sagittal angular velocity of the
shank from the shank gyroscope, positive when the shank's distal end moves backward
relative to its proximal end. It is positive in stance, has a large negative lobe in
swing (about -4 to -8 rad/s at mid-swing, depending on speed) and crosses from negative
to positive at the end of swing, close to heel strike. That positive zero crossing is the
touchdown t_TD,i (Grimmer et al. 2019, as cited by Zeiss et al. 2020); phase 0 is the
crossing, not the heel strike itself.

Detection runs on the gyro after a first-order low-pass (backward-Euler discretisation
of 1 / (tau s + 1), tau = 1 / (2 pi f_c)). That filter delays a ramp by exactly tau at any
tick rate, 4.0 ms at 40 Hz, so the crossing time is interpolated between ticks and tau is
subtracted: t_TD,i is stamped at the crossing of the unfiltered signal. A touchdown needs
the filtered signal to have fallen below -swing_arm_threshold_rad_s since the last
crossing (a swing lobe), and to come at least min_stride_fraction * T_prev after the
previous touchdown; so noise around zero and dips near heel strike cannot re-trigger it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

_GYRO_RANGE_RAD_S = 1.0e3
"""Readings beyond this magnitude (no gyroscope measures them) are held like NaN."""


@dataclass(frozen=True, slots=True)
class PhaseEstimatorConfig:
    """Thresholds and limits of the touchdown detector; see the module docstring."""

    swing_arm_threshold_rad_s: float = 1.0
    """The signal must fall below minus this (a swing lobe) to arm touchdown detection."""
    crossing_threshold_rad_s: float = 0.0
    """Touchdown when the filtered signal rises through this after arming."""
    lowpass_cutoff_Hz: float = 40.0
    """Cut-off of the low-pass ahead of detection; its delay 1 / (2 pi f_c) is compensated."""
    min_stride_fraction: float = 0.5
    """Refractory period: no touchdown sooner than this fraction of T_prev."""
    min_stride_time_s: float = 0.4
    """Shorter measured strides are not used as T_prev."""
    max_stride_time_s: float = 3.0
    """Longer measured strides are not used as T_prev; a longer gap means the user stopped."""

    def __post_init__(self) -> None:
        _check("swing_arm_threshold_rad_s", self.swing_arm_threshold_rad_s, 0.0, math.inf)
        _check(
            "crossing_threshold_rad_s",
            self.crossing_threshold_rad_s,
            -self.swing_arm_threshold_rad_s,
            self.swing_arm_threshold_rad_s,
        )
        _check("lowpass_cutoff_Hz", self.lowpass_cutoff_Hz, 0.0, math.inf)
        _check("min_stride_fraction", self.min_stride_fraction, 0.0, 1.0)
        _check("min_stride_time_s", self.min_stride_time_s, 0.0, math.inf)
        _check("max_stride_time_s", self.max_stride_time_s, self.min_stride_time_s, math.inf)


def _check(name: str, value: float, low: float, high: float) -> None:
    """Raise unless `value` is finite and strictly between `low` and `high`."""
    if not (math.isfinite(value) and low < value < high):
        raise ValueError(
            f"PhaseEstimatorConfig.{name} must be finite and in ({low}, {high}), got {value!r}"
        )


class GaitPhaseEstimator:
    """Touchdown detector and eq. (23): t_g = (t - t_TD,i) / T_prev, held at 1 after T_prev.

    Before the first touchdown the phase is 1 (end of swing, where the reference asks for
    almost no torque). Until two touchdowns give a measured stride within
    [min_stride_time_s, max_stride_time_s], T_prev is the nominal stride time.
    """

    __slots__ = (
        "_armed",
        "_config",
        "_filter_started",
        "_filtered_rad_s",
        "_has_measured_stride",
        "_initial_nominal_s",
        "_last_touchdown_s",
        "_min_fraction",
        "_nominal_stride_s",
        "_phase",
        "_stride_s",
        "_strides",
        "_t_filtered_s",
        "_tau_s",
        "_touchdown",
        "_walking",
    )

    def __init__(self, config: PhaseEstimatorConfig, nominal_stride_time_s: float) -> None:
        self._config = config
        # Cached out of the config: attribute reads on the 1 ms tick are cheaper this way.
        self._tau_s = 1.0 / (2.0 * math.pi * config.lowpass_cutoff_Hz)
        self._min_fraction = config.min_stride_fraction
        self._initial_nominal_s = self._checked_stride_time(
            "nominal_stride_time_s", nominal_stride_time_s
        )
        self.reset()

    def reset(self) -> None:
        """Return to the state right after construction, nominal stride time included."""
        self._nominal_stride_s = self._initial_nominal_s
        self._stride_s = self._initial_nominal_s
        self._has_measured_stride = False
        self._filter_started = False
        self._filtered_rad_s = 0.0
        self._t_filtered_s = 0.0
        self._armed = False
        self._last_touchdown_s = math.nan
        self._strides = 0
        self._phase = 1.0
        self._touchdown = False
        self._walking = False

    def set_nominal_stride_time(self, stride_time_s: float) -> None:
        """Set the T_prev used until a measured stride exists (e.g. a new treadmill speed)."""
        self._nominal_stride_s = self._checked_stride_time("stride_time_s", stride_time_s)
        if not self._has_measured_stride:
            self._stride_s = self._nominal_stride_s

    def step(self, t_s: float, shank_angular_velocity_rad_s: float) -> float:
        """Advance to time `t_s` with one gyro reading; return the gait phase t_g in [0, 1].

        A NaN, infinite or out-of-range reading leaves the filter and detector as they were
        (a higher layer flags the sensor fault); the phase still advances with `t_s`.
        """
        self._touchdown = False
        if not math.isfinite(t_s):
            return self._phase
        w = shank_angular_velocity_rad_s
        # The chained comparison is False for NaN as well as for +/-inf.
        if -_GYRO_RANGE_RAD_S <= w <= _GYRO_RANGE_RAD_S:
            if not self._filter_started:
                # Start the filter at the first reading rather than at 0: no start transient.
                self._filter_started = True
                self._filtered_rad_s = w
                self._t_filtered_s = t_s
                self._armed = w < -self._config.swing_arm_threshold_rad_s
            elif t_s > self._t_filtered_s:
                self._filter_and_detect(t_s, w)

        if self._strides == 0:
            return self._phase  # 1.0, and not walking, until the first touchdown
        elapsed_s = t_s - self._last_touchdown_s
        stride_s = self._stride_s
        if elapsed_s <= stride_s:
            self._phase = elapsed_s / stride_s if elapsed_s > 0.0 else 0.0
        else:
            self._phase = 1.0
        self._walking = elapsed_s <= self._config.max_stride_time_s
        return self._phase

    def _filter_and_detect(self, t_s: float, w_rad_s: float) -> None:
        dt_s = t_s - self._t_filtered_s
        y_prev = self._filtered_rad_s
        y = y_prev + dt_s / (self._tau_s + dt_s) * (w_rad_s - y_prev)
        self._filtered_rad_s = y
        t_prev_s = self._t_filtered_s
        self._t_filtered_s = t_s
        config = self._config
        if y < -config.swing_arm_threshold_rad_s:
            self._armed = True
            return
        crossing = config.crossing_threshold_rad_s
        if not (self._armed and y >= crossing):
            return
        # Armed means y fell below -arm < crossing since the last crossing, so y_prev is
        # below the crossing here and the interpolation fraction lies in (0, 1].
        self._armed = False
        t_cross_s = t_prev_s + dt_s * (crossing - y_prev) / (y - y_prev)
        t_touchdown_s = t_cross_s - self._tau_s
        if self._strides > 0:
            stride_s = t_touchdown_s - self._last_touchdown_s
            if stride_s < self._min_fraction * self._stride_s:
                return  # refractory: a dip near heel strike, not a new stride
            if config.min_stride_time_s <= stride_s <= config.max_stride_time_s:
                self._stride_s = stride_s
                self._has_measured_stride = True
        self._last_touchdown_s = t_touchdown_s
        self._strides += 1
        self._touchdown = True

    def _checked_stride_time(self, name: str, stride_time_s: float) -> float:
        low = self._config.min_stride_time_s
        high = self._config.max_stride_time_s
        if not (math.isfinite(stride_time_s) and low <= stride_time_s <= high):
            raise ValueError(f"{name} must be finite and in [{low}, {high}], got {stride_time_s!r}")
        return float(stride_time_s)

    @property
    def phase(self) -> float:
        """The gait phase t_g returned by the latest step."""
        return self._phase

    @property
    def touchdown_this_tick(self) -> bool:
        """True when the latest step detected a touchdown."""
        return self._touchdown

    @property
    def last_touchdown_s(self) -> float:
        """t_TD,i, delay-compensated; NaN before the first touchdown."""
        return self._last_touchdown_s

    @property
    def stride_time_s(self) -> float:
        """T_prev of eq. (23): the last usable measured stride, else the nominal."""
        return self._stride_s

    @property
    def strides(self) -> int:
        """Touchdowns detected since construction or reset."""
        return self._strides

    @property
    def walking(self) -> bool:
        """False before the first touchdown and once t - t_TD,i exceeds max_stride_time_s."""
        return self._walking
