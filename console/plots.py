"""The live plots over a rolling window, decimated with min/max for the screen.

Which plots there are is the rig's: the plot groups of its description
(contract/description.py), the nominal rig's five until the server answers: "Ankle torque
[Nm]" (M_ref, M_ankle, M_P, M_B = r_ankle F_B), "Ankle angle [deg]" (alpha, alpha_H),
"Bowden force [N]" (desired, measured), "Knee torque [Nm]", "Gait phase [-]". Each series
is a telemetry field times its scale; a field the rig type's sample does not have is
left out (the test robot's five: contract/testrobot.py `robot_plot_groups`), and the
plots are redrawn when the console learns another rig type. Redrawn 8 times a second
with 120 min/max buckets per series (240 points, float64 as viser sends them): about
1.9 kB per series and redraw, 11 series, about 250 kB/s. "Freeze plots" holds the
picture. An empty window (a rig switch, a replay's
seek before its next sample) empties the plots.
Dataflow position: the console, between the rolling window and the page.
"""

from __future__ import annotations

import math

import numpy as np
import viser
from viser import uplot

from console.plot_buffer import RollingColumns, minmax_decimate
from contract.description import PlotGroup, PlotSeries, RigDescription

BUCKETS = 120
REDRAW_PERIOD_S = 0.125
_PALETTE = ("#1f77b4", "#d62728", "#2ca02c", "#ff7f0e", "#9467bd", "#999999")
"""Colours of series whose group does not name one."""


def drawable(groups: list[PlotGroup], fields: tuple[str, ...]) -> list[PlotGroup]:
    """The groups with only the series the telemetry (of these fields) has; a group left
    empty goes."""
    out = []
    for group in groups:
        series = [s for s in group.series if s.field in fields]
        if series:
            out.append(PlotGroup(title=group.title, unit=group.unit, series=series))
    return out


def _colour(series: PlotSeries, k: int) -> str:
    return series.colour or _PALETTE[k % len(_PALETTE)]


class Plots:
    def __init__(
        self,
        gui: viser.GuiApi,
        container: viser.GuiTabHandle,
        window: RollingColumns,
        window_s: float,
    ) -> None:
        self._gui = gui
        self._container = container
        self._window = window
        self._window_s = window_s
        self._next_s = 0.0
        with container:
            self.frozen = gui.add_checkbox("Freeze plots", initial_value=False)
        self.handles: list[viser.GuiUplotHandle] = []
        self.groups: list[PlotGroup] = []
        """The plots on the page, in order."""
        self._asked: list[PlotGroup] = []
        """The groups last asked for, before `drawable` (redrawn when the fields change)."""
        self._fields: tuple[str, ...] = ()
        self.newest_tick_ns = 0
        """tick_monotonic_ns of the newest sample drawn (for the console's bench)."""
        self._blank = True
        self.show(RigDescription().plots)  # the nominal rig's, until the rig says

    def show(self, groups: list[PlotGroup]) -> None:
        """Draw these plot groups (a rig's description) from now on; the same ones: nothing."""
        self._asked = groups
        self._fields = self._window.fields
        groups = drawable(groups, self._fields)
        if groups == self.groups:
            return
        for handle in self.handles:
            handle.remove()
        self.handles = []
        self.groups = groups
        self._blank = True
        empty = np.zeros(2, np.float32)
        with self._container:
            for group in groups:
                handle = self._gui.add_uplot(
                    data=(empty, *(empty for _ in group.series)),
                    series=(
                        uplot.Series(label="t [s]"),
                        *(
                            uplot.Series(label=series.label, stroke=_colour(series, k), width=1.5)
                            for k, series in enumerate(group.series)
                        ),
                    ),
                    title=f"{group.title} [{group.unit}]",
                    scales={"x": uplot.Scale(time=False, auto=True)},
                    legend=uplot.Legend(show=True),
                    aspect=2.2,
                )
                self.handles.append(handle)
        self._next_s = 0.0  # drawn at the next refresh

    def refresh(self, now_s: float) -> None:
        if now_s < self._next_s or self.frozen.value:
            return
        self._next_s = max(self._next_s + REDRAW_PERIOD_S, now_s)  # 8 per second, no drift
        rows, i = self._window.labelled_window(self._window_s)
        if tuple(i) != self._fields:  # another rig type's samples: its fields, its plots
            self.show(self._asked)
        if len(rows) < 2 or tuple(i) != self._fields:
            self._clear()
            return
        self._blank = False
        t = rows[:, i["t_s"]]
        for handle, group in zip(self.handles, self.groups, strict=True):
            ys = np.column_stack([s.scale * rows[:, i[s.field]] for s in group.series])
            x, y = minmax_decimate(t, ys, BUCKETS)
            handle.data = (x, *(y[:, k] for k in range(y.shape[1])))
        newest = rows[-1, i["tick_monotonic_ns"]]
        self.newest_tick_ns = int(newest) if math.isfinite(newest) else 0

    def _clear(self) -> None:
        if self._blank:
            return
        self._blank = True
        empty = np.zeros(0, np.float64)
        for handle, group in zip(self.handles, self.groups, strict=True):
            handle.data = (empty, *(empty for _ in group.series))
