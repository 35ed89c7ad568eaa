"""`biartic design`: the LQR designs of both actuators' torque controllers (sec. 4.3).

Designed against the nominal device parameters, or a lab's own (`--device-params FILE`,
drivers/params/device_params_file.py, e.g. from `biartic identify`), exactly as the
control stack does before its loop starts; `--json` gives `SeaDesign.to_dict()` of each.
stdout holds only the designs; which file they come from goes to stderr.
Dataflow position: offline.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from biartic.commands.arguments import Subparsers, add_device_params_argument
from drivers.params.ankle_prosthesis import AnkleProsthesisParams
from drivers.params.bowden_actuator import BowdenActuatorParams
from drivers.params.device_params_file import DeviceParams, DeviceParamsError, load_device_params
from server.control.design import DesignTargets, SeaDesign, design_sea_controller
from server.control.sea_model import SeaModel


def register(subparsers: Subparsers) -> None:
    parser = subparsers.add_parser(
        "design",
        help="controller designs of the ankle and the Bowden actuator",
        description="LQR feedforward and PI state-feedback designs, sec. 4.3 of Zeiss et al.",
    )
    parser.add_argument(
        "--json",
        action="store_true",
        help='print one JSON object {"ankle": ..., "bowden": ...}',
    )
    add_device_params_argument(parser, "the nominal ones")
    parser.set_defaults(run=run)


def nominal_designs(device_params: DeviceParams | None = None) -> dict[str, SeaDesign]:
    """The ankle's and the Bowden actuator's design for the nominal parameters, with a
    device-parameter file's values in place of theirs."""
    ankle, bowden = (device_params or DeviceParams()).apply(
        AnkleProsthesisParams(), BowdenActuatorParams()
    )
    targets = DesignTargets()  # as the control stack asks: one in-process design for both
    return {
        "ankle": design_sea_controller(SeaModel.ankle(ankle), targets),
        "bowden": design_sea_controller(SeaModel.bowden(bowden), targets),
    }


def run(args: argparse.Namespace) -> int:
    file: Path | None = args.device_params
    try:
        device_params = load_device_params(None if file is None else file.resolve())
    except DeviceParamsError as error:
        print(f"biartic design: error: {error}", file=sys.stderr)
        return 2
    if file is not None:
        print(f"biartic design: designed from {device_params.describe()}", file=sys.stderr)
    designs = nominal_designs(device_params)
    if args.json:
        out = {name: design.to_dict() for name, design in designs.items()}
        print(json.dumps(out, indent=2, allow_nan=False))
    else:
        print("\n".join(table_lines(designs)))
    return 0


def _numbers(values: tuple[float, ...]) -> str:
    return ", ".join(f"{v:.4g}" for v in values)


def _poles(values: tuple[complex, ...]) -> str:
    return ", ".join(f"{p.real:.2f}{p.imag:+.2f}j" for p in values)


def table_lines(designs: dict[str, SeaDesign]) -> list[str]:
    """One row per quantity, one column per actuator."""
    rows: list[tuple[str, list[str]]] = [
        ("output", [f"{d.model.output_unit}" for d in designs.values()]),
        (
            "feedforward bandwidth (Hz)",
            [f"{d.feedforward_bandwidth_Hz:.3f}" for d in designs.values()],
        ),
        ("feedback bandwidth (Hz)", [f"{d.feedback_bandwidth_Hz:.3f}" for d in designs.values()]),
        ("k_FF, eq. (14)", [_numbers(d.feedforward_gain) for d in designs.values()]),
        ("prefilter f, eq. (14)", [f"{d.prefilter:.4g}" for d in designs.values()]),
        ("k_e, eq. (19)", [_numbers(d.feedback_gain) for d in designs.values()]),
        ("K_p, eq. (20)", [f"{d.proportional_gain:.4g}" for d in designs.values()]),
        ("K_i, eq. (19)", [f"{d.integral_gain:.4g}" for d in designs.values()]),
        ("Q = diag(q11, q22)", [_numbers(d.feedforward_weights) for d in designs.values()]),
        ("Q_e = diag(qe11, qe22, qe33)", [_numbers(d.feedback_weights) for d in designs.values()]),
        ("feedforward poles (Hz)", [_poles(d.feedforward_poles_Hz) for d in designs.values()]),
        ("feedback poles (Hz)", [_poles(d.feedback_poles_Hz) for d in designs.values()]),
        (
            "feedforward group delay (ms)",
            [f"{1e3 * d.feedforward_group_delay_s:.1f}" for d in designs.values()],
        ),
        (
            "i_FF,sat / i_max (A)",
            [
                f"{d.feedforward_current_limit_A:g} / {d.current_limit_A:g}"
                for d in designs.values()
            ],
        ),
    ]
    label_width = max(len(label) for label, _ in rows)
    widths = [
        max(len(name), *(len(cells[i]) for _, cells in rows)) for i, name in enumerate(designs)
    ]
    header = " " * label_width + "".join(
        f"  {name:<{w}}" for name, w in zip(designs, widths, strict=True)
    )
    lines = [header.rstrip()]
    for label, cells in rows:
        line = f"{label:<{label_width}}" + "".join(
            f"  {cell:<{w}}" for cell, w in zip(cells, widths, strict=True)
        )
        lines.append(line.rstrip())
    return lines
