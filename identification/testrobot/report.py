"""What sec. 4 found on the test robot, beside the truth and Table 1, as lines or JSON.

Each identified parameter has one row: its symbol, the experiment, the value found, the
truth (the simulated robot's, when there is one) and Table 1's, and the tolerance the
experiment is held to (docs/testrobot.md, "Identification (sec. 4)", says why each).
Dataflow position: `TestRobotIdentification` in -> `report_rows` -> the command's output.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

from identification.testrobot.chain import TestRobotIdentification


@dataclass(frozen=True, slots=True)
class Parameter:
    field: str
    """The TestRobotParams name."""
    symbol: str
    unit: str
    experiment: str
    tolerance: float
    """Relative: the largest |found / truth - 1| the experiment is held to."""


PARAMETERS = (
    Parameter("vertical_mass_kg", "m_1", "kg", "free fall, eq. (20)", 0.01),
    Parameter("guide_friction_N", "f", "N", "free fall, eq. (20)", 0.02),
    Parameter("vertical_gain_N_per_V", "k_1", "N/V", "vertical static gain", 0.01),
    Parameter("rotary_gain_Nm_per_V", "k_2", "Nm/V", "rotary static gain", 0.01),
    Parameter("rotary_viscous_Nm_s_per_rad", "b_r", "Nm s/rad", "swept sine, eq. (21)", 0.02),
    Parameter("thigh_inertia_kg_m2", "I_2z", "kg m^2", "swept sine, eq. (21)", 0.03),
    Parameter("shank_inertia_kg_m2", "I_3z", "kg m^2", "compound pendulum", 0.03),
    Parameter("shank_com_m", "c_3", "m", "compound pendulum", 0.01),
    Parameter("damper_flexion_N_s_per_m", "b_k flexion", "N s/m", "knee decay, eq. (10)", 0.05),
    Parameter("damper_extension_N_s_per_m", "b_k extension", "N s/m", "knee decay, eq. (10)", 0.05),
)


@dataclass(frozen=True, slots=True)
class Row:
    parameter: Parameter
    found: float
    truth: float | None
    table1: float

    @property
    def error(self) -> float | None:
        """found / truth - 1."""
        return None if self.truth is None else self.found / self.truth - 1.0

    @property
    def within_tolerance(self) -> bool | None:
        error = self.error
        return None if error is None else abs(error) <= self.parameter.tolerance


def report_rows(
    ident: TestRobotIdentification,
    table1: Mapping[str, float],
    truth: Mapping[str, float] | None = None,
) -> list[Row]:
    """One row per identified parameter; `truth` when the robot is a simulated one."""
    found = ident.values()
    return [
        Row(p, found[p.field], None if truth is None else truth[p.field], table1[p.field])
        for p in PARAMETERS
    ]


def report_lines(ident: TestRobotIdentification, rows: Sequence[Row]) -> list[str]:
    """A table of the rows and the eq. (21) coefficients of the stage alone."""
    lines = [
        f"{'parameter':<14} {'found':>11} {'truth':>11} {'error':>8} {'tol':>5} "
        f"{'Table 1':>11}  unit      experiment"
    ]
    for row in rows:
        p = row.parameter
        truth = "-" if row.truth is None else f"{row.truth:.5g}"
        error = "-" if row.error is None else f"{100.0 * row.error:+.2f}%"
        mark = "" if row.within_tolerance in (None, True) else " OUT"
        lines.append(
            f"{p.symbol:<14} {row.found:>11.5g} {truth:>11} {error:>8} {100 * p.tolerance:>4g}% "
            f"{row.table1:>11.5g}  {p.unit:<9} {p.experiment}{mark}"
        )
    inertia, damping = ident.stage_transfer_function
    lines.append(
        f"eq. (21), the stage alone: G_2(s) = 1 / ({inertia:.3f} s + {damping:.3f}) "
        "(paper: 1 / (0.1 s + 0.65))"
    )
    lines.append(
        f"hip inertia of the rigid leg J = {ident.hip_inertia_kg_m2:.3f} kg m^2; "
        f"the vertical staircase's weight {ident.weight_from_ramp_N:.1f} N against the free "
        f"fall's {ident.free_fall.moving_mass_kg * ident.known.gravity_m_per_s2:.1f} N"
    )
    return lines


def report_dict(ident: TestRobotIdentification, rows: Sequence[Row]) -> dict[str, object]:
    """The rows and the fits' quality, for `--json`."""
    inertia, damping = ident.stage_transfer_function
    return {
        "rig_type": "testrobot",
        "parameters": [
            {
                "field": r.parameter.field,
                "symbol": r.parameter.symbol,
                "unit": r.parameter.unit,
                "experiment": r.parameter.experiment,
                "found": r.found,
                "truth": r.truth,
                "table1": r.table1,
                "error": r.error,
                "tolerance": r.parameter.tolerance,
                "within_tolerance": r.within_tolerance,
            }
            for r in rows
        ],
        "stage_transfer_function": {"inertia_per_gain": inertia, "damping_per_gain": damping},
        "hip_inertia_kg_m2": ident.hip_inertia_kg_m2,
        "weight_from_staircase_N": ident.weight_from_ramp_N,
        "quality": {
            "free_fall_nrmse": ident.free_fall.nrmse,
            "vertical_gain_nrmse": ident.vertical_gain.nrmse,
            "rotary_gain_nrmse": ident.rotary_gain.nrmse,
            "sweep_nrmse": ident.sweep.nrmse,
            "damper_nrmse": list(ident.damper.nrmse),
            "pendulum_periods_s": [p.small_swing_period_s for p in ident.pendulum.periods],
        },
    }
