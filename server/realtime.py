"""Real-time set-up of the loop process, and a clock of absolute deadlines.

`configure_realtime` asks for SCHED_FIFO, a pinned CPU, locked memory and idle CPUs that
poll instead of halting; each that the OS refuses is reported, and the loop runs on at
normal priority (with the report in the status and a warning on stderr).

A halted CPU is slow to wake: a deep C-state takes tens of microseconds, and a virtual
machine's halted vCPU waits for its host's scheduler, often milliseconds (BENCHMARKS.md
measures both ways). So, as cyclictest does, the loop process holds a PM QoS request of
0 us on /dev/cpu_dma_latency for its lifetime: idle CPUs poll, and the kernel drops the
request when the process exits.

`DeadlineClock.wait` sleeps until shortly before the next deadline, then busy-waits the
rest: sleeping alone wakes 50-100 us late, and under load milliseconds late. Deadlines
are absolute (start + seq * period), so lateness never accumulates; a tick that wakes
after the following deadline skips the missed ones.
Dataflow position: the top of every tick of the real-time server.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import gc
import os
import struct
import time
from dataclasses import dataclass, field

_MCL_CURRENT = 1
_MCL_FUTURE = 2


@dataclass(slots=True)
class RealtimeSetup:
    scheduler: str = "normal"
    cpu: str = "any"
    memory_lock: str = "no"
    cpu_idle: str = "as configured"
    """"polling" while the PM QoS request holds the CPUs out of their halt states."""
    warnings: list[str] = field(default_factory=list)

    def as_dict(self) -> dict[str, str]:
        out = {
            "scheduler": self.scheduler,
            "cpu": self.cpu,
            "memory_lock": self.memory_lock,
            "cpu_idle": self.cpu_idle,
        }
        if self.warnings:
            out["warning"] = "; ".join(self.warnings)
        return out


def configure_realtime(
    priority: int = 80, cpu: int | None = None, idle_poll: bool = True
) -> RealtimeSetup:
    """Best effort: SCHED_FIFO at `priority`, pinned to `cpu` (default: the last one),
    all memory locked, idle CPUs polling (unless not `idle_poll`), the garbage collector
    frozen. Never raises for a refusal."""
    setup = RealtimeSetup()
    cpus = sorted(os.sched_getaffinity(0))
    chosen = cpus[-1] if cpu is None else cpu
    try:
        os.sched_setaffinity(0, {chosen})
        setup.cpu = str(chosen)
    except OSError as error:
        setup.warnings.append(f"cpu {chosen} not pinned ({error.strerror})")
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
        setup.scheduler = f"SCHED_FIFO {priority}"
    except OSError as error:
        setup.warnings.append(f"SCHED_FIFO refused ({error.strerror}); normal priority")
    libc_name = ctypes.util.find_library("c")
    if libc_name:
        libc = ctypes.CDLL(libc_name, use_errno=True)
        if libc.mlockall(_MCL_CURRENT | _MCL_FUTURE) == 0:
            setup.memory_lock = "yes"
        else:
            setup.warnings.append(f"mlockall refused ({os.strerror(ctypes.get_errno())})")
    if idle_poll:
        try:
            hold_cpu_latency_zero()
            setup.cpu_idle = "polling"
        except OSError as error:
            setup.warnings.append(f"{CPU_LATENCY_DEVICE} refused ({error.strerror}); CPUs halt")
    gc.collect()
    gc.freeze()  # what exists now is never scanned again; per-tick garbage is freed by refcount
    return setup


CPU_LATENCY_DEVICE = "/dev/cpu_dma_latency"
_held_latency_fd: list[int] = []
"""The open PM QoS request; the kernel keeps it while the descriptor is open."""


def hold_cpu_latency_zero() -> None:
    """Ask the kernel for 0 us wake-up latency from idle until this process exits."""
    if _held_latency_fd:
        return
    fd = os.open(CPU_LATENCY_DEVICE, os.O_WRONLY | os.O_CLOEXEC)
    try:
        os.write(fd, struct.pack("=i", 0))
    except OSError:
        os.close(fd)
        raise
    _held_latency_fd.append(fd)


class DeadlineClock:
    """wait() returns at each absolute deadline; lateness in ns.

    After a wake-up later than the following deadline, the deadlines missed are skipped,
    not served late: `deadline_index` then names the newest deadline passed, so the
    tick's time `deadline_index * period` is the wall clock's, and the lateness that
    `wait` returns is from the deadline the loop was waiting for."""

    __slots__ = ("_busy_ns", "_next_ns", "_period_ns", "deadline_index", "skipped", "start_ns")

    def __init__(self, period_s: float, busy_wait_s: float = 200e-6) -> None:
        self._period_ns = round(period_s * 1e9)
        self._busy_ns = round(busy_wait_s * 1e9)
        self.start_ns = time.monotonic_ns()
        self._next_ns = self.start_ns
        self.skipped = 0
        self.deadline_index = -1
        """The deadline the last wake-up serves, counted from 0 at `start_ns`."""

    def wait(self) -> int:
        """Sleep, then spin, until the next deadline; returns how late this wake-up is."""
        deadline = self._next_ns
        remaining = deadline - time.monotonic_ns() - self._busy_ns
        if remaining > 0:
            time.sleep(remaining * 1e-9)
        now = time.monotonic_ns()
        while now < deadline:
            now = time.monotonic_ns()
        period = self._period_ns
        next_deadline = deadline + period
        missed = 0
        if now >= next_deadline:  # woke after the following deadline: skip what was missed
            missed = (now - deadline) // period
            self.skipped += missed
            next_deadline = deadline + (missed + 1) * period
        self.deadline_index += 1 + missed
        self._next_ns = next_deadline
        return now - deadline
