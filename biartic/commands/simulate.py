"""`biartic simulate`: walk the simulated rig in closed loop and report stride by stride.

Arguments become a `SimulationConfig` (whose ranges are the only ones), the run is
`server.simulate.run_simulation`, the report `biartic.report`. stdout carries only the
report (or, with `--json`, one JSON object); progress goes to stderr.
Dataflow position: entry point around the offline loop.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import TextIO

from biartic.commands.arguments import Subparsers, finite_float, whole_number
from biartic.report import report_lines
from server.normative import ReferenceCurveError
from server.simulate import (
    SimulationConfig,
    SimulationConfigError,
    SimulationResult,
    run_simulation,
)
from server.stack import ControllerKind

OPTIONS = {
    "speed_m_s": "--speed",
    "kappa": "--kappa",
    "stiffness_Nm_per_rad_kg": "--stiffness",
    "mass_kg": "--mass",
    "duration_s": "--duration",
    "controller": "--controller",
    "mismatch": "--mismatch",
    "seed": "--seed",
    "loading_factor": "--loading-factor",
    "reference_csv": "--reference-csv",
}
"""The option of each SimulationConfig field, to name it in error messages."""


def register(subparsers: Subparsers) -> None:
    d = SimulationConfig()
    parser = subparsers.add_parser(
        "simulate",
        help="closed-loop walking on the simulated rig, with a stride report",
        description="Walk the simulated rig with the control stack and report tracking.",
    )
    add = parser.add_argument
    add("--speed", type=finite_float, default=d.speed_m_s, help="gait speed in m/s (0.3-2)")
    add("--kappa", type=finite_float, default=d.kappa, help="Bowden share of M_ref (0-1)")
    add(
        "--stiffness",
        type=finite_float,
        default=d.stiffness_Nm_per_rad_kg,
        help="k_A per user mass in Nm/rad/kg (0-10)",
    )
    add("--mass", type=finite_float, default=d.mass_kg, help="user mass in kg (30-200)")
    add("--duration", type=finite_float, default=d.duration_s, help="simulated s (1-3600)")
    add(
        "--controller",
        choices=[kind.value for kind in ControllerKind],
        default=d.controller.value,
        help="torque controllers (default %(default)s)",
    )
    add(
        "--mismatch",
        type=finite_float,
        default=d.mismatch,
        help="plant parameters off nominal by up to this fraction (0-0.5)",
    )
    add("--seed", type=whole_number, default=d.seed, help="seed of the simulated rig")
    add(
        "--loading-factor",
        type=finite_float,
        default=d.loading_factor,
        help="share of the normative moment the wearer loads the foot with (0-1.5)",
    )
    add("--reference-csv", type=Path, default=None, help="own ankle reference curves (CSV)")
    add(
        "--paper-exact",
        action="store_true",
        help="the paper's controller without biartic's extensions (docs/control.md)",
    )
    add("--json", action="store_true", help="print one JSON object instead of the report")
    parser.set_defaults(run=lambda args: run(args, parser))


def config_from_args(args: argparse.Namespace, parser: argparse.ArgumentParser) -> SimulationConfig:
    """The config; a value out of range exits 2 with the option named."""
    try:
        return SimulationConfig(
            speed_m_s=args.speed,
            kappa=args.kappa,
            stiffness_Nm_per_rad_kg=args.stiffness,
            mass_kg=args.mass,
            duration_s=args.duration,
            controller=ControllerKind(args.controller),
            mismatch=args.mismatch,
            seed=args.seed,
            loading_factor=args.loading_factor,
            reference_csv=args.reference_csv,
            paper_exact=args.paper_exact,
        )
    except SimulationConfigError as error:
        value = error.value
        shown = f"{value:g}" if isinstance(value, float) else str(value)
        parser.error(f"argument {OPTIONS[error.field]}: {shown} {error.problem}")


def run(args: argparse.Namespace, parser: argparse.ArgumentParser) -> int:
    config = config_from_args(args, parser)
    progress = Progress(sys.stderr, config.duration_s)
    try:
        result = run_simulation(config, progress)
    except ReferenceCurveError as error:
        parser.error(f"argument --reference-csv: {error}")
    finally:
        progress.close()
    if args.json:
        print(json.dumps(result.to_dict(), allow_nan=False))
    else:
        print("\n".join(text_lines(result)))
    return 0


def text_lines(result: SimulationResult) -> list[str]:
    c = result.config
    header = (
        f"simulated {c.duration_s:g} s: {c.speed_m_s:g} m/s, {c.mass_kg:g} kg, kappa {c.kappa:g}, "
        f"k_A {c.stiffness_Nm_per_rad_kg:g} Nm/rad/kg, {c.controller.value}, "
        f"mismatch {c.mismatch:g} (seed {c.seed}), loading factor {c.loading_factor:g}"
    )
    return [
        header,
        f"reference: {result.reference_source}",
        "",
        *report_lines(result.metrics),
        "",
        f"realtime factor {result.realtime_factor:.1f} ({result.wall_time_s:.2f} s of wall time)",
    ]


class Progress:
    """Fraction done on stderr: one updating line on a terminal, else a line per 10 %."""

    def __init__(self, stream: TextIO, duration_s: float) -> None:
        self.stream = stream
        self.duration_s = duration_s
        self.interactive = stream.isatty()
        self._next_tenth = 0
        self._open_line = False

    def __call__(self, fraction: float) -> None:
        percent = 100.0 * fraction
        simulated = f"{fraction * self.duration_s:.0f} of {self.duration_s:g} s"
        if self.interactive:
            self.stream.write(f"\rsimulating: {percent:3.0f} % ({simulated})")
            self._open_line = True
        elif fraction * 10.0 >= self._next_tenth - 1e-9:
            self.stream.write(f"simulating: {percent:3.0f} % ({simulated})\n")
            self._next_tenth = int(fraction * 10.0 + 1e-9) + 1
        self.stream.flush()

    def close(self) -> None:
        if self._open_line:
            self.stream.write("\n")
            self.stream.flush()
            self._open_line = False
