"""Each `biartic emulate --fault` kind against the server, mid-walk, across processes.

`biartic emulate --fault NODE:KIND@SECONDS` strikes while the server walks the emulated
rig; its effect time on CLOCK_MONOTONIC is in the emulator's sidecar (`run.faults.json`).
The server latches the fault that node shows, and the tick that latched it (its fault
event's `seq`, whose telemetry sample carries the tick's `tick_monotonic_ns` on the
same clock) woke in time after the effect (below); the candump log shows no RPDO1 of
either drive with a non-zero target torque later than that after it.

    load_cell:silent      no LoadCell frame, the reading ages   stale_sensor: bowden_force_sensor
    ankle_drive:emcy      an EMCY (then its statusword, fault)  drive_fault: ankle_drive: EMCY
    imu:stuck             its last frame again: no new sample   stale_sensor: shank_imu
                          (drivers/can/devices.py)
    ankle_encoder:nan     a value outside the DBC's [min|max]   non_finite_sensor: ankle_angle_rad
                          (drivers/can/sensor_codecs.py: NaN)
    bowden_drive:bus-off  a bus-error frame, then silence       bus_error: drives: error frame

Each is latched within 5 ms of its effect, with `[safety] stale_after_s` at 3 ms: a node
gone silent or stuck is stale once its newest sample is older than that and it answered
none of the three SYNCs since (server/safety.py), which the server finds at the third.

The emulator is a Python process standing in for hardware, and on a shared VM it is now
and then not scheduled for milliseconds; it reports each such stall (`stalled 4.9 ms at
monotonic ...`, drivers/can/emulator/runner.py), and the server's ticks show its own.
A drill whose window (from 50 ms before the effect to 5 ms after the latch, or before
the first fault when that is another) holds a stall of either measures the machine, not
the rig: it is void, said so in the output, and run again, up to `ATTEMPTS` times; when
every attempt is void the test is skipped with the stalls it measured (the machine could
not run it). A fault that no stall explains fails the test.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import pytest

from tests.can_rig_processes import (
    RPDO1,
    TIMEOUT_S,
    RigFiles,
    emulator_stalls,
    first_not_void,
    read_log,
    rig_files,
    running_emulator,
    running_rig_server,
    server_stalls,
    start_walking,
)
from tests.process_helpers import wait_until

pytestmark = [pytest.mark.timeout(120), pytest.mark.rig_timing]

FAULT_AT_S = 4.0
"""After the first SYNC (the server's bring-up): its start-up, calibrate, start and the
0.5 s start ramp come before it on a warm design cache (the fixture below)."""
LATCH_WITHIN_S = 0.005
STALE_AFTER_S = 0.003
HEAD = f"[safety]\nstale_after_s = {STALE_AFTER_S}\n"
ATTEMPTS = 3
BEFORE_EFFECT_S = 0.050
"""How far before the effect a stall voids a drill: the node's last frames and the
server's view of them come before the effect."""


@pytest.fixture(scope="module", autouse=True)
def warm_design_cache(tmp_path_factory: pytest.TempPathFactory) -> None:
    """One server up and down first, so the faulted ones start within a second (their
    designs from the run's cache) and walk before the fault strikes."""
    files = rig_files(tmp_path_factory.mktemp("warm"))
    with running_emulator(files), running_rig_server(files, files.log.with_name("server.err")):
        pass


@dataclass(frozen=True)
class Drill:
    """One walk with the fault, as the server, the emulator and its log saw it."""

    files: RigFiles
    faults: list[dict[str, object]]
    latch_s: float
    """The wake-up of the tick that latched the first fault, CLOCK_MONOTONIC."""
    effect_s: float
    ticks: list[dict[str, object]]
    """Every telemetry sample, by seq."""
    stalls: list[tuple[float, float]]
    """(monotonic end, length in s) of each stall the emulator reported."""
    drivers: dict[str, str]
    """The `drivers` of the first status published after the fault."""

    def void_because(self, latched: str) -> str | None:
        """Why this drill measures the machine rather than the rig, if it does."""
        first_is_drill = str(self.faults[0]["detail"]).startswith(latched)
        end_s = self.latch_s + LATCH_WITHIN_S
        start_s = self.effect_s - BEFORE_EFFECT_S
        if not first_is_drill:
            start_s, end_s = self.latch_s - BEFORE_EFFECT_S, self.latch_s + LATCH_WITHIN_S
        found = [
            f"the emulator stalled {length_s * 1e3:.1f} ms, ending at {at_s:.6f}"
            for at_s, length_s in self.stalls
            if at_s >= start_s and at_s - length_s <= end_s
        ]
        found += [
            f"the server's ticks were {length_s * 1e3:.1f} ms apart, ending at {at_s:.6f}"
            for at_s, length_s in server_stalls(self.ticks)
            if at_s >= start_s and at_s - length_s <= end_s
        ]
        if not found:
            return None
        return f"{'; '.join(found)} (first fault: {self.faults[0]['detail']})"


def _drill(fault: str, tmp_path: Path) -> Drill:
    tmp_path.mkdir()
    files = rig_files(tmp_path, head=HEAD)
    emulated = running_emulator(files, f"{fault}@{FAULT_AT_S}")
    with emulated as emulator, running_rig_server(files, tmp_path / "server.err") as rig:
        start_walking(rig)
        emulator.wait_line(f"fault {fault} at", FAULT_AT_S + TIMEOUT_S)
        wait_until(
            lambda: any(e["kind"] == "fault" for e in rig.event_list()), TIMEOUT_S, "a fault"
        )
        faults = [e for e in rig.event_list() if e["kind"] == "fault"]
        assert rig.state() == "fault"
        # the tick that latched it, on CLOCK_MONOTONIC
        seq = int(str(faults[0]["seq"]))
        wait_until(lambda: any(s["seq"] == seq for s in rig.samples()), TIMEOUT_S, "its tick")
        ticks = sorted(rig.samples(), key=lambda s: int(str(s["seq"])))
        wait_until(
            lambda: any(int(str(s["seq"])) > seq for s in rig.status.snapshot()),
            TIMEOUT_S,
            "a status after the fault",
        )
        drivers = rig.status.snapshot()[-1]["drivers"]
        assert isinstance(drivers, dict)
    by_seq = {s["seq"]: s for s in ticks}
    (record,) = json.loads(files.sidecar.read_text(encoding="utf-8"))["faults"]
    stalls = emulator_stalls(emulator)
    return Drill(
        files,
        faults,
        int(str(by_seq[seq]["tick_monotonic_ns"])) * 1e-9,
        float(record["effect_monotonic_s"]),
        ticks,
        stalls,
        drivers,
    )


@pytest.mark.parametrize(
    ("fault", "latched"),
    [
        ("load_cell:silent", "stale_sensor: bowden_force_sensor: newest sample is"),
        ("ankle_drive:emcy", "drive_fault: ankle_drive: EMCY 0x2310"),
        ("imu:stuck", "stale_sensor: shank_imu: newest sample is"),
        ("ankle_encoder:nan", "non_finite_sensor: ankle_angle_rad is nan"),
        ("bowden_drive:bus-off", "bus_error: drives: error frame"),
    ],
)
def test_a_fault_mid_walk_latches_in_time_and_zeroes_the_torque(
    fault: str, latched: str, tmp_path: Path
) -> None:
    drill = first_not_void(
        lambda n: _drill(fault, tmp_path / f"attempt-{n}"),
        lambda d: d.void_because(latched),
        ATTEMPTS,
        f"{fault}: ",
    )
    faults, effect_s, latch_s = drill.faults, drill.effect_s, drill.latch_s
    assert str(faults[0]["detail"]).startswith(latched), faults
    assert len(faults) == 1 or fault.endswith(("emcy", "bus-off")), faults  # one fault only
    before = [s for s in drill.ticks if int(str(s["tick_monotonic_ns"])) * 1e-9 < effect_s]
    assert abs(float(str(before[-1]["prosthesis_current_A"]))) > 0.0, "not walking at the fault"
    print(f"{fault}: latched {(latch_s - effect_s) * 1e3:.2f} ms after its effect")
    # the tick that found it may have woken just before the effect (its SYNC's answers
    # came after), never a whole cycle before
    assert -0.001 < latch_s - effect_s <= LATCH_WITHIN_S
    if fault.endswith(":silent"):  # the status counts each cycle that lacked its frame
        assert int(drill.drivers["late_frames"]) >= 3, drill.drivers
        assert int(drill.drivers["short_cycles"]) >= 3, drill.drivers

    frames = read_log(drill.files)
    torques = [
        (m.timestamp, int.from_bytes(m.data[2:4], "little", signed=True))
        for m in frames
        if m.arbitration_id in RPDO1.values() and m.is_rx
    ]
    assert any(t != 0 for when, t in torques if when < effect_s), "no torque before the fault"
    late = [(when - effect_s, t) for when, t in torques if when > effect_s + LATCH_WITHIN_S]
    assert late, "no RPDO1 after the fault: the log ends too early to tell"
    assert all(t == 0 for _, t in late), late[:5]
