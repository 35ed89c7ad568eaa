"""Fit the normative gait curves shipped in ``server/normative/fits.json``.

Normative curves feed the reference generator (eq. 24 of Zeiss et al. 2020) and the simulated
wearer. This program is the only reader of the raw gait data: the package itself reads just the
fits written here. Rerunning it on the same data rewrites the file byte for byte.

    .venv/bin/python tools/fit_normative.py [--data DIR] [--out server/normative/fits.json]
"""

from __future__ import annotations

import argparse
import csv
import hashlib
import json
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import msgspec
import numpy as np
from numpy.typing import NDArray

from server.normative.fourier import FourierSeries
from server.normative.schema import (
    BoviFit,
    BoviResidual,
    Citation,
    Coefficients,
    FitsFile,
    LinearInSpeed,
    MooreFit,
    MooreResidual,
    TimingFit,
)

REPO = Path(__file__).resolve().parents[1]
DEFAULT_DATA = REPO / ".." / "shared" / "data" / "gait"
DEFAULT_OUT = REPO / "server" / "normative" / "fits.json"

MOORE_FILE = "moore2015_right_ankle_group_mean_by_speed.csv"
BOVI_CURVES_FILE = "bovi2011_adult_gait_curves_by_speed.csv"
BOVI_TIMING_FILE = "bovi2011_spatiotemporal_by_speed.csv"

# 12 harmonics leave an RMS residual of at most 0.05 % of each Moore curve's range (0.01 deg,
# 0.001 Nm/kg), some 300 times below the between-subject SD; 8 would already stay under 0.5 %.
MOORE_HARMONICS = 12
MOORE_SAMPLES = 100
# At most 6 harmonics for Bovi: only a few coefficients of a not openly licensed source.
BOVI_HARMONICS = 6
BOVI_SAMPLES = 101
BOVI_CONDITIONS = ("XS", "S", "Natural", "M", "L")
SIGNIFICANT_DIGITS = 6

MOORE_CITATION = Citation(
    reference=(
        "Moore JK, Hnat SK, van den Bogert AJ (2015). An elaborate data set on human gait and "
        "the effect of mechanical perturbations. PeerJ 3:e918."
    ),
    doi="10.7717/peerj.918",
    licence="CC0 1.0 (data set); the article is CC BY 4.0",
    source_file=(
        f"{MOORE_FILE}: right-ankle group means of 11/11/10 subjects at 0.8/1.2/1.6 m/s "
        "(treadmill), converted from github.com/csu-hmc/AnkleGaitModel @ 08a3a6d5 "
        "motekgaitdata/*.mat; subject S03 (implausible kinetics) left out"
    ),
    what_is_shipped=(
        f"{MOORE_HARMONICS}-harmonic Fourier series per speed of the ankle angle (deg to rad, "
        "dorsiflexion positive, geometric zero: foot line perpendicular to the shank) and the "
        "ankle moment (Nm/kg, plantarflexion positive)"
    ),
)
BOVI_REFERENCE = (
    "Bovi G, Rabuffetti M, Mazzoleni P, Ferrarin M (2011). A multiple-task gait analysis "
    "approach: kinematic, kinetic and EMG reference data for healthy young and adult subjects. "
    "Gait & Posture 33:6-13."
)
BOVI_LICENCE = (
    "not openly licensed (Elsevier supplement mmc3.xls): its tables are not shipped, only a "
    "model with few coefficients fitted to them"
)
BOVI_CITATION = Citation(
    reference=BOVI_REFERENCE,
    doi="10.1016/j.gaitpost.2010.08.009",
    licence=BOVI_LICENCE,
    source_file=f"{BOVI_CURVES_FILE}: adult class means (overground), XS, S, Natural, M, L",
    what_is_shipped=(
        f"thigh segment angle and knee flexion angle (deg to rad): {BOVI_HARMONICS}-harmonic "
        "Fourier series fitted per speed class, each coefficient then regressed linearly on "
        f"speed_m_s_approx over the 5 classes; 2 x {2 * BOVI_HARMONICS + 1} numbers per curve"
    ),
)
TIMING_CITATION = Citation(
    reference=BOVI_REFERENCE,
    doi="10.1016/j.gaitpost.2010.08.009",
    licence=BOVI_LICENCE,
    source_file=f"{BOVI_TIMING_FILE}: adult class means, XS, S, Natural, M, L",
    what_is_shipped=(
        "4 numbers: stride time as a power law of speed (least squares in log-log) and toe-off "
        "phase as a line in speed, speed = stride length / stride time"
    ),
)
ABOUT = (
    "Normative gait curve fits written by tools/fit_normative.py; rerun it rather than edit. "
    "Fourier series over gait phase p in [0, 1), p = 0 at heel strike: f(p) = mean + sum over "
    "h = 1..H of cos[h-1] cos(2 pi h p) + sin[h-1] sin(2 pi h p). Angles in rad, moments in "
    "Nm/kg (internal, plantarflexion positive), speeds in m/s, times in s. Floats are rounded "
    f"to {SIGNIFICANT_DIGITS} significant digits, and the residuals are those of the rounded "
    "coefficients against the source curves."
)


class DataError(Exception):
    """Input data not in the expected shape; the message names the file."""


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0] if __doc__ else None)
    parser.add_argument("--data", type=Path, default=DEFAULT_DATA, help="gait data directory")
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT, help="fits.json to write")
    args = parser.parse_args(argv)
    data_dir: Path = args.data
    out: Path = args.out
    try:
        fits = FitsFile(
            about=ABOUT,
            input_sha256={
                name: hashlib.sha256((data_dir / name).read_bytes()).hexdigest()
                for name in (MOORE_FILE, BOVI_CURVES_FILE, BOVI_TIMING_FILE)
            },
            moore2015_ankle=fit_moore(read_rows(data_dir / MOORE_FILE)),
            bovi2011_thigh_knee=fit_bovi(read_rows(data_dir / BOVI_CURVES_FILE)),
            bovi2011_timing=fit_timing(read_rows(data_dir / BOVI_TIMING_FILE)),
        )
    except (OSError, DataError) as error:
        print(f"fit_normative: {error}", file=sys.stderr)
        return 1
    except KeyError as error:
        print(f"fit_normative: a data file lacks the column {error}", file=sys.stderr)
        return 1
    text = encode(fits)
    out.write_text(text, encoding="utf-8")
    print(summary(fits, out, len(text.encode())))
    return 0


def read_rows(path: Path) -> list[dict[str, str]]:
    with path.open(newline="", encoding="utf-8") as file:
        return list(csv.DictReader(file))


def fit_moore(rows: Sequence[dict[str, str]]) -> MooreFit:
    speeds_m_s = sorted({float(row["speed_m_s"]) for row in rows})
    angles: list[Coefficients] = []
    moments: list[Coefficients] = []
    residuals: list[MooreResidual] = []
    for speed in speeds_m_s:
        phase, (angle_deg, moment) = _curve(
            [r for r in rows if float(r["speed_m_s"]) == speed],
            ("ankle_dorsi_deg_mean", "ankle_plantarflex_moment_Nm_kg_mean"),
            MOORE_SAMPLES,
            f"{MOORE_FILE} at {speed} m/s",
        )
        angle = _rounded(FourierSeries.fit(phase, np.deg2rad(angle_deg), MOORE_HARMONICS))
        moment_fit = _rounded(FourierSeries.fit(phase, moment, MOORE_HARMONICS))
        angle_error_deg = np.rad2deg(angle.evaluate(phase)) - angle_deg
        moment_error = moment_fit.evaluate(phase) - moment
        angles.append(_coefficients(angle))
        moments.append(_coefficients(moment_fit))
        residuals.append(
            MooreResidual(
                speed_m_s=speed,
                ankle_angle_rms_deg=_rms(angle_error_deg),
                ankle_angle_max_abs_deg=float(np.max(np.abs(angle_error_deg))),
                ankle_angle_rms_pct_of_range=_pct_of_range(angle_error_deg, angle_deg),
                ankle_moment_rms_Nm_per_kg=_rms(moment_error),
                ankle_moment_max_abs_Nm_per_kg=float(np.max(np.abs(moment_error))),
                ankle_moment_rms_pct_of_range=_pct_of_range(moment_error, moment),
            )
        )
    return MooreFit(MOORE_CITATION, MOORE_HARMONICS, speeds_m_s, angles, moments, residuals)


def fit_bovi(rows: Sequence[dict[str, str]]) -> BoviFit:
    adults = [row for row in rows if row["group"] == "adult"]
    speeds_m_s: list[float] = []
    curves_deg: dict[str, list[NDArray[np.float64]]] = {"thigh": [], "knee": []}
    phase = np.empty(0)
    for condition in BOVI_CONDITIONS:
        class_rows = [row for row in adults if row["condition"] == condition]
        if not class_rows:
            raise DataError(f"{BOVI_CURVES_FILE}: no adult rows for condition {condition}")
        speeds_m_s.append(float(class_rows[0]["speed_m_s_approx"]))
        phase, (thigh_deg, knee_deg) = _curve(
            class_rows,
            ("thigh_angle_deg_mean", "knee_flex_deg_mean"),
            BOVI_SAMPLES,
            f"{BOVI_CURVES_FILE} condition {condition}",
        )
        curves_deg["thigh"].append(thigh_deg)
        curves_deg["knee"].append(knee_deg)
    speeds = np.array(speeds_m_s)
    models = {name: _speed_model(phase, curves, speeds) for name, curves in curves_deg.items()}
    residuals = []
    for i, condition in enumerate(BOVI_CONDITIONS):
        errors_deg = {
            name: np.rad2deg((at_zero + per_m_s * speeds_m_s[i]).evaluate(phase))
            - curves_deg[name][i]
            for name, (at_zero, per_m_s) in models.items()
        }
        residuals.append(
            BoviResidual(
                condition=condition,
                thigh_angle_rms_deg=_rms(errors_deg["thigh"]),
                thigh_angle_max_abs_deg=float(np.max(np.abs(errors_deg["thigh"]))),
                knee_angle_rms_deg=_rms(errors_deg["knee"]),
                knee_angle_max_abs_deg=float(np.max(np.abs(errors_deg["knee"]))),
            )
        )
    return BoviFit(
        citation=BOVI_CITATION,
        harmonics=BOVI_HARMONICS,
        speed_range_m_s=(min(speeds_m_s), max(speeds_m_s)),
        thigh_angle_rad=LinearInSpeed(*map(_coefficients, models["thigh"])),
        knee_angle_rad=LinearInSpeed(*map(_coefficients, models["knee"])),
        residuals=residuals,
    )


def fit_timing(rows: Sequence[dict[str, str]]) -> TimingFit:
    adults = {row["condition"]: row for row in rows if row["group"] == "adult"}
    missing = [c for c in BOVI_CONDITIONS if c not in adults]
    if missing:
        raise DataError(f"{BOVI_TIMING_FILE}: no adult row for {', '.join(missing)}")
    table = [adults[c] for c in BOVI_CONDITIONS]
    speed = np.array([float(r["speed_m_s_from_SL_over_ST"]) for r in table])
    stride_s = np.array([float(r["stride_time_s"]) for r in table])
    toe_off = np.array([float(r["toe_off_pct"]) for r in table]) / 100
    exponent, log_coefficient = np.polyfit(np.log(speed), np.log(stride_s), 1)
    coefficient_s, exponent = _sig(float(np.exp(log_coefficient))), _sig(float(exponent))
    per_m_s, at_zero = (_sig(float(x)) for x in np.polyfit(speed, toe_off, 1))
    stride_error_s = coefficient_s * speed**exponent - stride_s
    toe_off_error = at_zero + per_m_s * speed - toe_off
    return TimingFit(
        citation=TIMING_CITATION,
        speed_range_m_s=(float(speed.min()), float(speed.max())),
        stride_time_coefficient_s=coefficient_s,
        stride_time_exponent=exponent,
        toe_off_phase_at_zero_speed=at_zero,
        toe_off_phase_per_m_s=per_m_s,
        stride_time_rms_residual_s=_rms(stride_error_s),
        stride_time_max_abs_residual_s=float(np.max(np.abs(stride_error_s))),
        toe_off_phase_rms_residual=_rms(toe_off_error),
        toe_off_phase_max_abs_residual=float(np.max(np.abs(toe_off_error))),
    )


def encode(fits: FitsFile) -> str:
    """Sorted keys and rounded floats, so that a rerun on the same data is byte-identical."""
    tree = _round_floats(msgspec.to_builtins(fits))
    msgspec.convert(tree, FitsFile)  # what the package will decode must pass its checks
    return json.dumps(tree, sort_keys=True, indent=1) + "\n"


def summary(fits: FitsFile, out: Path, size_bytes: int) -> str:
    moore, bovi, timing = fits.moore2015_ankle, fits.bovi2011_thigh_knee, fits.bovi2011_timing
    moore_pct = max(
        max(r.ankle_angle_rms_pct_of_range, r.ankle_moment_rms_pct_of_range)
        for r in moore.residuals
    )
    thigh_deg = max(r.thigh_angle_rms_deg for r in bovi.residuals)
    knee_deg = max(r.knee_angle_rms_deg for r in bovi.residuals)
    return (
        f"wrote {out} ({size_bytes} bytes)\n"
        f"  Moore 2015, {moore.harmonics} harmonics: RMS residual <= {moore_pct:.2g} % of range\n"
        f"  Bovi 2011, {bovi.harmonics} harmonics linear in speed: RMS residual <= "
        f"{thigh_deg:.2f} deg (thigh), {knee_deg:.2f} deg (knee)\n"
        f"  T(v) = {timing.stride_time_coefficient_s} v^{timing.stride_time_exponent} s, "
        f"toe-off = {timing.toe_off_phase_at_zero_speed} {timing.toe_off_phase_per_m_s:+} v"
    )


def _curve(
    rows: Sequence[dict[str, str]], columns: Sequence[str], samples: int, what: str
) -> tuple[NDArray[np.float64], list[NDArray[np.float64]]]:
    """Phase (from gait_cycle_pct) and the named columns of one curve, in phase order."""
    ordered = sorted(rows, key=lambda row: float(row["gait_cycle_pct"]))
    phase = np.array([float(row["gait_cycle_pct"]) for row in ordered]) / 100
    if len(ordered) != samples or np.any(np.diff(phase) <= 0):
        raise DataError(f"{what}: expected {samples} distinct phases, found {len(ordered)} rows")
    return phase, [np.array([float(row[c]) for row in ordered]) for c in columns]


def _speed_model(
    phase: NDArray[np.float64], curves_deg: Sequence[NDArray[np.float64]], speeds: NDArray[Any]
) -> tuple[FourierSeries, FourierSeries]:
    """Fourier coefficients per class, then each regressed on speed: c = c0 + c1 v."""
    per_class = np.array(
        [_vector(FourierSeries.fit(phase, np.deg2rad(c), BOVI_HARMONICS)) for c in curves_deg]
    )
    design = np.column_stack([np.ones_like(speeds), speeds])
    (at_zero, per_m_s), *_ = np.linalg.lstsq(design, per_class, rcond=None)
    return _rounded(_from_vector(at_zero)), _rounded(_from_vector(per_m_s))


def _vector(series: FourierSeries) -> NDArray[np.float64]:
    return np.concatenate([[series.mean], series.cos, series.sin])


def _from_vector(vector: NDArray[np.float64]) -> FourierSeries:
    h = (vector.size - 1) // 2
    return FourierSeries.from_lists(vector[0], vector[1 : h + 1], vector[h + 1 :])


def _rounded(series: FourierSeries) -> FourierSeries:
    """The series as fits.json will hold it, so residuals describe what is shipped."""
    return FourierSeries.from_lists(
        _sig(series.mean), [_sig(x) for x in series.cos], [_sig(x) for x in series.sin]
    )


def _coefficients(series: FourierSeries) -> Coefficients:
    return Coefficients(series.mean, [float(x) for x in series.cos], [float(x) for x in series.sin])


def _rms(values: NDArray[np.float64]) -> float:
    return float(np.sqrt(np.mean(values * values)))


def _pct_of_range(error: NDArray[np.float64], curve: NDArray[np.float64]) -> float:
    return 100 * _rms(error) / float(np.ptp(curve))


def _sig(value: float) -> float:
    # Adding 0.0 turns -0.0 into 0.0, which would otherwise print as "-0.0".
    return float(f"{float(value):.{SIGNIFICANT_DIGITS}g}") + 0.0


def _round_floats(tree: Any) -> Any:
    if isinstance(tree, float):
        return _sig(tree)
    if isinstance(tree, dict):
        return {key: _round_floats(value) for key, value in tree.items()}
    if isinstance(tree, list):
        return [_round_floats(value) for value in tree]
    return tree


if __name__ == "__main__":
    sys.exit(main())
