"""The payoff of identifying the rig: controllers designed from what was measured.

On the simulated rig with its plant 20 % off nominal (`mismatch = 0.2`, the simulator's
default seed), the three experiments run through the server's loop, are fitted as
`biartic identify` fits them, and the controllers are designed three ways: from the
nominal parameters (the defaults), from the identified ones, and from the plant's truth.
Each walks the same simulated wearer for a minute. Designed from the identified
parameters, the controllers track the ankle torque (M_ankle against M_ref, the paper's
measure) and the prosthesis torque at least as well as from the defaults, and within
10 % of the truth's. docs/control.md has the numbers.
"""

from __future__ import annotations

from datetime import UTC, datetime
from pathlib import Path

import pytest

from contract.experiments import ExperimentName
from contract.messages import Event, TelemetrySample
from contract.metrics import TrackingSummary
from contract.states import RigState
from identification.device_file import DATA_SHEET, Entry, Table, write_device_file
from identification.identify import device_tables, identify_session
from recordings.session_reader import Session
from server.clock import Tick
from server.rig_loop import RigLoop
from server.rig_spec import RigSpec
from server.simulate import SimulationConfig, run_simulation

MISMATCH = 0.2
SEED = 1
WALK_S = 60.0
TRUTH_FIELDS = {
    "ankle": (
        "motor_inertia_kg_m2", "motor_viscous_Nm_s_per_rad", "motor_coulomb_Nm",
        "torque_constant_Nm_per_A", "gear_ratio_rad_per_rad", "spring_stiffness_Nm_per_rad",
    ),
    "bowden": (
        "motor_inertia_kg_m2", "motor_viscous_Nm_s_per_rad", "motor_coulomb_Nm",
        "torque_constant_Nm_per_A", "gear_ratio_m_per_rad", "stiffness_quadratic_N_per_m2",
        "stiffness_linear_N_per_m",
    ),
}  # fmt: skip
"""What a device file may set and the truth differs in (the limits are the drives')."""


def _identify(directory: Path) -> tuple[Path, Path]:
    """Run every experiment on the simulated rig, fit them; (identified, truth) files."""
    events: list[Event] = []
    samples: list[TelemetrySample] = []
    loop = RigLoop(RigSpec(realtime=False, mismatch=MISMATCH, seed=SEED), events.append)
    seq = 0
    try:
        for name in (None, *ExperimentName):
            if name is not None:
                assert loop.experiment(name, None, "test").ok
            while True:
                samples.append(loop.tick(Tick(seq, seq * 0.001), 0.0))
                seq += 1
                if loop.state is not RigState.EXPERIMENT and (name is not None or seq > 100):
                    break
        simulation = loop.backend.simulation
        assert simulation is not None
        truth = simulation.plant_truth()
    finally:
        loop.close()
    assert not loop.faults
    identified = identify_session(Session(path=Path("payoff"), samples=samples, events=events))
    now = datetime.now(UTC)
    names = identified.experiments
    fitted = write_device_file(
        directory / "identified.toml", Path("payoff"), now, names, device_tables(identified)
    )
    tables = {
        device: Table({name: Entry(truth[device][name], DATA_SHEET) for name in fields})
        for device, fields in TRUTH_FIELDS.items()
    }
    return fitted, write_device_file(directory / "truth.toml", Path("truth"), now, names, tables)


def _walk(device_params: Path | None) -> TrackingSummary:
    config = SimulationConfig(
        mismatch=MISMATCH, seed=SEED, duration_s=WALK_S, device_params_file=device_params
    )
    return run_simulation(config).metrics.summary


@pytest.mark.timeout(900)
def test_controllers_designed_from_identified_parameters_track_as_well_as_the_truths(
    tmp_path: Path,
) -> None:
    identified_file, truth_file = _identify(tmp_path)
    defaults, identified, truth = _walk(None), _walk(identified_file), _walk(truth_file)
    for field in ("ankle_torque_rmse_Nm", "prosthesis_torque_rmse_Nm"):
        got = getattr(identified, field)
        assert got <= getattr(defaults, field), (field, defaults, identified)
        assert got <= 1.10 * getattr(truth, field), (field, truth, identified)
