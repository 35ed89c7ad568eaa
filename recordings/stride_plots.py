"""Stride-normalised profiles of a session's ankle angle and torques, as PNG (Fig. 8 style).

Each evaluated stride of `StrideMetrics.per_stride`, from its touchdown tick to the next
stride's, is resampled onto 0..100 % of the gait cycle by tick time; the plots show the
mean +/- sample SD over the strides of (a) the measured ankle angle alpha against the
normative alpha_H, and (b) the desired and measured ankle torque (M_ref, M_ankle) with
its prosthesis part (M_P,des, M_P) and its Bowden part. A file does not carry the ankle
lever arm, so the Bowden part is eq. (27)'s split: M_ankle - M_P measured and
M_ref - M_P,des desired (r_ankle F_B and r_ankle F_B,des). Rendered by matplotlib's Agg
canvas alone (no pyplot, no display).
Dataflow position: after the metrics, beside the tables of recordings/report.py.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from numpy.typing import NDArray

from contract.messages import TelemetrySample
from contract.metrics import StrideMetrics, StrideRow, TelemetryColumns

FloatArray = NDArray[np.float64]

PROFILE_POINTS = 101
"""0, 1, ..., 100 % of the gait cycle."""
FIGURE_SIZE_IN = (12.0, 4.8)
FIGURE_DPI = 100
"""A PNG is FIGURE_SIZE_IN x FIGURE_DPI pixels: 1200 x 480."""
WHOLE_FILE_PNG = "stride_profiles.png"
_M_REF, _M_ANKLE = r"$M_\mathrm{ref}$", r"$M_\mathrm{ankle}$"
_M_P_DES, _M_P = r"$M_\mathrm{P,des}$", r"$M_\mathrm{P}$"
TORQUE_PARTS = (
    ("C0", "ankle_torque_ref_Nm", _M_REF, "ankle_torque_Nm", _M_ANKLE),
    ("C1", "prosthesis_torque_des_Nm", _M_P_DES, "prosthesis_torque_Nm", _M_P),
    (
        "C2",
        "bowden_torque_des_Nm",
        rf"$r_\mathrm{{ankle}}\,F_\mathrm{{B,des}}$ = {_M_REF} - {_M_P_DES}",
        "bowden_torque_Nm",
        rf"$r_\mathrm{{ankle}}\,F_\mathrm{{B}}$ = {_M_ANKLE} - {_M_P}",
    ),
)
"""Colour, desired signal and its label, measured signal and its label of each torque:
the ankle's (eq. 24, 27), the prosthesis part (eq. 25) and the Bowden part (eq. 26-27)."""


@dataclass(frozen=True, slots=True)
class StrideProfile:
    """Mean and sample SD over strides of one signal, at PROFILE_POINTS phases."""

    mean: FloatArray
    sd: FloatArray


def stride_bounds(columns: TelemetryColumns, rows: Sequence[StrideRow]) -> list[tuple[int, int]]:
    """(touchdown tick, next touchdown tick) of each row; row.index counts the touchdowns."""
    ticks = np.flatnonzero(columns.touchdown)
    return [(int(ticks[row.index]), int(ticks[row.index + 1])) for row in rows]


def resample_strides(
    values: FloatArray,
    t_s: FloatArray,
    bounds: Sequence[tuple[int, int]],
    points: int = PROFILE_POINTS,
) -> FloatArray:
    """One row per stride: `values` at `points` equally spaced fractions of its duration."""
    grid = np.linspace(0.0, 1.0, points)
    out = np.empty((len(bounds), points))
    for k, (start, end) in enumerate(bounds):
        t = t_s[start : end + 1]
        out[k] = np.interp(grid, (t - t[0]) / (t[-1] - t[0]), values[start : end + 1])
    return out


def stride_profile(
    values: FloatArray, t_s: FloatArray, bounds: Sequence[tuple[int, int]]
) -> StrideProfile:
    strides = resample_strides(values, t_s, bounds)
    sd = strides.std(axis=0, ddof=1) if len(strides) > 1 else np.zeros(strides.shape[1])
    return StrideProfile(mean=strides.mean(axis=0), sd=sd)


def profile_signals(
    samples: Sequence[TelemetrySample], columns: TelemetryColumns
) -> dict[str, FloatArray]:
    """The plotted signals, one value per tick, angles in degrees."""
    count = len(samples)
    angle = np.fromiter((s.ankle_angle_rad for s in samples), np.float64, count)
    angle_ref = np.fromiter((s.ankle_angle_ref_rad for s in samples), np.float64, count)
    c = columns
    return {
        "ankle_angle_deg": np.degrees(angle),
        "ankle_angle_ref_deg": np.degrees(angle_ref),
        "ankle_torque_ref_Nm": c.ankle_torque_ref_Nm,
        "ankle_torque_Nm": c.ankle_torque_Nm,
        "prosthesis_torque_des_Nm": c.prosthesis_torque_des_Nm,
        "prosthesis_torque_Nm": c.prosthesis_torque_Nm,
        "bowden_torque_des_Nm": c.ankle_torque_ref_Nm - c.prosthesis_torque_des_Nm,
        "bowden_torque_Nm": c.ankle_torque_Nm - c.prosthesis_torque_Nm,
    }


def write_stride_plots(
    samples: Sequence[TelemetrySample],
    columns: TelemetryColumns,
    metrics: StrideMetrics,
    out_dir: Path,
    label: str,
) -> list[Path]:
    """The whole file's PNG, and one per block of constant kappa if there are several."""
    signals = profile_signals(samples, columns)
    groups = [
        (WHOLE_FILE_PNG, f"whole file, {_kappa_text(metrics.per_stride)}", metrics.per_stride)
    ]
    if len(metrics.kappa_blocks) > 1:
        for number, block in enumerate(metrics.kappa_blocks, start=1):
            rows = tuple(
                row
                for row in metrics.per_stride
                if row.kappa == block.kappa and block.start_t_s <= row.start_t_s < block.end_t_s
            )
            title = (
                f"kappa block {number}: kappa {block.kappa:.2f}, "
                f"{block.start_t_s:.1f}-{block.end_t_s:.1f} s"
            )
            groups.append(
                (f"stride_profiles_block{number}_kappa{block.kappa:.2f}.png", title, rows)
            )
    written = []
    for name, title, rows in groups:
        bounds = stride_bounds(columns, rows)
        profiles = {key: stride_profile(v, columns.t_s, bounds) for key, v in signals.items()}
        figure = stride_figure(profiles, f"{label}\n{title}: mean ± SD over {len(rows)} strides")
        path = out_dir / name
        figure.savefig(path, dpi=FIGURE_DPI)
        written.append(path)
    return written


def _kappa_text(rows: Sequence[StrideRow]) -> str:
    kappas = {row.kappa for row in rows}
    if len(kappas) == 1 and None not in kappas:
        return f"kappa {rows[0].kappa:.2f}"
    return "kappa varies"


def stride_figure(profiles: dict[str, StrideProfile], title: str) -> Figure:
    """(a) ankle angle, (b) ankle torque and its parts, over the gait cycle in %."""
    figure = Figure(figsize=FIGURE_SIZE_IN, dpi=FIGURE_DPI, layout="constrained")
    FigureCanvasAgg(figure)
    angle_axes, torque_axes = figure.subplots(1, 2)
    figure.suptitle(title, fontsize=10)
    _band(angle_axes, profiles["ankle_angle_deg"], "C0", "-", r"$\alpha$, measured")
    _band(angle_axes, profiles["ankle_angle_ref_deg"], "k", "--", r"$\alpha_\mathrm{H}$, normative")
    angle_axes.set_title("(a) ankle angle")
    angle_axes.set_ylabel("ankle angle (deg), dorsiflexion +")
    for color, desired, desired_label, measured, measured_label in TORQUE_PARTS:
        _band(torque_axes, profiles[desired], color, "--", f"{desired_label}, desired")
        _band(torque_axes, profiles[measured], color, "-", f"{measured_label}, measured")
    torque_axes.set_title("(b) ankle torque: total, prosthesis part, Bowden part")
    torque_axes.set_ylabel("plantarflexion torque (Nm)")
    for axes in (angle_axes, torque_axes):
        axes.set_xlabel("gait cycle (%), 0 at touchdown")
        axes.set_xlim(0.0, 100.0)
        axes.grid(visible=True, alpha=0.3)
        axes.legend(fontsize=8, loc="best")
    return figure


def _band(axes: Axes, profile: StrideProfile, color: str, style: str, label: str) -> None:
    percent = np.linspace(0.0, 100.0, len(profile.mean))
    axes.plot(percent, profile.mean, color=color, linestyle=style, linewidth=1.5, label=label)
    axes.fill_between(
        percent, profile.mean - profile.sd, profile.mean + profile.sd, color=color, alpha=0.15
    )
