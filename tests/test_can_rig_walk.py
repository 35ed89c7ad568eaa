"""The server walks the emulated CAN rig as well as `biartic simulate` walks the simulated one.

`biartic emulate` (the simulated world behind the CAN nodes, one period per SYNC) and
`biartic server --config` on it, with `biartic record` beside them: 25 s of walking
(calibrate where the server knows it, start, stop) are recorded, and the tracking
metrics of the recording's walking ticks (`contract.metrics.stride_metrics`, what
`biartic report` computes) are within 1.2x of `biartic simulate --json` on the same
condition: speed, kappa, stiffness, mass, seed and mismatch of the config, 25 s. The CAN
path adds one cycle of command delay (an RPDO acts at the next SYNC), quantises the
commands to per mille of the rated current and the readings to the DBC's resolution.

A walk whose stale node a stall explains, of the emulator (it reports each, as
test_can_rig_faults.py says) or of the server (a gap in its ticks), measured the
machine, as does any stall of 5 ms or more while it walks (the world waits for the
emulator, and the tracking shows it: 2.2x the simulation's in one such walk): it is
void, said so, and walked again, up to three times (skipped, with the
stalls, when all are). The stale limit is 20 ms here (`STALE_AFTER_S`). Any other fault
fails the test.
"""

from __future__ import annotations

import contextlib
import io
import json
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import pytest

from biartic.cli import main
from contract.metrics import columns_from_samples, stride_metrics
from recordings.format import SESSION_METADATA
from recordings.session_reader import read_session
from tests.bus_helpers import Collector
from tests.can_rig_processes import (
    TIMEOUT_S,
    emulator_stalls,
    first_not_void,
    rig_files,
    running_emulator,
    running_rig_server,
    server_stalls,
    start_walking,
)
from tests.process_helpers import stop_process, wait_until

pytestmark = [pytest.mark.timeout(300), pytest.mark.rig_timing]

WALK_S = 25.0
STALE_AFTER_S = 0.020
"""What the walk shows is tracking, not the stale limit (the fault drills' part, at
3 ms): in 25 s on this VM the emulator is often not run for more than the default 5 ms,
and 20 ms rides out most of those stalls."""
CONDITION = {"speed": 1.0, "kappa": 0.3, "stiffness": 4.0, "mass": 85.0, "seed": 1}
HEAD = f"""[params]
kappa = {CONDITION["kappa"]}
gait_speed_m_s = {CONDITION["speed"]}
ankle_stiffness_Nm_per_rad_kg = {CONDITION["stiffness"]}
user_mass_kg = {CONDITION["mass"]}

[sim]
seed = {CONDITION["seed"]}
mismatch = 0.0

[safety]
stale_after_s = {STALE_AFTER_S}
"""
ATTEMPTS = 3
TRACKING_STALL_S = 0.005
"""A stall this long while walking (the default stale limit) voids the walk: the world
waits for the emulator, and the tracking shows the machine."""
STALL_WINDOW_S = 0.050
"""A stale node latched this close to a stall of the emulator or the server is the
stall's."""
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


@dataclass(frozen=True)
class Walk:
    faults: list[dict[str, object]]
    recorder: dict[str, object]
    """The recorder's last status."""
    stop: dict[str, object]
    """The reply to `stop`."""
    stalls: list[tuple[str, float, float]]
    """(whose, monotonic end, length in s) of each stall the emulator reported and
    each gap in the server's ticks."""
    latches_s: list[float]
    """The wake-up of each fault's tick, CLOCK_MONOTONIC."""
    walking_s: tuple[float, float]
    """From just before `start` to just after `stop`, CLOCK_MONOTONIC."""

    def void_because(self) -> str | None:
        """Why this walk measured the machine rather than the rig, if it did: a fault the
        emulator's own stall (a stale node) explains."""
        start_s, stop_s = self.walking_s
        found = [
            f"the {whose} stalled {length_s * 1e3:.1f} ms while it walked, at {at_s:.6f}"
            for whose, at_s, length_s in self.stalls
            if length_s >= TRACKING_STALL_S and start_s <= at_s <= stop_s
        ]
        found += [
            f"the {whose} stalled {length_s * 1e3:.1f} ms, ending at {at_s:.6f}, and the "
            f"server latched {fault['detail']}"
            for fault, latch_s in zip(self.faults, self.latches_s, strict=True)
            for whose, at_s, length_s in self.stalls
            if str(fault["detail"]).startswith("stale_sensor")
            and latch_s - STALL_WINDOW_S <= at_s <= latch_s + STALL_WINDOW_S
        ]
        return "; ".join(found) or None


def _walk(tmp_path: Path) -> Walk:
    tmp_path.mkdir()
    files = rig_files(tmp_path, head=HEAD)
    out = tmp_path / "sessions"
    emulated = running_emulator(files)
    with emulated as emulator, running_rig_server(files, tmp_path / "server.err") as rig:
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
            started_s = time.monotonic()
            start_walking(rig)
            first = len(rig.samples())

            def walked_or_faulted() -> bool:
                walked = len(rig.samples()) - first >= round(WALK_S * 1000)
                return walked or any(e["kind"] == "fault" for e in rig.event_list())

            wait_until(walked_or_faulted, WALK_S + TIMEOUT_S, f"{WALK_S:g} s of walking")
            stop = rig.command("stop")  # refused after a fault, which the test reports
            stopped_s = time.monotonic()
            if stop["ok"]:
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
        faults = [e for e in rig.event_list() if e["kind"] == "fault"]
        samples = rig.samples()
        by_seq = {s["seq"]: s for s in samples}
    latches_s = [
        int(str(by_seq[f["seq"]]["tick_monotonic_ns"])) * 1e-9 if f["seq"] in by_seq else 0.0
        for f in faults
    ]
    stalls = [("emulator", at_s, length_s) for at_s, length_s in emulator_stalls(emulator)]
    stalls += [("server", at_s, length_s) for at_s, length_s in server_stalls(samples)]
    return Walk(faults, status, stop, stalls, latches_s, (started_s, stopped_s))


def test_walking_the_emulated_rig_tracks_within_1_2x_of_the_simulation(tmp_path: Path) -> None:
    walk = first_not_void(
        lambda n: _walk(tmp_path / f"attempt-{n}"), Walk.void_because, ATTEMPTS, ""
    )
    assert not walk.faults, [f["detail"] for f in walk.faults]
    status, stop = walk.recorder, walk.stop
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
