"""A closed-loop walking run against the simulated rig, as fast as the computer goes.

Builds the world (normative curves, `SimulatedRig`), the reference (normative or a lab's
CSV) and the `ControlStack` (designed from the nominal device parameters, or from a lab's
device-parameter file: the plant stays the nominal one, perturbed by `mismatch`), then
runs `for tick in SimulatedClock(...)` with no bus: the stack sees only the rig's
devices, while the wearer's ground truth is noted beside each telemetry sample for the
metrics. Dataflow position: the offline counterpart of the
real-time server's loop; `biartic simulate` and tests drive it.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from contract.messages import TelemetrySample
from contract.metrics import (
    StrideMetrics,
    TelemetryColumns,
    TruthColumns,
    columns_from_samples,
    stride_metrics,
)
from drivers.backends import DeviceParams, SimSettings, load_device_params, open_backend
from drivers.interfaces import RigBackend, SimulationControls
from server.clock import SimulatedClock
from server.control.design_summary import design_dict
from server.normative import (
    AnkleReferenceCurves,
    GaitCurves,
    ankle_reference,
    load_reference_csv,
    normative_curves,
)
from server.params import PARAM_SPECS, ControlParams
from server.reference import ReferenceTable
from server.rig_loop import bring_up
from server.stack import (
    ControllerKind,
    ControllerOptions,
    ControlStack,
)

SIMULATION_PARAMS: dict[str, str] = {
    "speed_m_s": "gait_speed_m_s",
    "kappa": "kappa",
    "stiffness_Nm_per_rad_kg": "ankle_stiffness_Nm_per_rad_kg",
    "mass_kg": "user_mass_kg",
}
"""The operator parameter (server/params.py, PARAM_TABLE) behind each SimulationConfig
field: its range and default are the table's."""
SIMULATION_RANGES: dict[str, tuple[float, float, str]] = {
    **{
        field: (PARAM_SPECS[name].min, PARAM_SPECS[name].max, PARAM_SPECS[name].unit)
        for field, name in SIMULATION_PARAMS.items()
    },
    "duration_s": (1.0, 3600.0, "s"),
    "mismatch": (0.0, 0.5, ""),
    "loading_factor": (0.0, 1.5, ""),
}
"""Accepted [low, high] and unit of each numeric field: those of the parameter table and
WearerParams, and a run of one second to one hour."""


class SimulationConfigError(ValueError):
    """A SimulationConfig field out of range; `field` names it for the caller's message."""

    def __init__(self, field: str, value: object, problem: str) -> None:
        super().__init__(f"{field}={value!r} {problem}")
        self.field = field
        self.value = value
        self.problem = problem


@dataclass(frozen=True, slots=True)
class SimulationConfig:
    """One run: who walks how, with which controller, for how long."""

    speed_m_s: float = PARAM_SPECS["gait_speed_m_s"].default
    kappa: float = PARAM_SPECS["kappa"].default
    """Share of plantarflexion torque on the Bowden cable, eq. (25)-(26)."""
    stiffness_Nm_per_rad_kg: float = PARAM_SPECS["ankle_stiffness_Nm_per_rad_kg"].default
    """k_A / m_user of eq. (24)."""
    mass_kg: float = PARAM_SPECS["user_mass_kg"].default
    duration_s: float = 60.0
    controller: ControllerKind = ControllerKind.FF_PISF
    mismatch: float = 0.0
    """Plant parameters differ from the controllers' nominal ones by up to this fraction."""
    seed: int = 1
    loading_factor: float = SimSettings().loading_factor
    reference_csv: Path | None = None
    """A lab's own ankle reference instead of the normative one at `speed_m_s`."""
    paper_exact: bool = False
    """Run sec. 4 and 5.1 of the paper without biartic's extensions (docs/control.md)."""
    device_params_file: Path | None = None
    """A lab's device parameters (drivers/params/device_params_file.py) to design the
    controllers from instead of the nominal ones; the simulated plant stays nominal."""

    def __post_init__(self) -> None:
        for name, (low, high, unit) in SIMULATION_RANGES.items():
            value = getattr(self, name)
            ok = isinstance(value, float | int) and not isinstance(value, bool)
            if not (ok and math.isfinite(value) and low <= value <= high):
                raise SimulationConfigError(
                    name, value, f"is outside [{low:g}, {high:g}]{' ' + unit if unit else ''}"
                )
        # Typed fields, but a config may come from untyped input: check at run time too.
        controller: object = self.controller
        if not isinstance(controller, ControllerKind):
            choices = ", ".join(kind.value for kind in ControllerKind)
            raise SimulationConfigError("controller", controller, f"is not one of {choices}")
        seed: object = self.seed
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise SimulationConfigError("seed", seed, "is not a non-negative integer")

    def to_dict(self) -> dict[str, object]:
        out = dataclasses.asdict(self)
        out["controller"] = self.controller.value
        out["reference_csv"] = None if self.reference_csv is None else str(self.reference_csv)
        file = self.device_params_file
        out["device_params_file"] = None if file is None else str(file)
        return out


@dataclass(frozen=True, slots=True)
class SimulationResult:
    """A run's samples and truth, its metrics and speed, and the designs that ran."""

    config: SimulationConfig
    samples: list[TelemetrySample]
    columns: TelemetryColumns
    truth: TruthColumns
    metrics: StrideMetrics
    wall_time_s: float
    """Of the tick loop alone, without set-up and metrics."""
    realtime_factor: float
    """Simulated duration / wall_time_s."""
    reference_source: str
    designs: dict[str, dict[str, object]]
    """The ankle's and the Bowden cable's controller design, as run."""
    plant_truth: dict[str, dict[str, float]]
    """The simulated plant's true device parameters (`SimulationControls.plant_truth`):
    what the controllers, designed from `device_params`, actually drove."""
    toe_off_phase: float
    """The normative toe-off at the run's gait speed: where the metrics' swing starts, as in
    a report of a recording of the run, which carries it."""
    device_params: DeviceParams = dataclasses.field(default_factory=DeviceParams)
    """What the controllers were designed from besides the nominal parameters."""

    def to_dict(self) -> dict[str, object]:
        """Config, flat metrics and tables, speed and designs; JSON-ready, no NaN."""
        return {
            "config": self.config.to_dict(),
            **self.metrics.to_dict(),
            "realtime_factor": self.realtime_factor,
            "wall_time_s": self.wall_time_s,
            "reference_source": self.reference_source,
            "designs": self.designs,
            "plant_truth": self.plant_truth,
            "device_params": self.device_params.to_dict(),
        }


def load_reference(config: SimulationConfig) -> AnkleReferenceCurves:
    """The run's alpha_H, M_H/m; raises ReferenceCurveError for a bad CSV."""
    if config.reference_csv is not None:
        return load_reference_csv(config.reference_csv)
    return ankle_reference(config.speed_m_s)


@dataclass(frozen=True, slots=True)
class Walk:
    """A rig and the control stack wired to it, started, with what they were built from."""

    backend: RigBackend
    simulation: SimulationControls
    """The backend's simulator: the wearer's truth for the metrics that need it."""
    stack: ControlStack
    device_params: DeviceParams
    """The file the stack's controllers were designed from (none: the nominal ones)."""
    curves: GaitCurves
    reference: AnkleReferenceCurves
    period_s: float


@contextmanager
def simulated_walk(config: SimulationConfig) -> Iterator[Walk]:
    """The one place a config becomes a rig and a stack; the rig commands zero on exit.
    Raises DeviceParamsError for a bad device-parameter file, before the rig is built."""
    reference = load_reference(config)
    device_params = load_device_params(config.device_params_file)
    curves = normative_curves(config.speed_m_s)
    settings = SimSettings(
        seed=config.seed,
        mismatch=config.mismatch,
        user_mass_kg=config.mass_kg,
        gait_speed_m_s=config.speed_m_s,
        loading_factor=config.loading_factor,
    )
    params = ControlParams(
        kappa=config.kappa,
        ankle_stiffness_Nm_per_rad_kg=config.stiffness_Nm_per_rad_kg,
        user_mass_kg=config.mass_kg,
        gait_speed_m_s=config.speed_m_s,
    )
    with open_backend("sim", settings, curves) as backend:
        bring_up(backend)
        simulation = backend.simulation
        if simulation is None:
            raise RuntimeError("the simulated backend offers no SimulationControls")
        ankle, bowden = device_params.apply(backend.ankle, backend.bowden)
        stack = ControlStack(
            backend.devices,
            ankle,
            bowden,
            params,
            ReferenceTable(reference),
            curves.stride_time_s,
            config.controller,
            ControllerOptions.paper() if config.paper_exact else ControllerOptions(),
        )
        stack.start()
        yield Walk(backend, simulation, stack, device_params, curves, reference, settings.period_s)


def run_simulation(
    config: SimulationConfig, progress: Callable[[float], None] | None = None
) -> SimulationResult:
    """Walk for `config.duration_s`; `progress` gets the fraction done each simulated second."""
    report = progress if progress is not None else _no_progress
    samples: list[TelemetrySample] = []
    truth: list[tuple[float, bool, int]] = []
    with simulated_walk(config) as walk:
        clock = SimulatedClock(walk.period_s, config.duration_s)
        keep, note, step = samples.append, truth.append, walk.stack.step
        sync, truth_now = walk.backend.sync, walk.simulation.truth
        ticks_per_report = round(1.0 / walk.period_s)
        next_report = 0
        start_s = time.perf_counter()
        for tick in clock:
            sync(tick.t_s)
            keep(step(tick))
            now = truth_now()
            note((now.gait_phase, now.stance, now.stride_index))
            if tick.seq == next_report:
                report(tick.seq / clock.ticks)
                next_report += ticks_per_report
        wall_time_s = time.perf_counter() - start_s
        plant_truth = walk.simulation.plant_truth()
    report(1.0)
    columns = columns_from_samples(samples)
    truth_columns = _truth_columns(truth)
    toe_off = walk.curves.toe_off_phase
    return SimulationResult(
        config=config,
        samples=samples,
        columns=columns,
        truth=truth_columns,
        metrics=stride_metrics(columns, truth_columns, toe_off_phase=toe_off),
        wall_time_s=wall_time_s,
        realtime_factor=clock.ticks * clock.period_s / wall_time_s,
        reference_source=walk.reference.source,
        designs={
            "ankle": design_dict(walk.stack.ankle_controller),
            "bowden": design_dict(walk.stack.bowden_controller),
        },
        toe_off_phase=toe_off,
        plant_truth=plant_truth,
        device_params=walk.device_params,
    )


def _no_progress(fraction: float) -> None:
    pass


def _truth_columns(rows: list[tuple[float, bool, int]]) -> TruthColumns:
    phase, stance, strides = (np.array(column) for column in zip(*rows, strict=True))
    return TruthColumns(
        phase=phase.astype(np.float64),
        stance=stance.astype(np.bool_),
        heel_strike_ticks=(np.flatnonzero(np.diff(strides) > 0) + 1).astype(np.int64),
    )
