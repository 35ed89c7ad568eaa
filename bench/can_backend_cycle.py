"""The CAN backend's whole cycle at 1 kHz against `biartic emulate` in another process.

What the loop process does per tick on the CAN rig, without the control stack: the
backend (drivers/can/backend.py) brought up as the loop brings it up (open, configure,
calibrate, enable), then per 1 ms deadline of the loop's own `DeadlineClock`
`backend.sync(t_s)` (SYNC on both channels, the master's heartbeat when due, the drain
of this cycle's frames with `recv(0)` for up to `drain_budget_us`), one `read()` of each
of the six devices and one `command_current(0.0)` of each drive (RPDO1 on the wire).
Timed with `time.perf_counter_ns` (wall) and `time.thread_time_ns` (this thread's CPU),
so the drain's wait for the emulator's answers is told from the backend's own work.
This process runs at normal priority on any CPU; the emulator and its hubs are the
processes `biartic emulate` starts. Dataflow position: `backend.sync`, `read sensors`,
`write commands` of a tick, on the emulated rig.
"""

from __future__ import annotations

import gc
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from bench.background import Background, BackgroundWatch
from bench.emulated_rig import EmulatedRig
from bench.stats import Percentiles
from drivers.can.backend import CanBackend
from server.realtime import DeadlineClock

PERIOD_S = 0.001
CYCLES = 20_000
QUICK_CYCLES = 3_000
WARMUP = 1_000


@dataclass(frozen=True, slots=True)
class BackendCycleResult:
    cycles: int
    whole: Percentiles
    """`sync` + six reads + two `command_current`, wall time."""
    whole_cpu: Percentiles
    """The same, this thread's CPU time."""
    sync: Percentiles
    """`backend.sync(t_s)` alone: SYNC, heartbeat, drain."""
    sync_complete: Percentiles | None
    """The same over the cycles whose every expected frame was in (None: no such cycle)."""
    reads_writes: Percentiles
    """Six reads and two `command_current` after it."""
    lateness: Percentiles
    """Of this process's wake-ups against the 1 ms deadlines."""
    drain_budget_us: int
    incomplete_cycles: int
    """Cycles whose drain ended with frames of the cycle still missing."""
    missing_frames: int
    """Expected frames that had not arrived by the end of their cycle's drain."""
    expected_per_cycle: int
    fault: str | None
    """What the backend latched during the run (`check()`), if anything."""
    emulator_summary: str
    background: Background
    bring_up_s: float


def _run(backend: CanBackend, cycles: int) -> tuple[NDArray[np.int64], ...]:
    devices = backend.devices
    reads = (
        devices.ankle_drive.read,
        devices.bowden_drive.read,
        devices.ankle_encoder.read,
        devices.knee_encoder.read,
        devices.bowden_force_sensor.read,
        devices.shank_imu.read,
    )
    ankle, bowden = devices.ankle_drive.command_current, devices.bowden_drive.command_current
    cycle = backend.cycle
    total = WARMUP + cycles
    sync_ns = np.zeros(total, dtype=np.int64)
    rest_ns = np.zeros(total, dtype=np.int64)
    cpu_ns = np.zeros(total, dtype=np.int64)
    late_ns = np.zeros(total, dtype=np.int64)
    missing = np.zeros(total, dtype=np.int64)
    wall, cpu = time.perf_counter_ns, time.thread_time_ns
    clock = DeadlineClock(PERIOD_S)
    for k in range(total):
        late_ns[k] = clock.wait()
        t_s = clock.deadline_index * PERIOD_S
        c0 = cpu()
        t0 = wall()
        backend.sync(t_s)
        t1 = wall()
        for read in reads:
            read()
        ankle(0.0)
        bowden(0.0)
        t2 = wall()
        cpu_ns[k] = cpu() - c0
        sync_ns[k] = t1 - t0
        rest_ns[k] = t2 - t1
        missing[k] = cycle.missing
    return tuple(a[WARMUP:] for a in (sync_ns, rest_ns, cpu_ns, late_ns, missing))


def measure(quick: bool = False, say: Callable[[str], None] = print) -> BackendCycleResult:
    cycles = QUICK_CYCLES if quick else CYCLES
    say(f"CAN backend cycle against biartic emulate, {cycles} cycles at 1 kHz")
    with (
        tempfile.TemporaryDirectory(prefix="bench-can-cycle-") as tmp,
        BackgroundWatch() as watch,
    ):
        rig = EmulatedRig(Path(tmp), "cycle")
        with rig:
            backend = CanBackend(rig.config)
            started_s = time.perf_counter()
            backend.open()
            try:
                backend.configure()
                backend.calibrate()
                backend.enable()
                bring_up_s = time.perf_counter() - started_s
                gc.disable()
                try:
                    sync_ns, rest_ns, cpu_ns, late_ns, missing = _run(backend, cycles)
                finally:
                    gc.enable()
                fault = backend.check()
                expected = len(backend.cycle.slot_names)
            finally:
                backend.close()
    assert watch.result is not None
    complete = sync_ns[missing == 0]
    return BackendCycleResult(
        cycles=cycles,
        whole=Percentiles.of_ns((sync_ns + rest_ns).tolist()),
        whole_cpu=Percentiles.of_ns(cpu_ns.tolist()),
        sync=Percentiles.of_ns(sync_ns.tolist()),
        sync_complete=Percentiles.of_ns(complete.tolist()) if complete.size else None,
        reads_writes=Percentiles.of_ns(rest_ns.tolist()),
        lateness=Percentiles.of_ns(late_ns.tolist()),
        drain_budget_us=rig.config.master.drain_budget_us,
        incomplete_cycles=int(np.count_nonzero(missing)),
        missing_frames=int(missing.sum()),
        expected_per_cycle=expected,
        fault=None if fault is None else f"{fault.code}: {fault.detail}",
        emulator_summary=rig.summary,
        background=watch.result,
        bring_up_s=bring_up_s,
    )
