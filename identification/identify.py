"""A whole recording identified: its experiments found, each fitted, the device tables made.

`identify_session` takes a `Session` (from a file, or one recorded live) and the data
sheets (`AnkleProsthesisParams`, `BowdenActuatorParams`: c, q and the lever arms are
taken from them, as in sec. 3 of Zeiss et al. 2020), fits the last run of each
experiment it knows, and `device_tables` turns the fits into the tables of the device
file (identification/device_file.py). A recording with no experiment it knows, an
experiment without its end, or any fit that fails raises IdentificationError.
Dataflow position: the middle of `biartic identify`, between read_session and the outputs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from contract.messages import TelemetrySample
from drivers.params.ankle_prosthesis import AnkleProsthesisParams
from drivers.params.bowden_actuator import BowdenActuatorParams
from identification.device_file import DATA_SHEET, FITTED, Entry, Table
from identification.errors import IdentificationError
from identification.session_cut import (
    ANKLE_STEPS,
    BOWDEN_STEPS,
    CABLE_SPRING,
    EXPERIMENTS,
    Columns,
    ExperimentRun,
    find_experiments,
)
from identification.spring_fit import SpringFit, fit_spring, spring_data
from identification.step_fit import StepFit, fit_steps, step_data
from recordings.session_reader import Session

DETACHED_FORCE_N = 20.0
"""A Bowden step whose mean cable force exceeds this had the cable attached."""
MOTOR_FIELDS = ("motor_inertia_kg_m2", "motor_viscous_Nm_s_per_rad", "motor_coulomb_Nm")
"""The fields of J, d and M_C, in the order of theta."""


@dataclass(frozen=True, slots=True)
class Identification:
    ankle: StepFit | None
    bowden: StepFit | None
    cable: SpringFit | None
    runs: dict[str, ExperimentRun]
    """The run each fit used, by experiment."""
    notes: tuple[str, ...]
    ankle_sheet: AnkleProsthesisParams
    bowden_sheet: BowdenActuatorParams

    @property
    def experiments(self) -> tuple[str, ...]:
        """The experiments fitted, in the order of EXPERIMENTS."""
        return tuple(name for name in EXPERIMENTS if name in self.runs)


def identify_session(
    session: Session,
    ankle: AnkleProsthesisParams | None = None,
    bowden: BowdenActuatorParams | None = None,
) -> Identification:
    """Fit every experiment of the session; the data sheets default to the nominal ones."""
    ankle = AnkleProsthesisParams() if ankle is None else ankle
    bowden = BowdenActuatorParams() if bowden is None else bowden
    if session.rig_type != "bypass":
        raise IdentificationError(
            f"{session.path}: a session of rig type {session.rig_type!r}; these experiments "
            "are the bypass rig's (the test robot's: biartic identify --rig-type testrobot)"
        )
    columns = Columns(session.samples_of(TelemetrySample))
    period_s = columns.period_s()
    found = find_experiments(session.events, period_s)
    if not found:
        raise IdentificationError(f"{session.path}: no experiment in the recording")
    notes: list[str] = []
    runs: dict[str, ExperimentRun] = {}
    for run in found:
        if run.name not in EXPERIMENTS:
            notes.append(f"{run.name}: not an experiment biartic identifies; ignored")
            continue
        if run.name in runs:
            notes.append(f"{run.name}: run again at t {run.begin_t_s:.1f} s; the last run is used")
        runs[run.name] = run
    if not runs:
        raise IdentificationError(
            f"{session.path}: none of {', '.join(EXPERIMENTS)} in the recording"
        )
    for run in runs.values():
        if not run.completed:
            notes.append(
                f"{run.name}: ended '{run.outcome}'; fitted from the {len(run.steps)} steps before"
            )
    ankle_fit = bowden_fit = cable_fit = None
    if ANKLE_STEPS in runs:
        ankle_fit = _ankle_steps(runs[ANKLE_STEPS], columns, period_s, ankle)
    if BOWDEN_STEPS in runs:
        bowden_fit = _bowden_steps(runs[BOWDEN_STEPS], columns, period_s, bowden)
    if CABLE_SPRING in runs:
        cable_fit = fit_spring(
            CABLE_SPRING, spring_data(runs[CABLE_SPRING], columns, bowden), bowden
        )
    return Identification(ankle_fit, bowden_fit, cable_fit, runs, tuple(notes), ankle, bowden)


def _ratios(c: float, params: AnkleProsthesisParams | BowdenActuatorParams) -> tuple[float, ...]:
    return tuple(getattr(params, name) / c for name in MOTOR_FIELDS)


def _ankle_steps(
    run: ExperimentRun, columns: Columns, period_s: float, sheet: AnkleProsthesisParams
) -> StepFit:
    """Eq. (1): the measured spring torque enters as the known load q_P M_P."""
    c = sheet.torque_constant_Nm_per_A
    load_A = sheet.gear_ratio_rad_per_rad * columns.prosthesis_torque_Nm / c
    steps = step_data(
        run, columns, columns.prosthesis_current_A, columns.prosthesis_velocity_rad_s, load_A
    )
    nominal = _ratios(c, sheet)
    return fit_steps(run.name, steps, period_s, c, (nominal[0], nominal[1], nominal[2]))


def _bowden_steps(
    run: ExperimentRun, columns: Columns, period_s: float, sheet: BowdenActuatorParams
) -> StepFit:
    """Eq. (5) with the cable detached: F_B = 0, no load term; the load cell checks it."""
    c = sheet.torque_constant_Nm_per_A
    for window in run.steps:
        span = columns.indices(window, run.name, "step")
        force_N = float(np.mean(np.abs(columns.bowden_force_N[span])))
        if force_N > DETACHED_FORCE_N:
            raise IdentificationError(
                f"{run.name}: the cable pulls in step {window.index} (mean |F_B| "
                f"{force_N:.1f} N): the steps need the cable detached"
            )
    zero = np.zeros(len(columns.seq))
    steps = step_data(run, columns, columns.bowden_current_A, columns.bowden_velocity_rad_s, zero)
    nominal = _ratios(c, sheet)
    return fit_steps(run.name, steps, period_s, c, (nominal[0], nominal[1], nominal[2]))


def _motor_entries(fit: StepFit) -> dict[str, Entry]:
    entries = {}
    for i, name in enumerate(MOTOR_FIELDS):
        value, error = fit.value(i)
        entries[name] = Entry(value, FITTED, error, fit.experiment, fit.nrmse)
    return entries


def device_tables(ident: Identification) -> dict[str, Table]:
    """The [ankle] and [bowden] tables of the experiments fitted."""
    tables: dict[str, Table] = {}
    a, b = ident.ankle_sheet, ident.bowden_sheet
    if ident.ankle is not None:
        entries = _motor_entries(ident.ankle)
        entries["torque_constant_Nm_per_A"] = Entry(a.torque_constant_Nm_per_A, DATA_SHEET)
        entries["gear_ratio_rad_per_rad"] = Entry(a.gear_ratio_rad_per_rad, DATA_SHEET)
        entries["spring_stiffness_Nm_per_rad"] = Entry(a.spring_stiffness_Nm_per_rad, DATA_SHEET)
        tables["ankle"] = Table(entries)
    if ident.bowden is not None or ident.cable is not None:
        entries, comments = {}, []
        if ident.bowden is not None:
            entries = _motor_entries(ident.bowden)
            comments.append(
                "J_B is fitted from the steps too (the paper takes it from the data sheet)"
            )
        entries["torque_constant_Nm_per_A"] = Entry(b.torque_constant_Nm_per_A, DATA_SHEET)
        entries["gear_ratio_m_per_rad"] = Entry(b.gear_ratio_m_per_rad, DATA_SHEET)
        if ident.cable is not None:
            fit = ident.cable
            entries["stiffness_quadratic_N_per_m2"] = Entry(
                fit.a_N_per_m2, FITTED, fit.a_se, CABLE_SPRING, fit.nrmse
            )
            entries["stiffness_linear_N_per_m"] = Entry(
                fit.b_N_per_m, FITTED, fit.b_se, CABLE_SPRING, fit.nrmse
            )
        tables["bowden"] = Table(entries, comments)
    return tables
