"""`biartic simulate --rig-type testrobot`: the hip test robot under sliding-mode control.

The arguments become a `TestRobotConfig` (whose ranges are the only ones), the run is
`server.testrobot.simulate.run_testrobot`; stdout carries a few lines of metrics or, with
`--json`, one JSON object of the metrics and the config. `--force-peak 0` runs in the air.
`--prosthesis biarticular` walks the robot with the biarticular prosthesis instead of its
passive leg (`server.testrobot.prosthesis_run.run_prosthesis_on_robot`); then `--kappa`,
`--stiffness` and `--seed` mean what they mean on the bypass rig.
Dataflow position: entry point around the test robot's offline loop.
"""

from __future__ import annotations

import argparse
import json

from server.testrobot.prosthesis_run import (
    PROSTHESES,
    ProsthesisRunConfig,
    ProsthesisRunResult,
    run_prosthesis_on_robot,
)
from server.testrobot.simulate import TestRobotConfig, TestRobotConfigError, run_testrobot

OPTIONS = {"speed_m_s": "--speed", "duration_s": "--duration", "force_peak_N": "--force-peak"}
"""The option of each TestRobotConfig field, to name it in error messages."""
DEFAULT_FORCE_PEAK_N = TestRobotConfig().force_peak_N
BYPASS_ONLY = ("record", "reference_csv", "device_params")
"""Options of the bypass rig that mean nothing here and have no default to hide behind."""
BYPASS_WITH_DEFAULTS = (
    "kappa", "stiffness", "mass", "controller", "mismatch", "seed", "loading_factor",
    "paper_exact",
)  # fmt: skip
"""Options of the bypass rig that mean nothing here either: given a value other than
their default, they are refused rather than ignored."""
WITH_PROSTHESIS = ("kappa", "stiffness", "seed")
"""Of those, the ones the biarticular prosthesis on the robot takes."""
PROSTHESIS_OPTIONS = {
    **OPTIONS,
    "kappa": "--kappa",
    "stiffness_Nm_per_rad_kg": "--stiffness",
    "seed": "--seed",
}
"""The option of each ProsthesisRunConfig field, to name it in error messages."""
__all__ = ["PROSTHESES", "config_from_args", "prosthesis_config_from_args", "run"]


def config_from_args(args: argparse.Namespace, parser: argparse.ArgumentParser) -> TestRobotConfig:
    """The config; a value out of range exits 2 with the option named."""
    for name in BYPASS_ONLY:
        if getattr(args, name) is not None:
            option = "--" + name.replace("_", "-")
            parser.error(f"argument {option}: not with --rig-type testrobot")
    for name in BYPASS_WITH_DEFAULTS:
        if getattr(args, name) != parser.get_default(name):
            option = "--" + name.replace("_", "-")
            parser.error(f"argument {option}: not with --rig-type testrobot (the bypass rig's)")
    force_peak_N = DEFAULT_FORCE_PEAK_N if args.force_peak is None else args.force_peak
    try:
        return TestRobotConfig(
            speed_m_s=args.speed, duration_s=args.duration, force_peak_N=force_peak_N
        )
    except TestRobotConfigError as error:
        parser.error(f"argument {OPTIONS[error.field]}: {error.value:g} {error.problem}")


def prosthesis_config_from_args(
    args: argparse.Namespace, parser: argparse.ArgumentParser
) -> ProsthesisRunConfig:
    """The config of the prosthesis on the robot; refusals and ranges as above."""
    for name in BYPASS_ONLY:
        if getattr(args, name) is not None:
            option = "--" + name.replace("_", "-")
            parser.error(f"argument {option}: not with --rig-type testrobot")
    if args.mass != parser.get_default("mass"):
        parser.error(
            "argument --mass: not with --rig-type testrobot; the reference's user mass "
            "is the force peak's weight (--force-peak / g)"
        )
    for name in BYPASS_WITH_DEFAULTS:
        if name not in WITH_PROSTHESIS and getattr(args, name) != parser.get_default(name):
            option = "--" + name.replace("_", "-")
            parser.error(f"argument {option}: not with --rig-type testrobot (the bypass rig's)")
    force_peak_N = DEFAULT_FORCE_PEAK_N if args.force_peak is None else args.force_peak
    try:
        return ProsthesisRunConfig(
            speed_m_s=args.speed,
            duration_s=args.duration,
            force_peak_N=force_peak_N,
            kappa=args.kappa,
            stiffness_Nm_per_rad_kg=args.stiffness,
            seed=args.seed,
        )
    except TestRobotConfigError as error:
        problem = error.problem
        if error.field == "force_peak_N":
            problem += " (the prosthesis walks on the belt)"
        value = error.value
        shown = f"{value:g}" if isinstance(value, float) else str(value)
        parser.error(f"argument {PROSTHESIS_OPTIONS[error.field]}: {shown} {problem}")


def run(args: argparse.Namespace, parser: argparse.ArgumentParser) -> int:
    if args.prosthesis == "biarticular":
        return _run_prosthesis(prosthesis_config_from_args(args, parser), json_out=args.json)
    result = run_testrobot(config_from_args(args, parser))
    if args.json:
        print(json.dumps(result.to_dict(), allow_nan=False))
        return 0
    c, m = result.config, result.metrics
    where = "in the air" if c.force_peak_N == 0.0 else f"landed to {c.force_peak_N:g} N"
    stance = (
        "no ground contact"
        if m.hip_vertical_rmse_mm_stance is None or m.thigh_angle_rmse_deg_stance is None
        else f"stance {m.hip_vertical_rmse_mm_stance:.2f} mm, "
        f"{m.thigh_angle_rmse_deg_stance:.3f} deg"
    )
    print(
        "\n".join(
            [
                f"test robot, {c.duration_s:g} s at {c.speed_m_s:g} m/s, {where}",
                f"hip vertical RMSE {m.hip_vertical_rmse_mm:.2f} mm, thigh angle RMSE "
                f"{m.thigh_angle_rmse_deg:.3f} deg ({stance})",
                f"knee {m.knee_angle_min_deg:.1f} to {m.knee_angle_max_deg:.1f} deg, "
                f"ground force peak {m.ground_force_peak_N:.0f} N",
                f"voltages up to {m.vertical_voltage_max_V:.2f} V vertical, "
                f"{m.rotary_voltage_max_V:.2f} V rotary",
                f"realtime factor {m.realtime_factor:.1f}",
            ]
        )
    )
    return 0


def _run_prosthesis(config: ProsthesisRunConfig, *, json_out: bool) -> int:
    result = run_prosthesis_on_robot(config)
    if json_out:
        print(json.dumps(result.to_dict(), allow_nan=False))
        return 0
    print("\n".join(prosthesis_lines(result)))
    return 0


def prosthesis_lines(result: ProsthesisRunResult) -> list[str]:
    """A few lines of both control systems' metrics and the knee's motion."""
    c, m, d = result.config, result.robot, result.to_dict()

    def num(key: str, fmt: str) -> str:
        value = d.get(key)
        return "-" if not isinstance(value, float | int) else format(value, fmt)

    return [
        f"test robot with the biarticular prosthesis, {c.duration_s:g} s at "
        f"{c.speed_m_s:g} m/s, landed to {c.force_peak_N:g} N, kappa {c.kappa:g} "
        f"(user mass {c.user_mass_kg:.1f} kg)",
        f"hip vertical RMSE {m.hip_vertical_rmse_mm:.2f} mm, thigh angle RMSE "
        f"{m.thigh_angle_rmse_deg:.3f} deg, ground force peak {m.ground_force_peak_N:.0f} N",
        f"strides {num('strides', 'd')} (touchdowns {num('detected_touchdowns', 'd')} detected, "
        f"{num('true_strides', 'd')} true), ankle torque RMSE "
        f"{num('ankle_torque_rmse_Nm', '.2f')} Nm, prosthesis "
        f"{num('prosthesis_torque_rmse_Nm', '.2f')} Nm, "
        f"Bowden {num('bowden_force_rmse_N', '.1f')} N",
        f"knee in stance {num('knee_stance_min_deg', '.1f')} to "
        f"{num('knee_stance_max_deg', '.1f')} deg, in swing {num('knee_swing_min_deg', '.1f')} "
        f"to {num('knee_swing_max_deg', '.1f')} deg; swing knee torque max "
        f"{num('swing_knee_torque_max_Nm', '.2f')} Nm, "
        f"rms {num('swing_knee_torque_rms_Nm', '.2f')} Nm",
        f"realtime factor {m.realtime_factor:.1f}",
    ]
