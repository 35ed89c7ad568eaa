"""`biartic simulate --rig-type testrobot`: the hip test robot under sliding-mode control.

The arguments become a `TestRobotConfig` (whose ranges are the only ones), the run is
`server.testrobot.simulate.run_testrobot`; stdout carries a few lines of metrics or, with
`--json`, one JSON object of the metrics and the config. `--force-peak 0` runs in the air.
Dataflow position: entry point around the test robot's offline loop.
"""

from __future__ import annotations

import argparse
import json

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


def run(args: argparse.Namespace, parser: argparse.ArgumentParser) -> int:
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
