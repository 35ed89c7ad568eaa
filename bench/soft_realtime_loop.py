"""The opensourceleg SDK's `SoftRealtimeLoop` at 1 kHz, beside the biartic loop.

bench/osl_loop.py runs in .venv-osl (built by `make bench`: opensourceleg 3.5.0 pins
numpy<2) as a subprocess, once as shipped (the priority it is started with, here normal)
and, where this process may ask for it, once under SCHED_FIFO 80 pinned to the last CPU,
as the biartic loop runs. Nothing else runs meanwhile: this process waits for the child.
"""

from __future__ import annotations

import os
import subprocess
from dataclasses import dataclass
from pathlib import Path

import msgspec

from server.safety import SafetyLimits

ROOT = Path(__file__).resolve().parents[1]
OSL_PYTHON = ROOT / ".venv-osl" / "bin" / "python"
SCRIPT = Path(__file__).with_name("osl_loop.py")
DURATION_S = 300.0
PERIOD_S = 0.001
FIFO_PRIORITY = 80
"""The biartic loop's priority (server/realtime.py)."""
OVERRUN_THRESHOLD_US = SafetyLimits().overrun_threshold_s * 1e6
"""The biartic server's threshold, so that both loops count overruns alike."""
_REFUSED = 3
"""osl_loop.py's exit status when the OS refuses the real-time set-up."""


class OslLoopReport(msgspec.Struct, frozen=True, kw_only=True):
    """What bench/osl_loop.py prints."""

    ticks: int
    lateness_p50_us: float
    lateness_p99_us: float
    lateness_max_us: float
    lateness_min_us: float
    """Below zero where a wake-up came before the ideal time (the SDK adds dt to a float)."""
    overruns: int
    scheduler: str
    cpu: str
    period_s: float
    opensourceleg: str
    python: str


@dataclass(frozen=True, slots=True)
class SoftRealtimeLoopResult:
    setup: str
    """How the loop was asked to run."""
    report: OslLoopReport | None
    skipped: str = ""
    """Why there is no report."""


def _last_cpu() -> int:
    return sorted(os.sched_getaffinity(0))[-1]


def measure(duration_s: float = DURATION_S, fifo: bool = False) -> SoftRealtimeLoopResult:
    """One run of bench/osl_loop.py; `fifo` adds SCHED_FIFO 80 and the last CPU."""
    cpu = _last_cpu()
    setup = f"SCHED_FIFO {FIFO_PRIORITY} on CPU {cpu}" if fifo else "as shipped"
    if not OSL_PYTHON.exists():
        raise RuntimeError(f"{OSL_PYTHON} is missing: `make bench` builds it")
    if fifo and os.geteuid() != 0:
        return SoftRealtimeLoopResult(setup, None, "not run: the bench is not root")
    argv = [str(OSL_PYTHON), str(SCRIPT), f"--ticks={round(duration_s / PERIOD_S)}"]
    argv.append(f"--overrun-us={OVERRUN_THRESHOLD_US:g}")
    if fifo:
        argv += [f"--fifo={FIFO_PRIORITY}", f"--cpu={cpu}"]
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1")
    done = subprocess.run(
        argv, env=env, capture_output=True, timeout=duration_s + 120.0, check=False
    )
    if fifo and done.returncode == _REFUSED:
        return SoftRealtimeLoopResult(setup, None, done.stderr.decode(errors="replace").strip())
    if done.returncode != 0:
        raise RuntimeError(
            f"{SCRIPT.name} exited with {done.returncode}: {done.stderr.decode(errors='replace')}"
        )
    return SoftRealtimeLoopResult(setup, msgspec.json.decode(done.stdout, type=OslLoopReport))
