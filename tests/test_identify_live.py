"""`biartic identify --experiment all` against a live simulated server, end to end.

The server runs the simulated rig with its plant 20 % off nominal (`[sim] mismatch`);
the command runs the three experiments one after the other through the bus, records
them with its own recorder and fits the recording. What the experiments determine comes
back within the limits of docs/identification.md: J/c and d/c of both actuators within
5 %, M_C/c within 20 %, the cable spring's a and b within 5 %; and the file says which
values were fitted and which were taken from the data sheet.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from drivers.params.ankle_prosthesis import AnkleProsthesisParams
from drivers.params.bowden_actuator import BowdenActuatorParams
from drivers.sim.rig import SimRigConfig, SimulatedRig
from server.normative import normative_curves
from tests.bus_helpers import running_server

SEED = 4
"""A plant whose c_P and k_P are within 2 % of the data sheet: the foot's damping reaches
the ankle's fit through them (docs/identification.md)."""
MISMATCH = 0.2


def _value(table: dict[str, object], name: str) -> float:
    entry = table[name]
    assert isinstance(entry, dict)
    return float(entry["value"])


@pytest.mark.timeout(300)
def test_identify_all_on_a_live_simulated_rig_recovers_the_plant(tmp_path: Path) -> None:
    config = tmp_path / "rig.toml"
    config.write_text(
        f'[rig]\nname = "idlive"\ndrivers = "sim"\n\n[sim]\nseed = {SEED}\nmismatch = {MISMATCH}\n'
    )
    out = tmp_path / "identified.toml"
    with running_server("idlive", "--config", str(config)) as server:
        argv = [str(arg) for arg in server.process.args]  # type: ignore[union-attr]
        listen = argv[argv.index("--listen") + 1]
        command = [
            sys.executable, "-m", "biartic", "identify", "--experiment", "all",
            "--rig", "idlive", "--connect", listen,
            "--record-dir", str(tmp_path / "sessions"), "--out", str(out),
        ]  # fmt: skip
        run = subprocess.run(
            command,
            env=dict(os.environ, OPENBLAS_NUM_THREADS="1"),
            capture_output=True,
            text=True,
            timeout=240,
            check=False,
        )
    assert run.returncode == 0, run.stderr + run.stdout
    assert "end cable-spring: done" in run.stdout
    assert len(list((tmp_path / "sessions").glob("*.mcap"))) == 1
    document = tomllib.loads(out.read_text())
    true = SimulatedRig(SimRigConfig(seed=SEED, mismatch=MISMATCH), normative_curves(1.0))
    ankle, bowden_true = true.true_params.ankle, true.true_params.bowden
    plants: dict[str, AnkleProsthesisParams | BowdenActuatorParams] = {
        "ankle": ankle,
        "bowden": bowden_true,
    }
    for device, plant in plants.items():
        table = document[device]
        c = _value(table, "torque_constant_Nm_per_A")
        assert table["torque_constant_Nm_per_A"]["source"] == "data sheet"
        true_c = plant.torque_constant_Nm_per_A
        for name, tolerance in (
            ("motor_inertia_kg_m2", 0.05),
            ("motor_viscous_Nm_s_per_rad", 0.05),
            ("motor_coulomb_Nm", 0.20),
        ):
            assert table[name]["source"] == "fitted"
            assert _value(table, name) / c == pytest.approx(
                getattr(plant, name) / true_c, rel=tolerance
            ), (device, name)
    bowden = document["bowden"]
    for name in ("stiffness_quadratic_N_per_m2", "stiffness_linear_N_per_m"):
        assert bowden[name]["source"] == "fitted"
        assert _value(bowden, name) == pytest.approx(getattr(bowden_true, name), rel=0.05)
