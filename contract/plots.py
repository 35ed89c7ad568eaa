"""Which telemetry a console plots together: plot groups of series, declared by the rig.

A rig's description (contract/description.py) lists its plot groups; each series names a
number field of the rig type's telemetry sample and a scale into the group's unit, so a
console plots any rig type without knowing its fields.
Dataflow position: the contract, inside a rig's description.
"""

from __future__ import annotations

import msgspec


class PlotSeries(msgspec.Struct, frozen=True, kw_only=True):
    """One line of a plot: a telemetry field times a scale."""

    label: str
    field: str
    """A number field of the rig type's telemetry sample (contract/rig_types.py)."""
    scale: float = 1.0
    """Multiplies the field into the group's unit (180/pi for rad to deg; r_ankle for
    the cable's ankle torque M_B = r_ankle F_B)."""
    colour: str = ""
    """CSS colour; empty: the console's choice."""


class PlotGroup(msgspec.Struct, frozen=True, kw_only=True):
    """The series a console draws in one plot, all in one unit."""

    title: str
    unit: str
    """The unit every series is shown in (`-` for none)."""
    series: list[PlotSeries]
