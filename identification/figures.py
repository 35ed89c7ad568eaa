"""The identification's figures, as PNG: the step fits (Fig. 3) and the cable spring (Fig. 5).

`step_figure` draws the measured and the fitted motor velocity of every step against the
time since the step; `spring_figure` the taut samples' force against the deflection,
loading and unloading of each knee pose, with the fitted quadratic, and below it the
linearised stiffness k_B = 2 a dx + b = sqrt(b^2 + 4 a F_B) of eq. (8). matplotlib is
imported only with this module (identification/outputs.py imports it when it draws), and
only its Agg canvas (no pyplot, no display).
Dataflow position: an output of `biartic identify`, beside the device file.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from identification.spring_fit import SpringFit
from identification.step_fit import StepFit

FIGURE_DPI = 100
PART_COLOURS = (("tab:cyan", "gold"), ("tab:blue", "tab:orange"))
"""Loading and unloading colours of part 1 and part 2, as in the paper's Fig. 5."""


def write_step_figure(fit: StepFit, path: Path, title: str) -> Path:
    figure = Figure(figsize=(9.0, 5.0), dpi=FIGURE_DPI)
    axes = figure.add_subplot()
    for n, (step, fitted) in enumerate(zip(fit.steps, fit.fitted_rad_s, strict=True)):
        colour = f"C{n % 10}"
        axes.plot(step.t_s, step.velocity_rad_s, color=colour, linewidth=0.8, alpha=0.6)
        axes.plot(
            step.t_s, fitted, color=colour, linestyle="--", linewidth=1.5,
            label=f"step {step.index}: {step.amplitude_A:+.3g} A",
        )  # fmt: skip
    axes.plot([], [], color="grey", linewidth=0.8, label="measured")
    axes.plot([], [], color="grey", linestyle="--", linewidth=1.5, label="fitted")
    J, d, M = fit.theta
    axes.set_title(
        f"{title}: J/c = {J:.4g} A s²/rad, d/c = {d:.4g} A s/rad, "
        f"M_C/c = {M:.4g} A, nrmse {fit.nrmse:.2%}",
        fontsize=10,
    )
    axes.set_xlabel("time since the step (s)")
    axes.set_ylabel("motor velocity (rad/s)")
    axes.grid(alpha=0.3)
    axes.legend(fontsize=8, ncol=2)
    figure.tight_layout()
    FigureCanvasAgg(figure)
    figure.savefig(path, dpi=FIGURE_DPI)
    return path


def write_spring_figure(fit: SpringFit, path: Path) -> Path:
    figure = Figure(figsize=(8.0, 7.0), dpi=FIGURE_DPI)
    top, bottom = figure.subplots(2, 1, sharex=True, height_ratios=(2, 1))
    data = fit.data
    dx_mm = fit.deflection_m() * 1e3
    for i, label in enumerate(data.labels):
        rising, falling = PART_COLOURS[i % len(PART_COLOURS)]
        for direction, colour, word in ((1, rising, "rising"), (-1, falling, "falling")):
            chosen = (data.part == i) & (data.direction == direction)
            top.plot(
                dx_mm[chosen], data.force_N[chosen], ".", color=colour, markersize=1.5,
                label=f"{label}, {word}",
            )  # fmt: skip
    grid_m = np.linspace(0.0, float(np.max(dx_mm)) / 1e3, 200)
    top.plot(
        grid_m * 1e3, fit.force_N(grid_m), color="black", linewidth=1.5,
        label=f"F = a dx² + b dx: a = {fit.a_N_per_m2:.4g} N/m², b = {fit.b_N_per_m:.4g} N/m",
    )  # fmt: skip
    top.set_ylabel("cable force F_B (N)")
    top.set_title(f"Bowden cable spring, nrmse {fit.nrmse:.2%}", fontsize=10)
    top.grid(alpha=0.3)
    top.legend(fontsize=8, markerscale=6)
    bottom.plot(grid_m * 1e3, 2.0 * fit.a_N_per_m2 * grid_m + fit.b_N_per_m, color="black")
    bottom.set_xlabel("cable deflection dx_B (mm)")
    bottom.set_ylabel("k_B = sqrt(b² + 4 a F) (N/m)")
    bottom.grid(alpha=0.3)
    figure.tight_layout()
    FigureCanvasAgg(figure)
    figure.savefig(path, dpi=FIGURE_DPI)
    return path
