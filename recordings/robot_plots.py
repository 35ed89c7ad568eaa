"""The test robot's figures, as PNG: stride profiles and the whole session over time.

`robot_stride_profiles.png`: each complete stride of the reference (contract/
testrobot_metrics.py), from its first tick to the next stride's, resampled onto 0..100 %
of the stride by tick time, shown as mean +/- sample SD over the strides of (a) the
vertical stage, q1_d against q1, (b) the rotary stage, q2_d against q2, (c) the passive
knee q3, (d) the ground force F_GV, (e) the voltages u1 and u2 the sliding-mode control
of eq. (23) of Richter et al. 2014 commanded, and (f) the force peak of each stride over
time, which shows the landing. `robot_time_series.png`: the same signals over the whole
session, which also shows a session without strides (a homing). Rendered by matplotlib's
Agg canvas alone (no pyplot, no display), as recordings/stride_plots.py does.
Dataflow position: after the robot's metrics, beside the tables of recordings/robot_report.py.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from numpy.typing import NDArray

from contract.testrobot_metrics import RobotColumns, RobotMetrics, stride_bounds
from recordings.stride_plots import FIGURE_DPI, StrideProfile, stride_profile

FloatArray = NDArray[np.float64]

STRIDE_PNG = "robot_stride_profiles.png"
TIME_SERIES_PNG = "robot_time_series.png"
FIGURE_SIZE_IN = (15.0, 8.0)
"""At FIGURE_DPI: 1500 x 800 pixels."""
TIME_SERIES_BUCKETS = 2000
"""A longer time series is drawn as each bucket's min and max: a 10-minute session draws
as fast as a 4-second one, and a one-tick spike stays visible."""
_M_TO_MM = 1000.0
PANELS = (
    (
        "(a) vertical stage",
        "carriage q1 (mm), down +",
        (("carriage_ref_mm", "k", "--", "$q_{1,d}$"), ("carriage_mm", "C0", "-", "$q_1$")),
    ),
    (
        "(b) rotary stage",
        "thigh angle q2 (deg)",
        (("thigh_ref_deg", "k", "--", "$q_{2,d}$"), ("thigh_deg", "C2", "-", "$q_2$")),
    ),
    ("(c) passive knee", "knee angle q3 (deg), flexion +", (("knee_deg", "C4", "-", "$q_3$"),)),
    ("(d) ground force", "load cell F_GV (N)", (("force_N", "C3", "-", "$F_{GV}$"),)),
    (
        "(e) control voltages",
        "amplifier voltage (V)",
        (("u1_V", "C0", "-", "$u_1$, vertical"), ("u2_V", "C2", "-", "$u_2$, rotary")),
    ),
)
"""Title, y label and (signal, colour, line style, label) of each signal panel."""


def robot_signals(columns: RobotColumns) -> dict[str, FloatArray]:
    """The plotted signals, one value per tick, in mm, deg, N and V."""
    c = columns
    return {
        "carriage_ref_mm": _M_TO_MM * c.carriage_ref_m,
        "carriage_mm": _M_TO_MM * c.carriage_m,
        "thigh_ref_deg": np.degrees(c.thigh_angle_ref_rad),
        "thigh_deg": np.degrees(c.thigh_angle_rad),
        "knee_deg": np.degrees(c.knee_angle_rad),
        "force_N": c.ground_force_N,
        "u1_V": c.vertical_voltage_V,
        "u2_V": c.rotary_voltage_V,
    }


def write_robot_plots(
    columns: RobotColumns, metrics: RobotMetrics, out_dir: Path, label: str
) -> list[Path]:
    """The time series (with two ticks or more) and the stride profiles (with strides)."""
    written = []
    signals = robot_signals(columns)
    if len(columns) >= 2:
        path = out_dir / TIME_SERIES_PNG
        time_series_figure(columns.t_s, signals, f"{label}\nwhole session").savefig(
            path, dpi=FIGURE_DPI
        )
        written.append(path)
    bounds = stride_bounds(columns)
    if bounds:
        profiles = {key: stride_profile(v, columns.t_s, bounds) for key, v in signals.items()}
        title = f"{label}\nmean ± SD over {len(bounds)} strides"
        path = out_dir / STRIDE_PNG
        stride_figure(profiles, metrics, title).savefig(path, dpi=FIGURE_DPI)
        written.append(path)
    return written


def _figure(title: str) -> tuple[Figure, list[Axes]]:
    figure = Figure(figsize=FIGURE_SIZE_IN, dpi=FIGURE_DPI, layout="constrained")
    FigureCanvasAgg(figure)
    figure.suptitle(title, fontsize=10)
    return figure, list(figure.subplots(2, 3).flat)


def stride_figure(profiles: dict[str, StrideProfile], metrics: RobotMetrics, title: str) -> Figure:
    """Panels (a)-(e) over the stride in %, (f) the force peak of each stride."""
    figure, axes = _figure(title)
    for panel, (name, ylabel, series) in zip(axes, PANELS, strict=False):
        for key, colour, style, text in series:
            _band(panel, profiles[key], colour, style, text)
        _finish(panel, name, ylabel, "stride (%), 0 at the reference's phase 0")
        panel.set_xlim(0.0, 100.0)
    peaks = axes[5]
    rows = [
        (r.start_t_s, r.ground_force_peak_N)
        for r in metrics.per_stride
        if r.ground_force_peak_N is not None
    ]
    peaks.plot(
        [t_s for t_s, _ in rows],
        [peak_N for _, peak_N in rows],
        "o-",
        color="C3",
        markersize=3,
        label="per stride",
    )
    settled = metrics.summary.ground_force_peak_N
    if settled is not None:
        peaks.axhline(settled, color="k", linestyle="--", linewidth=1.0, label="settled mean")
    _finish(peaks, "(f) ground force peak per stride", "peak F_GV (N)", "stride start (s)")
    return figure


def envelope(
    t_s: FloatArray, values: FloatArray, buckets: int = TIME_SERIES_BUCKETS
) -> tuple[FloatArray, FloatArray]:
    """The line to draw: every tick, or beyond 2 x `buckets` ticks each bucket's min and max
    at its first tick's time (a non-finite reading leaves its bucket out, a gap)."""
    if len(values) <= 2 * buckets:
        return t_s, values
    starts = np.linspace(0, len(values), buckets, endpoint=False).astype(np.int64)
    low = np.minimum.reduceat(values, starts)
    high = np.maximum.reduceat(values, starts)
    return np.repeat(t_s[starts], 2), np.column_stack([low, high]).ravel()


def time_series_figure(t_s: FloatArray, signals: dict[str, FloatArray], title: str) -> Figure:
    """Panels (a)-(e) over the session's tick time; the sixth shows both tracking errors."""
    figure, axes = _figure(title)
    for panel, (name, ylabel, series) in zip(axes, PANELS, strict=False):
        for key, colour, style, text in series:
            panel.plot(
                *envelope(t_s, signals[key]), color=colour, linestyle=style, linewidth=1.0,
                label=text,
            )  # fmt: skip
        _finish(panel, name, ylabel, "t (s)")
    errors = axes[5]
    errors.plot(
        *envelope(t_s, signals["carriage_ref_mm"] - signals["carriage_mm"]), color="C0",
        linewidth=1.0, label="$e_1 = q_{1,d} - q_1$ (mm)",
    )  # fmt: skip
    errors.plot(
        *envelope(t_s, signals["thigh_ref_deg"] - signals["thigh_deg"]), color="C2",
        linewidth=1.0, label="$e_2 = q_{2,d} - q_2$ (deg)",
    )  # fmt: skip
    _finish(errors, "(f) tracking errors", "mm / deg", "t (s)")
    return figure


def _finish(axes: Axes, title: str, ylabel: str, xlabel: str) -> None:
    axes.set_title(title)
    axes.set_ylabel(ylabel)
    axes.set_xlabel(xlabel)
    axes.grid(visible=True, alpha=0.3)
    axes.legend(fontsize=8, loc="best")


def _band(axes: Axes, profile: StrideProfile, colour: str, style: str, label: str) -> None:
    percent = np.linspace(0.0, 100.0, len(profile.mean))
    axes.plot(percent, profile.mean, color=colour, linestyle=style, linewidth=1.5, label=label)
    axes.fill_between(
        percent, profile.mean - profile.sd, profile.mean + profile.sd, color=colour, alpha=0.15
    )
