"""The five live plots over a rolling window, decimated with min/max for the screen.

"Ankle torque [Nm]" (M_ref, M_ankle, M_P, M_B = r_ankle F_B), "Ankle angle [deg]" (alpha,
alpha_H), "Bowden force [N]" (desired, measured), "Knee torque [Nm]", "Gait phase [-]".
Redrawn 8 times a second with 120 min/max buckets per series (240 points, float64 as
viser sends them): about 1.9 kB per series and redraw, 11 series, about 250 kB/s.
"Freeze plots" holds the picture. An empty window (a rig switch, a replay's seek before
its next sample) empties the plots.
Dataflow position: the console, between the rolling window and the page.
"""

from __future__ import annotations

import math

import numpy as np
import viser
from viser import uplot

from console.plot_buffer import RollingColumns, minmax_decimate

R_ANKLE_M = 0.15
"""The cable's ankle lever arm (drivers/params/bowden_actuator.py), for M_B = r F_B."""
BUCKETS = 120
REDRAW_PERIOD_S = 0.125

_PLOTS: tuple[tuple[str, tuple[tuple[str, str], ...]], ...] = (
    (
        "Ankle torque [Nm]",
        (("M_ref", "#222222"), ("M_ankle", "#1f77b4"), ("M_P", "#2ca02c"), ("M_B", "#d62728")),
    ),
    ("Ankle angle [deg]", (("alpha", "#1f77b4"), ("alpha_H", "#999999"))),
    ("Bowden force [N]", (("F_B,des", "#999999"), ("F_B", "#d62728"))),
    ("Knee torque [Nm]", (("M_knee", "#9467bd"),)),
    ("Gait phase [-]", (("phase", "#ff7f0e"),)),
)


class Plots:
    def __init__(self, gui: viser.GuiApi, window: RollingColumns, window_s: float) -> None:
        self._window = window
        self._window_s = window_s
        self._next_s = 0.0
        self.frozen = gui.add_checkbox("Freeze plots", initial_value=False)
        self.handles: list[viser.GuiUplotHandle] = []
        self.newest_tick_ns = 0
        """tick_monotonic_ns of the newest sample drawn (for the console's bench)."""
        empty = np.zeros(2, np.float32)
        self._blank = True
        for title, series in _PLOTS:
            handle = gui.add_uplot(
                data=(empty, *(empty for _ in series)),
                series=(
                    uplot.Series(label="t [s]"),
                    *(
                        uplot.Series(label=name, stroke=colour, width=1.5)
                        for name, colour in series
                    ),
                ),
                title=title,
                scales={"x": uplot.Scale(time=False, auto=True)},
                legend=uplot.Legend(show=True),
                aspect=2.2,
            )
            self.handles.append(handle)

    def refresh(self, now_s: float) -> None:
        if now_s < self._next_s or self.frozen.value:
            return
        self._next_s = max(self._next_s + REDRAW_PERIOD_S, now_s)  # 8 per second, no drift
        rows = self._window.window(self._window_s)
        if len(rows) < 2:
            self._clear()
            return
        self._blank = False
        i = self._window.index
        t = rows[:, i["t_s"]]
        columns = (
            (rows[:, i["ankle_torque_ref_Nm"]], rows[:, i["ankle_torque_Nm"]],
             rows[:, i["prosthesis_torque_Nm"]], R_ANKLE_M * rows[:, i["bowden_force_N"]]),
            (np.degrees(rows[:, i["ankle_angle_rad"]]),
             np.degrees(rows[:, i["ankle_angle_ref_rad"]])),
            (rows[:, i["bowden_force_des_N"]], rows[:, i["bowden_force_N"]]),
            (rows[:, i["knee_torque_Nm"]],),
            (rows[:, i["gait_phase"]],),
        )  # fmt: skip
        for handle, ys in zip(self.handles, columns, strict=True):
            x, y = minmax_decimate(t, np.column_stack(ys), BUCKETS)
            handle.data = (x, *(y[:, k] for k in range(y.shape[1])))
        newest = rows[-1, i["tick_monotonic_ns"]]
        self.newest_tick_ns = int(newest) if math.isfinite(newest) else 0

    def _clear(self) -> None:
        if self._blank:
            return
        self._blank = True
        empty = np.zeros(0, np.float64)
        for handle, (_, series) in zip(self.handles, _PLOTS, strict=True):
            handle.data = (empty, *(empty for _ in series))
