"""Normative gait curves: shape, speed handling, agreement with the source data, CSV loading."""

from __future__ import annotations

import csv
import math
import subprocess
import sys
from collections.abc import Callable, Sequence
from importlib import resources
from pathlib import Path

import msgspec
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.typing import NDArray

from server.normative import (
    NORMATIVE_SPEED_RANGE_M_S,
    SUPPORTED_SPEED_RANGE_M_S,
    ReferenceCurveError,
    ankle_reference,
    load_reference_csv,
    normative_curves,
    stride_time_s,
    toe_off_phase,
)
from server.normative.curves import ankle_series, decode_fits
from server.normative.fourier import FourierSeries
from server.normative.schema import FitsFile

REPO = Path(__file__).resolve().parents[1]
DATA = REPO / ".." / "shared" / "data" / "gait"
FITS = resources.files("server.normative").joinpath("fits.json").read_bytes()

coefficient = st.floats(-1.0, 1.0, allow_nan=False)


def shipped() -> FitsFile:
    return msgspec.json.decode(FITS, type=FitsFile)


def data_dir() -> Path:
    if not DATA.is_dir():
        pytest.skip(f"gait data not present at {DATA}")
    return DATA


def periodic_derivative(values: NDArray[np.float64]) -> NDArray[np.float64]:
    """Central difference on the periodic grid, with d(phase) = 1 / samples."""
    return (np.roll(values, -1) - np.roll(values, 1)) * values.size / 2


# Fourier series


@settings(derandomize=True, max_examples=50)
@given(st.lists(st.tuples(coefficient, coefficient), min_size=1, max_size=15), coefficient)
def test_series_value_and_derivatives_at_phase_one_equal_phase_zero(
    pairs: list[tuple[float, float]], mean: float
) -> None:
    series = FourierSeries.from_lists(mean, [c for c, _ in pairs], [s for _, s in pairs])
    for derivative in (0, 1, 2):
        at_zero, at_one = series.evaluate([0.0, 1.0], derivative)
        assert at_one == pytest.approx(at_zero, abs=1e-9)


@settings(derandomize=True, max_examples=50)
@given(st.lists(st.tuples(coefficient, coefficient), min_size=1, max_size=12), coefficient)
def test_fit_recovers_a_band_limited_curve(pairs: list[tuple[float, float]], mean: float) -> None:
    series = FourierSeries.from_lists(mean, [c for c, _ in pairs], [s for _, s in pairs])
    phase = np.arange(101) / 100  # both ends, as in the Bovi files
    fitted = FourierSeries.fit(phase, series.evaluate(phase), series.harmonics)
    np.testing.assert_allclose(fitted.cos, series.cos, atol=1e-9)
    np.testing.assert_allclose(fitted.sin, series.sin, atol=1e-9)
    assert fitted.mean == pytest.approx(mean, abs=1e-9)


def test_shipped_ankle_series_are_periodic() -> None:
    for series in ankle_series(1.0):
        assert series.evaluate(1.0) == pytest.approx(float(series.evaluate(0.0)), abs=1e-12)


# Curves at one speed


@pytest.mark.parametrize("speed_m_s", [0.5, 1.0, 1.4, 1.9])
def test_derivatives_match_finite_differences_across_heel_strike(speed_m_s: float) -> None:
    c = normative_curves(speed_m_s, samples=4000)
    triples = [
        (c.knee_angle_rad, c.knee_angle_rad_per_phase, c.knee_angle_rad_per_phase2),
        (c.thigh_angle_rad, c.thigh_angle_rad_per_phase, c.thigh_angle_rad_per_phase2),
        (c.ankle_angle_rad, c.ankle_angle_rad_per_phase, c.ankle_angle_rad_per_phase2),
    ]
    for value, first, second in triples:
        # np.roll wraps, so a jump at heel strike (a non-periodic curve) would fail here too.
        np.testing.assert_allclose(periodic_derivative(value), first, atol=1e-3 * np.ptp(first))
        np.testing.assert_allclose(periodic_derivative(first), second, atol=1e-3 * np.ptp(second))


@pytest.mark.parametrize("speed_m_s", [1.0, 1.1, 1.2, 1.25])
def test_ankle_moment_peaks_in_the_normative_band(speed_m_s: float) -> None:
    c = normative_curves(speed_m_s)
    peak = int(np.argmax(c.ankle_moment_Nm_per_kg))
    assert 1.2 <= c.ankle_moment_Nm_per_kg[peak] <= 1.7
    assert 0.45 <= peak / c.ankle_moment_Nm_per_kg.size <= 0.55


def test_knee_swing_flexion_peak_at_1_2_m_s() -> None:
    c = normative_curves(1.2)
    swing = np.arange(c.knee_angle_rad.size) >= 0.4 * c.knee_angle_rad.size
    peak = int(np.argmax(np.where(swing, c.knee_angle_rad, -np.inf)))
    assert 60.0 <= math.degrees(c.knee_angle_rad[peak]) <= 66.0
    assert 0.68 <= peak / c.knee_angle_rad.size <= 0.76


def test_stride_time_and_toe_off_at_1_2_m_s() -> None:
    assert stride_time_s(1.2) == pytest.approx(1.10, abs=0.03)
    assert normative_curves(1.2).stride_time_s == stride_time_s(1.2)
    assert 0.62 <= toe_off_phase(1.2) <= 0.66


@settings(derandomize=True, max_examples=40, deadline=None)
@given(st.floats(*SUPPORTED_SPEED_RANGE_M_S), st.integers(100, 3000))
def test_every_supported_speed_gives_finite_read_only_curves(
    speed_m_s: float, samples: int
) -> None:
    c = normative_curves(speed_m_s, samples)
    for name in GAIT_ARRAYS:
        values = getattr(c, name)
        assert values.shape == (samples,)
        assert np.all(np.isfinite(values))
        assert not values.flags.writeable
    assert 0.55 <= c.toe_off_phase <= 0.70
    assert 0.8 <= c.stride_time_s <= 1.9


GAIT_ARRAYS = [
    "ankle_angle_rad",
    "ankle_moment_Nm_per_kg",
    "knee_angle_rad",
    "knee_angle_rad_per_phase",
    "knee_angle_rad_per_phase2",
    "thigh_angle_rad",
    "thigh_angle_rad_per_phase",
    "thigh_angle_rad_per_phase2",
    "ankle_angle_rad_per_phase",
    "ankle_angle_rad_per_phase2",
]


def test_stride_time_falls_with_speed() -> None:
    speeds = np.linspace(0.5, 1.95, 30)
    assert np.all(np.diff([stride_time_s(v) for v in speeds]) < 0)
    assert np.all(np.diff([toe_off_phase(v) for v in speeds]) < 0)


# Speed handling


@pytest.mark.parametrize(
    ("outside", "boundary"),
    [(0.3, NORMATIVE_SPEED_RANGE_M_S[0]), (0.65, 0.8), (1.8, 1.6), (2.0, 1.6)],
)
def test_ankle_curves_are_held_outside_the_data(outside: float, boundary: float) -> None:
    held, edge = normative_curves(outside), normative_curves(boundary)
    np.testing.assert_array_equal(held.ankle_angle_rad, edge.ankle_angle_rad)
    np.testing.assert_array_equal(held.ankle_moment_Nm_per_kg, edge.ankle_moment_Nm_per_kg)


def test_ankle_curves_change_inside_the_data() -> None:
    slow, fast = normative_curves(1.0), normative_curves(1.4)
    assert fast.ankle_moment_Nm_per_kg.max() > slow.ankle_moment_Nm_per_kg.max() + 0.1


def test_timing_and_knee_are_clamped_not_extrapolated() -> None:
    assert stride_time_s(0.3) == stride_time_s(0.5)
    assert stride_time_s(2.0) == stride_time_s(1.95)
    assert toe_off_phase(0.3) == toe_off_phase(0.5)
    low, high = shipped().bovi2011_thigh_knee.speed_range_m_s
    np.testing.assert_array_equal(
        normative_curves(0.3).knee_angle_rad, normative_curves(low).knee_angle_rad
    )
    np.testing.assert_array_equal(
        normative_curves(2.0).thigh_angle_rad, normative_curves(high).thigh_angle_rad
    )


BAD_SPEEDS = [math.nan, math.inf, -math.inf, 0.29, 2.01, -1.0]
SPEED_FUNCTIONS: list[Callable[[float], object]] = [
    normative_curves,
    ankle_reference,
    stride_time_s,
    toe_off_phase,
]


@pytest.mark.parametrize("speed_m_s", BAD_SPEEDS)
@pytest.mark.parametrize("function", SPEED_FUNCTIONS)
def test_bad_speed_raises_naming_the_range(
    function: Callable[[float], object], speed_m_s: float
) -> None:
    with pytest.raises(ValueError, match=r"speed_m_s .*\[0\.3, 2\.0\] m/s"):
        function(speed_m_s)


@pytest.mark.parametrize("function", [normative_curves, ankle_reference])
def test_too_few_samples_raises(function: Callable[[float, int], object]) -> None:
    with pytest.raises(ValueError, match="samples must be at least 100, got 99"):
        function(1.2, 99)


def test_ankle_reference_is_the_normative_ankle() -> None:
    reference, curves = ankle_reference(1.0, 500), normative_curves(1.0, 500)
    np.testing.assert_array_equal(reference.ankle_angle_rad, curves.ankle_angle_rad)
    np.testing.assert_array_equal(reference.ankle_moment_Nm_per_kg, curves.ankle_moment_Nm_per_kg)
    assert reference.source == "Moore et al. 2015 fit at 1.00 m/s"
    assert ankle_reference(0.5).source == (
        "Moore et al. 2015 fit at 0.50 m/s (held at its 0.80 m/s curve)"
    )


# Agreement with the source data and with the fitting script


def read_rows(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as file:
        return list(csv.DictReader(file))


@pytest.mark.parametrize("speed_m_s", [0.8, 1.2, 1.6])
def test_curves_reproduce_the_moore_group_means(speed_m_s: float) -> None:
    rows = [
        r
        for r in read_rows(data_dir() / "moore2015_right_ankle_group_mean_by_speed.csv")
        if float(r["speed_m_s"]) == speed_m_s
    ]
    rows.sort(key=lambda r: float(r["gait_cycle_pct"]))
    angle_deg = np.array([float(r["ankle_dorsi_deg_mean"]) for r in rows])
    moment = np.array([float(r["ankle_plantarflex_moment_Nm_kg_mean"]) for r in rows])
    reported = next(r for r in shipped().moore2015_ankle.residuals if r.speed_m_s == speed_m_s)
    c = normative_curves(speed_m_s, samples=len(rows))
    angle_error_deg = np.rad2deg(c.ankle_angle_rad) - angle_deg
    moment_error = c.ankle_moment_Nm_per_kg - moment
    # The reported residuals are rounded to 6 significant digits.
    assert np.sqrt(np.mean(angle_error_deg**2)) <= reported.ankle_angle_rms_deg * (1 + 1e-5)
    assert np.max(np.abs(angle_error_deg)) <= reported.ankle_angle_max_abs_deg * (1 + 1e-5)
    assert np.sqrt(np.mean(moment_error**2)) <= reported.ankle_moment_rms_Nm_per_kg * (1 + 1e-5)
    assert np.max(np.abs(moment_error)) <= reported.ankle_moment_max_abs_Nm_per_kg * (1 + 1e-5)
    assert reported.ankle_angle_rms_pct_of_range < 2.0
    assert reported.ankle_moment_rms_pct_of_range < 2.0


def test_fit_script_reproduces_the_shipped_fits(tmp_path: Path) -> None:
    out = tmp_path / "fits.json"
    script = REPO / "tools" / "fit_normative.py"
    command = [sys.executable, str(script), "--data", str(data_dir()), "--out", str(out)]
    subprocess.run(command, check=True, capture_output=True, timeout=60)
    assert out.read_bytes() == FITS


def test_shipped_fits_are_few_coefficients_of_bovi() -> None:
    bovi = shipped().bovi2011_thigh_knee
    assert bovi.harmonics <= 6
    for model in (bovi.thigh_angle_rad, bovi.knee_angle_rad):
        for series in (model.at_zero_speed, model.per_m_s):
            assert len(series.cos) == len(series.sin) == bovi.harmonics


def test_malformed_fits_name_the_field() -> None:
    broken = FITS.replace(b'"harmonics": 12', b'"harmonics": "12"')
    with pytest.raises(msgspec.ValidationError, match=r"\$\.moore2015_ankle\.harmonics"):
        decode_fits(broken)


# Lab reference CSV

PHASE_40 = np.arange(40) / 40


def write_csv(path: Path, header: Sequence[str], rows: Sequence[Sequence[object]]) -> Path:
    with path.open("w", newline="") as file:
        writer = csv.writer(file)
        writer.writerow(header)
        writer.writerows(rows)
    return path


def lab_curve() -> list[tuple[float, float, float]]:
    """Phase, angle (rad) and moment at 40 points of the normative curves at 1.2 m/s."""
    angle, moment = ankle_series(1.2)
    return [(p, float(angle.evaluate(p)), float(moment.evaluate(p))) for p in PHASE_40]


def lab_rows() -> list[list[object]]:
    return [list(row) for row in lab_curve()]


HEADER = ["gait_phase", "ankle_angle_rad", "ankle_moment_Nm_per_kg"]


def test_csv_round_trip_matches_the_curve(tmp_path: Path) -> None:
    path = write_csv(tmp_path / "lab.csv", HEADER, lab_rows())
    loaded = load_reference_csv(path, samples=400)
    expected = ankle_reference(1.2, samples=400)
    # Every tenth grid point is a CSV row; in between, linear interpolation cuts corners.
    np.testing.assert_allclose(
        loaded.ankle_angle_rad[::10], expected.ankle_angle_rad[::10], atol=1e-12
    )
    np.testing.assert_allclose(loaded.ankle_angle_rad, expected.ankle_angle_rad, atol=0.01)
    np.testing.assert_allclose(
        loaded.ankle_moment_Nm_per_kg, expected.ankle_moment_Nm_per_kg, atol=0.06
    )
    assert loaded.source == str(path)


def test_csv_in_percent_and_degrees_with_extras(tmp_path: Path) -> None:
    rows: list[list[object]] = [[p * 100, "x", math.degrees(a), m] for p, a, m in lab_curve()]
    rows.append([100.0, "x", rows[0][2], rows[0][3]])  # heel strike again, dropped
    header = [" gait_cycle_pct", "note", "ankle_angle_deg", "ankle_moment_Nm_per_kg "]
    percent = load_reference_csv(write_csv(tmp_path / "pct.csv", header, rows), samples=400)
    plain = load_reference_csv(write_csv(tmp_path / "lab.csv", HEADER, lab_rows()), samples=400)
    np.testing.assert_allclose(percent.ankle_angle_rad, plain.ankle_angle_rad, atol=1e-12)
    np.testing.assert_allclose(percent.ankle_moment_Nm_per_kg, plain.ankle_moment_Nm_per_kg)


def test_csv_wraps_between_the_last_row_and_the_first(tmp_path: Path) -> None:
    rows = [[0.05 + k / 20, 0.0, 1.0 if k == 0 else 0.0] for k in range(19)] + [[0.99, 0.0, 0.0]]
    rows += [[0.999, 0.0, 0.0]]
    curves = load_reference_csv(write_csv(tmp_path / "wrap.csv", HEADER, rows), samples=1000)
    # Phase 0 lies between 0.999 (moment 0) and 0.05 (moment 1).
    assert curves.ankle_moment_Nm_per_kg[0] == pytest.approx(0.001 / 0.051)


def test_csv_missing_file(tmp_path: Path) -> None:
    with pytest.raises(ReferenceCurveError, match=r"absent\.csv: cannot read"):
        load_reference_csv(tmp_path / "absent.csv")


def test_csv_empty_file(tmp_path: Path) -> None:
    (tmp_path / "empty.csv").write_text("\n\n")
    with pytest.raises(ReferenceCurveError, match=r"empty\.csv: empty file"):
        load_reference_csv(tmp_path / "empty.csv")


Mutation = Callable[[list[str], list[list[object]]], None]


def _drop_column(header: list[str], rows: list[list[object]]) -> None:
    header[2] = "moment"


def _both_phase_columns(header: list[str], rows: list[list[object]]) -> None:
    header[1] = "gait_cycle_pct"


def _text(header: list[str], rows: list[list[object]]) -> None:
    rows[4][1] = "abc"


def _nan(header: list[str], rows: list[list[object]]) -> None:
    rows[6][2] = "nan"


def _not_increasing(header: list[str], rows: list[list[object]]) -> None:
    rows[9][0] = rows[8][0]


def _too_few(header: list[str], rows: list[list[object]]) -> None:
    del rows[19:]


def _outside(header: list[str], rows: list[list[object]]) -> None:
    rows[-1][0] = 1.2


def _gap(header: list[str], rows: list[list[object]]) -> None:
    del rows[10:16]


def _short_row(header: list[str], rows: list[list[object]]) -> None:
    del rows[3][2]


def _degrees(header: list[str], rows: list[list[object]]) -> None:
    for row, (_, angle_rad, _) in zip(rows, lab_curve(), strict=True):
        row[1] = math.degrees(angle_rad)


@pytest.mark.parametrize(
    ("mutate", "message"),
    [
        (_drop_column, r"missing column 'ankle_moment_Nm_per_kg'"),
        (_both_phase_columns, r"give only one of the columns 'gait_phase' or 'gait_cycle_pct'"),
        (_text, r"line 6, column 'ankle_angle_rad': 'abc' is not a number"),
        (_nan, r"line 8, column 'ankle_moment_Nm_per_kg': 'nan' is not a finite number"),
        (_not_increasing, r"line 11, column 'gait_phase': 0\.2 does not increase from 0\.2"),
        (_too_few, r"19 data rows below the header, need at least 20"),
        (_outside, r"line 41, column 'gait_phase': 1\.2 is outside \[0, 1\]"),
        (_gap, r"column 'gait_phase': a gap of 0\.175 of the stride after line 11"),
        (_short_row, r"line 5 has 2 fields, the header on line 1 has 3"),
        (_degrees, r"column 'ankle_angle_rad' reaches .* look like degrees"),
    ],
)
def test_csv_errors_name_file_and_place(tmp_path: Path, mutate: Mutation, message: str) -> None:
    header, rows = list(HEADER), lab_rows()
    mutate(header, rows)
    path = write_csv(tmp_path / "lab.csv", header, rows)
    with pytest.raises(ReferenceCurveError, match=rf"lab\.csv: .*{message}"):
        load_reference_csv(path)


def test_csv_error_is_a_value_error() -> None:
    assert issubclass(ReferenceCurveError, ValueError)
