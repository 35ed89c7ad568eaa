"""The identification as text: the full report file and the command's short summary.

`report_lines` gives every value of the device tables with its standard error, source
and nrmse, the fitted ratios to c (what the steps determine), the cable's offsets and
hysteresis, and how each experiment ended; `summary_lines` is the few lines `biartic
identify` prints.
Dataflow position: an output of `biartic identify`, beside the device file.
"""

from __future__ import annotations

from pathlib import Path

from identification.device_file import Table
from identification.identify import Identification
from identification.spring_fit import Hysteresis, SpringFit
from identification.step_fit import StepFit

RATIO_NAMES = (("J/c", "A s^2/rad"), ("d/c", "A s/rad"), ("M_C/c", "A"))


def _value(value: float, error: float | None) -> str:
    if error is None:
        return f"{value:.6g}"
    relative = f" ({abs(error / value):.2%})" if value else ""
    return f"{value:.6g} +/- {error:.2g}{relative}"


def _table_lines(name: str, table: Table) -> list[str]:
    lines = [f"[{name}]"]
    for key, e in table.entries.items():
        where = e.source if e.experiment is None else f"{e.source}, {e.experiment}"
        quality = "" if e.nrmse is None else f", nrmse {e.nrmse:.2%}"
        lines.append(f"  {key:30s} {_value(e.value, e.standard_error)}  [{where}{quality}]")
    lines += [f"  note: {c}" for c in table.comments]
    return lines


def _step_lines(fit: StepFit) -> list[str]:
    c = fit.torque_constant_Nm_per_A
    lines = [
        f"{fit.experiment}: {len(fit.steps)} steps, nrmse {fit.nrmse:.3%} of the velocity range",
        f"  ratios to c (the steps fix these; c = {c:g} Nm/A from the data sheet):",
    ]
    for (name, unit), value, error in zip(RATIO_NAMES, fit.theta, fit.standard_errors, strict=True):
        lines.append(f"    {name:6s} {_value(value, error)} {unit}")
    lines.append(f"    time constant J/d {fit.theta[0] / fit.theta[1]:.4g} s")
    heights = ", ".join(f"{s.amplitude_A:+.3g} A ({len(s.current_A)} ms)" for s in fit.steps)
    lines.append(f"  steps: {heights}")
    return lines


def _hysteresis(h: Hysteresis | None) -> str:
    if h is None:
        return "not measured (no loading and unloading both)"
    return f"mean {h.mean_gap_N:+.2f} N, largest {h.max_gap_N:+.2f} N (loading minus unloading)"


def _spring_lines(fit: SpringFit) -> list[str]:
    data = fit.data
    lines = [
        f"cable-spring: {len(data.force_N)} taut samples, F_B up to {data.force_N.max():.1f} N, "
        f"nrmse {fit.nrmse:.3%} of the force range",
        f"  a {_value(fit.a_N_per_m2, fit.a_se)} N/m^2, b {_value(fit.b_N_per_m, fit.b_se)} N/m",
        f"  k_B at 100 N: {(fit.b_N_per_m**2 + 400.0 * fit.a_N_per_m2) ** 0.5:.5g} N/m",
        f"  hysteresis: {_hysteresis(fit.hysteresis)}",
    ]
    for label, x0, se, h in zip(
        data.labels, fit.offsets_m, fit.offsets_se, fit.part_hysteresis, strict=True
    ):
        lines.append(f"  {label}: offset x0 {x0 * 1e3:.4f} +/- {se * 1e3:.2g} mm")
        lines.append(f"    hysteresis: {_hysteresis(h)}")
    return lines


def report_lines(ident: Identification, recording: Path, tables: dict[str, Table]) -> list[str]:
    lines = [f"Identification of {recording}", ""]
    for name, run in ident.runs.items():
        lines.append(
            f"{name}: t {run.begin_t_s:.3f}-{run.end_t_s:.3f} s, {len(run.steps)} steps, "
            f"{len(run.parts)} parts, ended: {run.outcome}"
        )
    lines += [f"note: {note}" for note in ident.notes]
    for fit in (ident.ankle, ident.bowden):
        if fit is not None:
            lines += ["", *_step_lines(fit)]
    if ident.cable is not None:
        lines += ["", *_spring_lines(ident.cable)]
    lines.append("")
    for name, table in tables.items():
        lines += [*_table_lines(name, table), ""]
    return lines


def summary_lines(ident: Identification) -> list[str]:
    lines = []
    for fit in (ident.ankle, ident.bowden):
        if fit is not None:
            J, d, M = fit.theta
            lines.append(
                f"{fit.experiment}: {len(fit.steps)} steps, J/c {J:.4g}, d/c {d:.4g}, "
                f"M_C/c {M:.4g} A, nrmse {fit.nrmse:.2%}"
            )
    if ident.cable is not None:
        f = ident.cable
        lines.append(
            f"cable-spring: a {f.a_N_per_m2:.5g} N/m^2, b {f.b_N_per_m:.5g} N/m, "
            f"nrmse {f.nrmse:.2%}, hysteresis {_hysteresis(f.hysteresis)}"
        )
    lines += [f"note: {note}" for note in ident.notes]
    return lines
