"""`biartic identify` on the emulated CAN rig, across processes, as a lab would dry-run it.

`biartic emulate --follow-poses` stands for the hardware and the person in it: its
wearer takes the pose each part of an experiment asks of the operator. The server runs
the CAN rig (hardware to it: it waits for the operator's confirm), and `biartic identify
--experiment ankle-steps` confirms each pose from its stdin, records the run and fits
it. The plant is 20 % off nominal; the fit recovers J/c and d/c within 5 % and M_C/c
within 20 %. Marked rig_timing: a machine stall of the emulator longer than the stale
limit ends the experiment with a fault, so it runs in `make test-rig`.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from drivers.sim.rig import SimRigConfig, SimulatedRig
from server.normative import normative_curves
from tests.bus_helpers import free_port
from tests.can_rig_processes import rig_files, running_emulator, running_rig_server

pytestmark = [pytest.mark.slow, pytest.mark.rig_timing, pytest.mark.timeout(300)]

SEED, MISMATCH = 4, 0.2
SIM = f"[sim]\nseed = {SEED}\nmismatch = {MISMATCH}\n\n[rig]\n"
SAFETY = "[safety]\nstale_after_s = 0.020\n"
"""What this shows is the experiment on the bus, not the stale limit (the fault drills'
part): 20 ms rides out the emulator's shorter stalls."""


def test_identify_ankle_steps_on_the_emulated_can_rig(tmp_path: Path) -> None:
    files = rig_files(tmp_path, head=SAFETY, emulator_edits={"[rig]\n": SIM})
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    out = tmp_path / "identified.toml"
    follow = ("--follow-poses", "--connect", endpoint)
    command = [
        sys.executable, "-m", "biartic", "identify", "--experiment", "ankle-steps",
        "--rig", files.rig, "--connect", endpoint,
        "--record-dir", str(tmp_path / "sessions"), "--out", str(out),
    ]  # fmt: skip
    with (
        running_emulator(files, extra=follow) as emulator,
        running_rig_server(files, tmp_path / "server.err", port) as rig,
    ):
        run = subprocess.run(
            command,
            input="\n" * 4,
            env=dict(os.environ, OPENBLAS_NUM_THREADS="1"),
            capture_output=True,
            text=True,
            timeout=240,
            check=False,
        )
        faults = [e["detail"] for e in rig.event_list() if e["kind"] == "fault"]
    assert run.returncode == 0, (run.stdout, run.stderr, faults)
    assert "confirm when ready" in run.stdout  # the server waited for the operator
    assert any("takes the pose foot-unloaded" in line for line in emulator.seen)
    ankle = tomllib.loads(out.read_text())["ankle"]
    plant = SimulatedRig(
        SimRigConfig(seed=SEED, mismatch=MISMATCH), normative_curves(1.0)
    ).true_params.ankle
    c, true_c = ankle["torque_constant_Nm_per_A"]["value"], plant.torque_constant_Nm_per_A
    for name, tolerance in (
        ("motor_inertia_kg_m2", 0.05),
        ("motor_viscous_Nm_s_per_rad", 0.05),
        ("motor_coulomb_Nm", 0.20),
    ):
        fitted = ankle[name]["value"] / c
        assert fitted == pytest.approx(getattr(plant, name) / true_c, rel=tolerance), name
