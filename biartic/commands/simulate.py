"""`biartic simulate`: walk the simulated rig in closed loop and report stride by stride.

Arguments become a `SimulationConfig` (whose ranges are the only ones), the run is
`server.simulate.run_simulation`, the report `contract.report`. stdout carries only the
report (or, with `--json`, one JSON object); progress goes to stderr. `--record FILE`
writes the run's telemetry as a session file (recordings/format.py, mode `simulated`),
which `biartic report` reads like any recorded session. `--rig-type testrobot` walks the
hip test robot instead (biartic/commands/simulate_testrobot.py). `--device-params FILE` designs
the controllers from a lab's device parameters (the simulated plant stays the nominal
one, perturbed by `--mismatch`); `--json` and the session's metadata name the file.
Dataflow position: entry point around the offline loop.
"""

from __future__ import annotations

import argparse
import importlib.metadata
import json
import sys
from pathlib import Path
from typing import TextIO

from biartic.commands import simulate_testrobot
from biartic.commands.arguments import (
    Subparsers,
    add_device_params_argument,
    finite_float,
    whole_number,
)
from contract.bus import SERVER_VERSION
from contract.report import report_lines
from drivers.backends import DeviceParamsError, load_device_params
from recordings.session_writer import SessionWriter
from server.normative import ReferenceCurveError
from server.simulate import (
    SIMULATION_RANGES,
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
RECORD_RIG = "sim"
RIG_TYPES = ("bypass", "testrobot")
RECORD_BATCH_TICKS = 1000
"""Samples per `SessionWriter.add_samples` call when recording a run."""


def _range(field: str) -> str:
    """A field's accepted range for its help, from SIMULATION_RANGES (the parameter table)."""
    low, high, _ = SIMULATION_RANGES[field]
    return f"{low:g}-{high:g}"


def register(subparsers: Subparsers) -> None:
    d = SimulationConfig()
    parser = subparsers.add_parser(
        "simulate",
        help="closed-loop walking on the simulated rig, with a stride report",
        description="Walk the simulated rig with the control stack and report tracking.",
    )
    add = parser.add_argument
    add(
        "--rig-type",
        choices=RIG_TYPES,
        default=RIG_TYPES[0],
        help="the bypass rig (default) or the hip test robot of Richter et al. 2014",
    )
    add(
        "--prosthesis",
        choices=simulate_testrobot.PROSTHESES,
        default=simulate_testrobot.PROSTHESES[0],
        help="test robot: its own passive leg (default) or the biarticular prosthesis of "
        "Zeiss et al. 2020 under the bypass rig's controllers (then --kappa applies)",
    )
    add(
        "--force-peak",
        type=finite_float,
        default=None,
        metavar="N",
        help="test robot: land until the load cell's peak per stride is this "
        f"(default {simulate_testrobot.DEFAULT_FORCE_PEAK_N:g}; 0 stays in the air)",
    )
    add(
        "--speed",
        type=finite_float,
        default=d.speed_m_s,
        help=f"gait speed in m/s ({_range('speed_m_s')})",
    )
    add(
        "--kappa",
        type=finite_float,
        default=d.kappa,
        help=f"Bowden share of M_ref ({_range('kappa')})",
    )
    add(
        "--stiffness",
        type=finite_float,
        default=d.stiffness_Nm_per_rad_kg,
        help=f"k_A per user mass in Nm/rad/kg ({_range('stiffness_Nm_per_rad_kg')})",
    )
    add(
        "--mass",
        type=finite_float,
        default=d.mass_kg,
        help=f"user mass in kg ({_range('mass_kg')})",
    )
    add(
        "--duration",
        type=finite_float,
        default=d.duration_s,
        help=f"simulated s ({_range('duration_s')})",
    )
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
        help=f"plant parameters off nominal by up to this fraction ({_range('mismatch')})",
    )
    add("--seed", type=whole_number, default=d.seed, help="seed of the simulated rig")
    add(
        "--loading-factor",
        type=finite_float,
        default=d.loading_factor,
        help="share of the normative moment the wearer loads the foot with "
        f"({_range('loading_factor')})",
    )
    add("--reference-csv", type=Path, default=None, help="own ankle reference curves (CSV)")
    add(
        "--paper-exact",
        action="store_true",
        help="the paper's controller without biartic's extensions (docs/control.md)",
    )
    add_device_params_argument(parser, "the nominal ones (the simulated plant stays nominal)")
    add("--json", action="store_true", help="print one JSON object instead of the report")
    add(
        "--record",
        type=Path,
        default=None,
        metavar="FILE",
        help="also write the run as a session file (.mcap) for biartic report; never overwrites",
    )
    parser.set_defaults(run=lambda args: run(args, parser))


def config_from_args(args: argparse.Namespace, parser: argparse.ArgumentParser) -> SimulationConfig:
    """The config; a value out of range or a bad device-parameter file exits 2 with the
    option named."""
    device_params_file: Path | None = None
    if args.device_params is not None:
        device_params_file = args.device_params.resolve()
        try:  # before the run, which may take minutes
            load_device_params(device_params_file)
        except DeviceParamsError as error:
            parser.error(f"argument --device-params: {error}")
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
            device_params_file=device_params_file,
        )
    except SimulationConfigError as error:
        value = error.value
        shown = f"{value:g}" if isinstance(value, float) else str(value)
        parser.error(f"argument {OPTIONS[error.field]}: {shown} {error.problem}")


def run(args: argparse.Namespace, parser: argparse.ArgumentParser) -> int:
    if args.rig_type == "testrobot":
        return simulate_testrobot.run(args, parser)
    robot_only = {
        "--force-peak": args.force_peak is not None,
        "--prosthesis": args.prosthesis != parser.get_default("prosthesis"),
    }
    for option in (option for option, given in robot_only.items() if given):
        parser.error(f"argument {option}: only with --rig-type testrobot")
    config = config_from_args(args, parser)
    record: Path | None = args.record
    if record is not None:  # before the run, which may take minutes
        if record.exists():
            parser.error(f"argument --record: {record} exists; a session file is never overwritten")
        if not record.parent.is_dir():
            parser.error(f"argument --record: {record.parent} is not a directory")
    progress = Progress(sys.stderr, config.duration_s)
    try:
        result = run_simulation(config, progress)
    except ReferenceCurveError as error:
        parser.error(f"argument --reference-csv: {error}")
    except DeviceParamsError as error:  # the file changed since it was checked
        parser.error(f"argument --device-params: {error}")
    finally:
        progress.close()
    if args.json:
        print(json.dumps(result.to_dict(), allow_nan=False))
    else:
        print("\n".join(text_lines(result)))
    if record is not None:
        try:
            samples = record_session(result, record)
        except OSError as error:
            print(f"biartic simulate: error: cannot record to {record}: {error}", file=sys.stderr)
            return 1
        print(f"recorded {samples} samples to {record}", file=sys.stderr)
    return 0


def record_session(result: SimulationResult, path: Path) -> int:
    """Write the run as a complete session file; returns the samples written.

    Raises OSError, FileExistsError among them (the file is opened with "xb").
    """
    c = result.config
    design: dict[str, object] = dict(result.designs)
    writer = SessionWriter(
        path,
        RECORD_RIG,
        software_version=_software_version(),
        server_version=SERVER_VERSION,
        mode="simulated",
        start_params={
            "kappa": c.kappa,
            "ankle_stiffness_Nm_per_rad_kg": c.stiffness_Nm_per_rad_kg,
            "gait_speed_m_s": c.speed_m_s,
            "user_mass_kg": c.mass_kg,
        },
        user_mass_kg=c.mass_kg,
        design=design,
        toe_off_phase=result.toe_off_phase,
        device_params=result.device_params.describe(),
    )
    try:
        for start in range(0, len(result.samples), RECORD_BATCH_TICKS):
            writer.add_samples(result.samples[start : start + RECORD_BATCH_TICKS])
        writer.close(ended="simulation finished")
    except OSError:
        writer.abandon()
        raise
    return writer.samples


def _software_version() -> str:
    try:
        return importlib.metadata.version("biartic")
    except importlib.metadata.PackageNotFoundError:
        return "unknown"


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
    """Fraction done on stderr: one updating line on a terminal, else a line per 10 %.

    `total` is in `unit` (simulated seconds by default); a terminal line is rewritten only
    when its text changes, so a caller may report as often as it likes.
    """

    def __init__(
        self,
        stream: TextIO,
        total: float,
        *,
        label: str = "simulating",
        unit: str = "s",
        decimals: int = 0,
    ) -> None:
        self.stream = stream
        self.total = total
        self.label = label
        self.unit = unit
        self.decimals = decimals
        self.interactive = stream.isatty()
        self._next_tenth = 0
        self._open_line = False
        self._shown = ""

    def __call__(self, fraction: float) -> None:
        percent = 100.0 * fraction
        done = f"{fraction * self.total:.{self.decimals}f} of {self.total:g} {self.unit}"
        text = f"{self.label}: {percent:3.0f} % ({done})"
        if self.interactive:
            if text == self._shown:
                return
            self.stream.write(f"\r{text}")
            self._shown, self._open_line = text, True
        elif fraction * 10.0 >= self._next_tenth - 1e-9:
            self.stream.write(f"{text}\n")
            self._next_tenth = int(fraction * 10.0 + 1e-9) + 1
        else:
            return
        self.stream.flush()

    def close(self) -> None:
        if self._open_line:
            self.stream.write("\n")
            self.stream.flush()
            self._open_line = False
