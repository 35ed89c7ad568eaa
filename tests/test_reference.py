"""Reference ankle torque, eq. (24) in the dorsiflexion-positive form M_H + k_A (alpha - alpha_H).

The table is checked on synthetic curves whose values are known at every phase; the
generator on the shipped normative curves, against the table it is built on.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from numpy.typing import NDArray

from server.normative import AnkleReferenceCurves, ankle_reference
from server.reference import ReferenceGenerator, ReferenceTable

SAMPLES = 40
USER_MASS_KG = 85.0
STIFFNESS_NM_PER_RAD_KG = 4.0
"""k_A,norm of sec. 5.1: k_A = 85 kg * 4 Nm/(rad kg) = 340 Nm/rad."""

phases = st.floats(min_value=0.0, max_value=1.0, exclude_max=True)
angles_rad = st.floats(min_value=-0.6, max_value=0.6)


def _curves(angle: NDArray[np.float64], moment: NDArray[np.float64]) -> AnkleReferenceCurves:
    return AnkleReferenceCurves(angle, moment, "synthetic")


def _triangle_curves() -> AnkleReferenceCurves:
    """Sample k: angle 0.01 k (a ramp that drops back at the wrap), moment (-1)^k."""
    k = np.arange(SAMPLES, dtype=np.float64)
    return _curves(0.01 * k, np.where(k % 2 == 0, 1.0, -1.0))


TRIANGLE = ReferenceTable(_triangle_curves())
NORMATIVE_CURVES = ankle_reference(1.0)
NORMATIVE = ReferenceTable(NORMATIVE_CURVES)


def _generator(preview_s: float) -> ReferenceGenerator:
    return ReferenceGenerator(NORMATIVE, USER_MASS_KG, STIFFNESS_NM_PER_RAD_KG, preview_s)


# --- ReferenceTable ---------------------------------------------------------------------


@pytest.mark.parametrize("k", [0, 1, 7, 20, SAMPLES - 1])
def test_lookup_at_a_grid_point_is_the_sample(k: int) -> None:
    angle, moment = TRIANGLE.lookup(k / SAMPLES)
    assert angle == pytest.approx(0.01 * k, abs=1e-12)
    assert moment == pytest.approx(1.0 if k % 2 == 0 else -1.0, abs=1e-9)


@given(segment=st.integers(min_value=0, max_value=SAMPLES - 2), frac=st.floats(0.0, 1.0))
def test_lookup_interpolates_linearly_between_samples(segment: int, frac: float) -> None:
    angle, moment = TRIANGLE.lookup((segment + frac) / SAMPLES)
    assert angle == pytest.approx(0.01 * (segment + frac), abs=1e-9)
    # moment runs linearly from +-1 to -+1 across each segment
    start = 1.0 if segment % 2 == 0 else -1.0
    assert moment == pytest.approx(start * (1.0 - 2.0 * frac), abs=1e-9)


def test_lookup_midpoints_are_the_mean_of_neighbours() -> None:
    angle, moment = TRIANGLE.lookup(10.5 / SAMPLES)
    assert angle == pytest.approx(0.105, abs=1e-12)
    assert moment == pytest.approx(0.0, abs=1e-12)


@given(frac=st.floats(0.0, 1.0, exclude_max=True))
def test_lookup_wraps_from_the_last_sample_to_the_first(frac: float) -> None:
    # the last segment interpolates between sample SAMPLES-1 and sample 0 (phase 1 == phase 0)
    angle, moment = TRIANGLE.lookup((SAMPLES - 1 + frac) / SAMPLES)
    last_angle = 0.01 * (SAMPLES - 1)
    assert angle == pytest.approx(last_angle + frac * (0.0 - last_angle), abs=1e-9)
    assert moment == pytest.approx(-1.0 + 2.0 * frac, abs=1e-9)


def test_phase_one_is_phase_zero() -> None:
    assert TRIANGLE.lookup(1.0) == pytest.approx(TRIANGLE.lookup(0.0), abs=1e-15)
    assert NORMATIVE.lookup(1.0) == pytest.approx(NORMATIVE.lookup(0.0), abs=1e-15)


@given(phase=phases, strides=st.integers(min_value=1, max_value=5))
def test_phases_past_one_wrap_into_the_next_stride(phase: float, strides: int) -> None:
    assert NORMATIVE.lookup(phase + strides) == pytest.approx(NORMATIVE.lookup(phase), abs=1e-9)


@given(phase=phases)
def test_lookup_stays_between_the_bracketing_samples(phase: float) -> None:
    angle = NORMATIVE_CURVES.ankle_angle_rad
    i = math.floor(phase * len(angle))
    low, high = sorted((angle[i], angle[(i + 1) % len(angle)]))
    assert low - 1e-12 <= NORMATIVE.lookup(phase)[0] <= high + 1e-12


def test_negative_phases_wrap_too() -> None:
    assert NORMATIVE.lookup(-0.25) == pytest.approx(NORMATIVE.lookup(0.75), abs=1e-12)


def test_a_phase_just_below_zero_wraps_to_the_end_of_the_stride() -> None:
    assert NORMATIVE.lookup(-1e-20) == pytest.approx(NORMATIVE.lookup(1.0), abs=1e-12)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
@pytest.mark.parametrize("which", ["angle", "moment"])
def test_table_rejects_non_finite_values(bad: float, which: str) -> None:
    angle = np.zeros(SAMPLES)
    moment = np.zeros(SAMPLES)
    (angle if which == "angle" else moment)[13] = bad
    with pytest.raises(ValueError, match="non-finite"):
        ReferenceTable(_curves(angle, moment))


def test_table_rejects_too_short_curves() -> None:
    with pytest.raises(ValueError, match="at least 20"):
        ReferenceTable(_curves(np.zeros(19), np.zeros(19)))
    with pytest.raises(ValueError, match="at least 20"):
        ReferenceTable(_curves(np.zeros(0), np.zeros(0)))
    assert ReferenceTable(_curves(np.zeros(20), np.zeros(20))).samples == 20


def test_table_rejects_curves_on_different_grids() -> None:
    with pytest.raises(ValueError, match="one phase grid"):
        ReferenceTable(_curves(np.zeros(SAMPLES), np.zeros(SAMPLES + 1)))


# --- ReferenceGenerator -----------------------------------------------------------------


def test_stiffness_is_user_mass_times_normalised_stiffness() -> None:
    generator = _generator(0.0)
    assert generator.stiffness_Nm_per_rad == pytest.approx(340.0, rel=1e-12)
    generator.set_user(60.0, 2.5)
    assert generator.stiffness_Nm_per_rad == pytest.approx(150.0, rel=1e-12)
    assert generator.user_mass_kg == 60.0


@given(phase=phases)
def test_on_the_normative_angle_the_reference_is_the_normative_moment(phase: float) -> None:
    generator = _generator(0.0)
    angle_h, moment_h = NORMATIVE.lookup(phase)
    torque = generator.reference_torque_Nm(phase, angle_h)
    assert torque == pytest.approx(USER_MASS_KG * moment_h, rel=1e-12, abs=1e-9)
    # and it reports alpha_H and M_H of this tick for telemetry
    assert generator.normative_angle_rad == angle_h
    assert generator.normative_torque_Nm == pytest.approx(USER_MASS_KG * moment_h, rel=1e-12)


@given(phase=phases, deviation_rad=angles_rad)
def test_deviation_from_the_normative_angle_adds_a_spring_torque(
    phase: float, deviation_rad: float
) -> None:
    generator = _generator(0.0)
    angle_h, _ = NORMATIVE.lookup(phase)
    on = generator.reference_torque_Nm(phase, angle_h)
    off = generator.reference_torque_Nm(phase, angle_h + deviation_rad)
    k_a = USER_MASS_KG * STIFFNESS_NM_PER_RAD_KG
    assert off - on == pytest.approx(k_a * deviation_rad, rel=1e-9, abs=1e-9)


def test_more_dorsiflexion_gives_more_plantarflexion_torque() -> None:
    # Restoring: dorsiflexion (alpha > alpha_H) is answered by plantarflexion (positive) torque.
    generator = _generator(0.0)
    phase = 0.3
    angle_h, moment_h = NORMATIVE.lookup(phase)
    normative = USER_MASS_KG * moment_h
    assert generator.reference_torque_Nm(phase, angle_h + 0.1) == pytest.approx(normative + 34.0)
    assert generator.reference_torque_Nm(phase, angle_h - 0.1) == pytest.approx(normative - 34.0)


def test_user_change_takes_effect_on_the_next_tick() -> None:
    generator = _generator(0.0)
    phase = 0.45
    angle_h, moment_h = NORMATIVE.lookup(phase)
    generator.set_user(60.0, 2.0)
    torque = generator.reference_torque_Nm(phase, angle_h + 0.05)
    assert torque == pytest.approx(60.0 * moment_h + 120.0 * 0.05, rel=1e-12)


stride_times_s = st.floats(min_value=0.6, max_value=2.0)
angle_velocities_rad_s = st.floats(min_value=-6.0, max_value=6.0)


@given(
    phase=st.floats(min_value=0.0, max_value=1.0),
    stride_time_s=stride_times_s,
    angle_rad=angles_rad,
    velocity_rad_s=angle_velocities_rad_s,
)
def test_without_preview_the_command_is_the_reference(
    phase: float, stride_time_s: float, angle_rad: float, velocity_rad_s: float
) -> None:
    generator = _generator(0.0)
    command = generator.command_torque_Nm(phase, stride_time_s, angle_rad, velocity_rad_s)
    assert command == generator.reference_torque_Nm(phase, angle_rad)


@given(
    phase=phases,
    stride_time_s=stride_times_s,
    preview_s=st.floats(min_value=1e-3, max_value=0.1),
    angle_rad=angles_rad,
    velocity_rad_s=angle_velocities_rad_s,
)
def test_preview_evaluates_the_reference_ahead(
    phase: float, stride_time_s: float, preview_s: float, angle_rad: float, velocity_rad_s: float
) -> None:
    # the phase preview_s later, and the angle extrapolated over preview_s
    generator = _generator(preview_s)
    command = generator.command_torque_Nm(phase, stride_time_s, angle_rad, velocity_rad_s)
    ahead = _generator(0.0).reference_torque_Nm(
        phase + preview_s / stride_time_s, angle_rad + preview_s * velocity_rad_s
    )
    assert command == pytest.approx(ahead, rel=1e-12, abs=1e-9)


def test_preview_changes_the_command_where_the_moment_rises() -> None:
    # mid-stance the normative moment rises steeply: a 30 ms preview asks for more
    phase, stride_time_s = 0.4, 1.1
    angle_h, _ = NORMATIVE.lookup(phase)
    now = _generator(0.0).command_torque_Nm(phase, stride_time_s, angle_h, 0.0)
    ahead = _generator(0.03).command_torque_Nm(phase, stride_time_s, angle_h, 0.0)
    assert ahead > now + 1.0


def test_preview_of_a_moving_ankle_adds_the_spring_torque_of_its_motion() -> None:
    # 30 ms at 2 rad/s of dorsiflexion: 0.06 rad more, answered by k_A * 0.06 = 20.4 Nm
    generator = _generator(0.03)
    still = generator.command_torque_Nm(0.3, 1.1, 0.05, 0.0)
    moving = generator.command_torque_Nm(0.3, 1.1, 0.05, 2.0)
    assert moving - still == pytest.approx(340.0 * 0.06, rel=1e-9)


def test_preview_near_the_end_of_the_stride_looks_into_the_next() -> None:
    command = _generator(0.05).command_torque_Nm(0.98, 1.0, 0.0, 0.0)
    assert command == pytest.approx(_generator(0.0).reference_torque_Nm(0.03, 0.0), rel=1e-9)


@given(angle_rad=angles_rad, stride_time_s=stride_times_s, velocity_rad_s=angle_velocities_rad_s)
def test_phase_is_not_previewed_once_the_stride_is_overdue(
    angle_rad: float, stride_time_s: float, velocity_rad_s: float
) -> None:
    # eq. (23) holds t_g at 1 until the next touchdown: the phase stays there
    preview_s = 0.05
    generator = _generator(preview_s)
    command = generator.command_torque_Nm(1.0, stride_time_s, angle_rad, velocity_rad_s)
    held = generator.reference_torque_Nm(1.0, angle_rad + preview_s * velocity_rad_s)
    assert command == pytest.approx(held, rel=1e-12, abs=1e-9)
    assert generator.command_torque_Nm(1.0, 0.5 * stride_time_s, angle_rad, velocity_rad_s) == (
        command
    )
