"""What else the machine did during a real-time run, since two CPUs are easily shared.

Read around each run of bench/realtime_loops.py:

- other CPU time: the machine's user and system time (/proc/stat) minus this process's
  and its waited-for descendants' (getrusage), so the server, its loop process and the
  SDK's script are ours and anything else (another session's tests) is not;
- steal: CPU time the hypervisor gave to someone else (0 on bare metal); a stolen vCPU
  delays a wake-up whatever its scheduling class;
- user processes outside this tree that run SCHED_FIFO or SCHED_RR, looked for every
  5 s by a thread: a second real-time loop pinned to the same CPU competes with the one
  measured. One look reads /proc/<pid>/stat of every process, about 2 ms with the GIL
  held, so it may delay a couple of the subscriber's samples in 5000.
"""

from __future__ import annotations

import os
import resource
import threading
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType

_PROC = Path("/proc")
_KTHREADD_PID = 2
_REALTIME_POLICIES = (os.SCHED_FIFO, os.SCHED_RR)
SCAN_PERIOD_S = 5.0


@dataclass(frozen=True, slots=True)
class Background:
    other_cpu_s: float | None
    """CPU time of everything outside this process tree; None without /proc/stat."""
    steal_s: float | None
    realtime_others: tuple[str, ...]
    """`name (pid)` of other real-time user processes seen during the run."""


@dataclass(frozen=True, slots=True)
class _Reading:
    busy_s: float | None
    steal_s: float | None
    ours_s: float
    realtime_others: frozenset[str]


def _proc_stat_s() -> tuple[float | None, float | None]:
    """(user + nice + system, steal) of all CPUs, from the first line of /proc/stat."""
    try:
        fields = (_PROC / "stat").read_text(encoding="utf-8").splitlines()[0].split()
        ticks = os.sysconf("SC_CLK_TCK")
        busy = sum(int(fields[i]) for i in (1, 2, 3)) / ticks
        steal = int(fields[8]) / ticks if len(fields) > 8 else None
    except (OSError, ValueError, IndexError):
        return None, None
    return busy, steal


def _ours_s() -> float:
    own = resource.getrusage(resource.RUSAGE_SELF)
    children = resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime


def _processes() -> dict[int, tuple[str, int, int]]:
    """pid: (name, ppid, policy) of every process that could be read."""
    found = {}
    for entry in _PROC.iterdir():
        if not entry.name.isdigit():
            continue
        try:
            text = (entry / "stat").read_text(encoding="utf-8", errors="replace")
        except OSError:
            continue  # ended meanwhile
        name, _, rest = text.partition(" (")[2].rpartition(")")
        fields = rest.split()  # fields[0] is the state, field 3 of proc(5)
        try:
            found[int(entry.name)] = (name, int(fields[1]), int(fields[38]))
        except (ValueError, IndexError):
            continue
    return found


def _realtime_others() -> frozenset[str]:
    processes = _processes()
    me = os.getpid()

    def outside(pid: int) -> bool:
        seen = set()
        while pid > 1 and pid not in seen:
            if pid == me:
                return False
            seen.add(pid)
            pid = processes[pid][1] if pid in processes else 0
        return True

    return frozenset(
        f"{name} ({pid})"
        for pid, (name, ppid, policy) in processes.items()
        # kthreadd and its kernel threads (migration, watchdog) are real-time everywhere
        if policy in _REALTIME_POLICIES and _KTHREADD_PID not in (pid, ppid) and outside(pid)
    )


def _read() -> _Reading:
    busy, steal = _proc_stat_s()
    return _Reading(busy, steal, _ours_s(), _realtime_others())


def _difference(start: float | None, end: float | None) -> float | None:
    return None if start is None or end is None else end - start


class BackgroundWatch:
    """`with BackgroundWatch() as watch: run()`, then `watch.result`."""

    def __init__(self) -> None:
        self._start: _Reading | None = None
        self._seen: set[str] = set()
        self._stop = threading.Event()
        self._scanner = threading.Thread(target=self._scan, name="bench-background", daemon=True)
        self.result: Background | None = None

    def _scan(self) -> None:
        while not self._stop.wait(SCAN_PERIOD_S):
            self._seen |= _realtime_others()

    def __enter__(self) -> BackgroundWatch:
        self._start = _read()
        self._scanner.start()
        return self

    def __exit__(
        self,
        kind: type[BaseException] | None,
        error: BaseException | None,
        traceback: TracebackType | None,
    ) -> None:
        self._stop.set()
        self._scanner.join()
        start, end = self._start, _read()
        assert start is not None
        busy = _difference(start.busy_s, end.busy_s)
        seen = start.realtime_others | end.realtime_others | self._seen
        self.result = Background(
            other_cpu_s=None if busy is None else max(0.0, busy - (end.ours_s - start.ours_s)),
            steal_s=_difference(start.steal_s, end.steal_s),
            realtime_others=tuple(sorted(seen)),
        )
