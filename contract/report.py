"""The human-readable stride report: per-stride lines, a summary with units, phase errors.

Text only, from a `StrideMetrics` alone, so a simulated run and a recorded file read the
same; `robot_report_lines` is the test robot's, from a `RobotMetrics`.
Dataflow position: after `contract.metrics`, the last step before stdout.
"""

from __future__ import annotations

from contract.metrics import StrideMetrics, TrackingSummary
from contract.testrobot_metrics import RobotMetrics


def _number(value: float | None, digits: int = 1, width: int = 0) -> str:
    return f"{'-' if value is None else f'{value:.{digits}f}':>{width}}"


def stride_lines(metrics: StrideMetrics) -> list[str]:
    header = (
        f"{'stride':>6} {'start_s':>8} {'T_s':>6} {'M_ref,pk_Nm':>11} {'RMSE_M_ankle_Nm':>15} "
        f"{'RMSE_M_P_Nm':>11} {'F_B,des,pk_N':>12} {'RMSE_F_B_N':>10} {'kappa':>5}"
    )
    lines = [header]
    for row in metrics.per_stride:
        lines.append(
            f"{row.index:>6d} {row.start_t_s:>8.2f} {row.duration_s:>6.3f} "
            f"{row.ankle_torque_ref_peak_Nm:>11.1f} {row.ankle_torque_rmse_Nm:>15.2f} "
            f"{row.prosthesis_torque_rmse_Nm:>11.2f} {row.bowden_force_peak_N:>12.1f} "
            f"{_number(row.bowden_force_rmse_N, 2, 10)} {_number(row.kappa, 2, 5)}"
        )
    return lines


def summary_lines(summary: TrackingSummary) -> list[str]:
    items = (
        ("evaluated strides", str(summary.strides), ""),
        ("stride time", _number(summary.stride_time_s, 3), "s"),
        ("peak reference ankle torque M_ref", _number(summary.ankle_torque_peak_Nm), "Nm"),
        ("ankle torque RMSE (M_ankle - M_ref)", _number(summary.ankle_torque_rmse_Nm, 2), "Nm"),
        (
            "prosthesis torque RMSE (M_P - M_P,des)",
            _number(summary.prosthesis_torque_rmse_Nm, 2),
            "Nm",
        ),
        ("peak desired Bowden force F_B,des", _number(summary.bowden_force_peak_N), "N"),
        ("Bowden force RMSE, F_B,des >= peak/2", _number(summary.bowden_force_rmse_N, 2), "N"),
        ("swing knee torque, max |M_knee|", _number(summary.swing_knee_torque_max_Nm, 2), "Nm"),
        ("swing knee torque, RMS", _number(summary.swing_knee_torque_rms_Nm, 2), "Nm"),
        ("detected touchdowns", str(summary.detected_touchdowns), ""),
    )
    return [f"  {label:<40} {value:>9} {unit}".rstrip() for label, value, unit in items]


def report_lines(metrics: StrideMetrics) -> list[str]:
    """The whole report, section by section."""
    lines = ["per stride:", *stride_lines(metrics), "", "summary:"]
    lines += summary_lines(metrics.summary)
    if metrics.truth is not None:
        truth = metrics.truth
        t = truth.touchdowns
        offset = _number(t.touchdown_offset_vs_true_ms_mean)
        spread = _number(t.touchdown_offset_vs_true_ms_sd)
        knee_max = _number(truth.swing_knee_torque_true_stance_max_Nm, 2)
        knee_rms = _number(truth.swing_knee_torque_true_stance_rms_Nm, 2)
        lines += [
            "",
            "against the simulated wearer's truth (no recording has these):",
            f"  {'knee torque in true swing, max |M_knee|':<40} {knee_max:>9} Nm",
            f"  {'knee torque in true swing, RMS':<40} {knee_rms:>9} Nm",
            f"  {'true heel strikes / detected touchdowns':<40} "
            f"{t.true_strides:>4d} / {metrics.summary.detected_touchdowns}",
            f"  {'missed / extra touchdowns':<40} "
            f"{t.missed_touchdowns_vs_true:>4d} / {t.extra_touchdowns_vs_true}",
            f"  {'offset detected - true, mean (SD)':<40} {offset:>9} ({spread}) ms",
        ]
    lines += [
        "",
        "errors by gait phase:",
        f"  {'phase':<9} {'ticks':>6} {'mean_M_ref_Nm':>13} {'RMSE_M_P_Nm':>11} {'RMSE_F_B_N':>10}",
    ]
    for b in metrics.phase_bins:
        lines.append(
            f"  {b.phase_start:.1f}-{b.phase_end:.1f}   {b.ticks:>6d} "
            f"{_number(b.ankle_torque_ref_mean_Nm, 1, 13)} "
            f"{_number(b.prosthesis_torque_rmse_Nm, 2, 11)} {_number(b.bowden_force_rmse_N, 2, 10)}"
        )
    if len(metrics.kappa_blocks) > 1:
        lines += ["", "blocks of constant kappa:"]
        for block in metrics.kappa_blocks:
            lines.append(f"  kappa {block.kappa:.2f}, {block.start_t_s:.1f}-{block.end_t_s:.1f} s:")
            lines += ["  " + line for line in summary_lines(block.summary)]
    return lines


def robot_report_lines(metrics: RobotMetrics) -> list[str]:
    """The test robot's report: per-stride lines, then the whole run's summary."""
    header = (
        f"{'stride':>6} {'start_s':>8} {'T_s':>6} {'F_GV,pk_N':>9} {'RMSE_q1_mm':>10} "
        f"{'RMSE_q2_deg':>11} {'stance':>6} {'bias_mm':>7}"
    )
    lines = ["per stride:", header]
    for row in metrics.per_stride:
        lines.append(
            f"{row.index:>6d} {row.start_t_s:>8.2f} {row.duration_s:>6.3f} "
            f"{_number(row.ground_force_peak_N, 1, 9)} {_number(row.hip_vertical_rmse_mm, 2, 10)} "
            f"{_number(row.thigh_angle_rmse_deg, 2, 11)} {row.stance_ticks:>6d} "
            f"{_number(row.vertical_bias_mm, 1, 7)}"
        )
    s = metrics.summary
    items = (
        ("ticks (stance)", f"{s.ticks} ({s.stance_ticks})", ""),
        ("complete strides", str(s.strides), ""),
        ("hip vertical RMSE, q1_d - q1", _number(s.hip_vertical_rmse_mm, 2), "mm"),
        ("  in stance", _number(s.hip_vertical_rmse_mm_stance, 2), "mm"),
        ("thigh angle RMSE, q2_d - q2", _number(s.thigh_angle_rmse_deg, 2), "deg"),
        ("  in stance", _number(s.thigh_angle_rmse_deg_stance, 2), "deg"),
        ("knee angle q3, min", _number(s.knee_angle_min_deg, 1), "deg"),
        ("knee angle q3, max", _number(s.knee_angle_max_deg, 1), "deg"),
        ("ground force peak, settled strides", _number(s.ground_force_peak_N, 1), "N"),
        ("ground force, max", _number(s.ground_force_max_N, 1), "N"),
        ("vertical voltage, max |u1|", _number(s.vertical_voltage_max_V, 2), "V"),
        ("rotary voltage, max |u2|", _number(s.rotary_voltage_max_V, 2), "V"),
        ("ticks with a non-finite reading", str(s.nonfinite_ticks), ""),
    )
    lines += ["", "summary:"]
    lines += [f"  {label:<40} {value:>11} {unit}".rstrip() for label, value, unit in items]
    return lines
