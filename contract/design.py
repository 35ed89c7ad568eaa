"""The controllers' design as the server answers it on biartic/<rig>/design.

The loop reports it once its controllers are built; the recorder keeps it in each
session file (`controller_design.json`), so a file says which gains it ran with. The
union is tagged by `controller` (`ff-pisf` or `pid`, the server's controller kinds), which
was the first key of the design object before it was declared, so the JSON is unchanged.
Numbers are the design's own: gains per unit of the actuator's output (Nm for the ankle,
N for the Bowden cable), poles as [real, imaginary] in Hz.
Dataflow position: beside the loop, read once after the controllers are built.
"""

from __future__ import annotations

import msgspec


class SeaModelDesign(msgspec.Struct, frozen=True, kw_only=True):
    """The series-elastic actuator model a design is made for (sec. 3 of Zeiss et al.)."""

    inertia: float
    damping: float
    current_gain_per_A: float
    stiffness: float
    output_unit: str
    """Nm (the ankle) or N (the Bowden cable)."""
    current_limit_A: float


class SeaActuatorDesign(msgspec.Struct, frozen=True, kw_only=True):
    """One actuator's LQR feedforward and PI state-feedback design (sec. 4)."""

    model: SeaModelDesign
    period_s: float
    feedforward_gain: tuple[float, float]
    """k_FF^T of eq. (14)."""
    prefilter: float
    """f of eq. (14)."""
    feedforward_current_limit_A: float
    """i_FF,sat of eq. (15)."""
    feedback_gain: tuple[float, float, float]
    """k_e^T of eq. (19)/(21)."""
    proportional_gain: float
    """K_p of eq. (20)."""
    integral_gain: float
    antiwindup_time_constant_s: float
    """T_aw of eq. (22)."""
    feedforward_weights: tuple[float, float]
    feedback_weights: tuple[float, float, float]
    feedforward_bandwidth_Hz: float
    feedback_bandwidth_Hz: float
    feedforward_poles_Hz: list[tuple[float, float]]
    feedback_poles_Hz: list[tuple[float, float]]
    feedforward_group_delay_s: float


class PidActuatorDesign(msgspec.Struct, frozen=True, kw_only=True):
    """One actuator's baseline PID gains, per unit of its output."""

    proportional_A_per_unit: float
    integral_A_per_unit_s: float
    derivative_A_s_per_unit: float
    derivative_filter_Hz: float
    feedforward_A_per_unit: float
    current_limit_A: float
    period_s: float


class _Design(msgspec.Struct, frozen=True, kw_only=True, tag_field="controller"):
    pass


class SeaControllerDesign(_Design, frozen=True, tag="ff-pisf"):
    """The paper's controllers on both actuators."""

    period_s: float
    ankle: SeaActuatorDesign
    bowden: SeaActuatorDesign
    toe_off_phase: float
    """The normative toe-off at the start's gait speed: the stride metrics' swing."""
    cache: dict[str, str | list[str]] = {}
    """Where the designs came from (the server's design cache); empty where unknown."""


class PidControllerDesign(_Design, frozen=True, tag="pid"):
    """The baseline PID controllers on both actuators."""

    period_s: float
    ankle: PidActuatorDesign
    bowden: PidActuatorDesign
    toe_off_phase: float
    cache: dict[str, str | list[str]] = {}
    """Where the designs came from (the server's design cache); empty where unknown."""


ControllerDesign = SeaControllerDesign | PidControllerDesign
