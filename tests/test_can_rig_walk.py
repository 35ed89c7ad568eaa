"""The server walks the emulated CAN rig as well as `biartic simulate` walks the simulated one.

`biartic emulate` (the simulated world behind the CAN nodes, one period per SYNC) and
`biartic server --config` on it, with `biartic record` beside them: 25 s of walking
(calibrate where the server knows it, start, stop) are recorded, and the tracking
metrics of the recording's walking ticks (`contract.metrics.stride_metrics`, what
`biartic report` computes) are within 1.2x of `biartic simulate --json` on the same
condition: speed, kappa, stiffness, mass, seed and mismatch of the config, 25 s. The CAN
path adds one cycle of command delay (an RPDO acts at the next SYNC), quantises the
commands to per mille of the rated current and the readings to the DBC's resolution.
"""

from __future__ import annotations

import contextlib
import io
import json
import subprocess
import sys
from pathlib import Path

import pytest

from biartic.cli import main
from contract.metrics import columns_from_samples, stride_metrics
from recordings.format import SESSION_METADATA
from recordings.session_reader import read_session
from tests.bus_helpers import Collector
from tests.can_rig_processes import (
    TIMEOUT_S,
    rig_files,
    running_emulator,
    running_rig_server,
    start_walking,
)
from tests.process_helpers import stop_process, wait_until

pytestmark = [pytest.mark.timeout(300), pytest.mark.rig_timing]

WALK_S = 25.0
CONDITION = {"speed": 1.0, "kappa": 0.3, "stiffness": 4.0, "mass": 85.0, "seed": 1}
HEAD = f"""[params]
kappa = {CONDITION["kappa"]}
gait_speed_m_s = {CONDITION["speed"]}
ankle_stiffness_Nm_per_rad_kg = {CONDITION["stiffness"]}
user_mass_kg = {CONDITION["mass"]}

[sim]
seed = {CONDITION["seed"]}
mismatch = 0.0
"""
TRACKING = ("prosthesis_torque_rmse_Nm", "bowden_force_rmse_N", "ankle_torque_rmse_Nm")
"""The tracking errors of the summary: each emulated one at most 1.2 x the simulated."""
FACTOR = 1.2


def _simulated() -> dict[str, object]:
    out = io.StringIO()
    args = [f"--{name}={value:g}" for name, value in CONDITION.items()]
    with contextlib.redirect_stdout(out):
        code = main(["simulate", *args, "--mismatch=0", f"--duration={WALK_S:g}", "--json"])
    assert code == 0
    printed = json.loads(out.getvalue())
    assert isinstance(printed, dict)
    return printed


def test_walking_the_emulated_rig_tracks_within_1_2x_of_the_simulation(tmp_path: Path) -> None:
    files = rig_files(tmp_path, head=HEAD)
    out = tmp_path / "sessions"
    with running_emulator(files), running_rig_server(files, tmp_path / "server.err") as rig:
        recorder_status = Collector()
        subscriber = rig.client.session.declare_subscriber(
            rig.client.keys.recorder_status, recorder_status.add_json
        )
        recorder = subprocess.Popen(
            [sys.executable, "-m", "biartic", "record", "--rig", files.rig, "--out", str(out),
             "--connect", f"tcp/127.0.0.1:{rig.port}"]
        )  # fmt: skip
        try:
            wait_until(recorder_status.snapshot, TIMEOUT_S, "the recorder")
            start_walking(rig)
            rig.wait_samples(round(WALK_S * 1000), WALK_S + TIMEOUT_S)
            stop = rig.command("stop")
            assert stop["ok"], stop
            wait_until(lambda: rig.state() == "idle", TIMEOUT_S, "idle after the stop ramp")
            wait_until(
                lambda: recorder_status.snapshot()[-1].get("state") == "waiting",
                TIMEOUT_S,
                "the recorder's file closed",
            )
            status = recorder_status.snapshot()[-1]
        finally:
            subscriber.undeclare()  # type: ignore[no-untyped-call]
            stop_process(recorder)
        faults = [e["detail"] for e in rig.event_list() if e["kind"] == "fault"]
    assert not faults, faults
    assert status["dropped"] == 0

    session = read_session(Path(str(status["file"])))
    stop_seq = int(str(stop["seq"]))
    walking = [s for s in session.samples if s.seq <= stop_seq]
    assert len(walking) >= WALK_S * 1000
    toe_off = float(session.metadata[SESSION_METADATA]["toe_off_phase"])
    emulated = stride_metrics(columns_from_samples(walking), None, toe_off_phase=toe_off).summary
    simulated = _simulated()
    assert emulated.strides >= 15
    for key in TRACKING:
        mine, theirs = getattr(emulated, key), simulated[key]
        assert isinstance(theirs, float)
        print(f"{key}: emulated {mine:.3f}, simulated {theirs:.3f}, ratio {mine / theirs:.3f}")
        assert mine <= FACTOR * theirs, key
