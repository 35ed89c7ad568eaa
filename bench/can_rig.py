"""BENCHMARKS.md §8, the CAN rig: bus load, the backend's cycle, the server's loop on it.

    python -m bench.can_rig [--quick]

Three parts, one after another: the bus load per channel of examples/rig-emulated.toml
(arithmetic, drivers/can/bus_load.py), the CAN backend's whole cycle against `biartic
emulate` (bench/can_backend_cycle.py, 20 s), and the server's loop on the emulated rig
beside the simulated one and the machine's floor (bench/can_rig_loop.py, about 3.5
minutes; `--quick`: seconds). Run alone it rewrites only its own section of
BENCHMARKS.md; `make bench` runs it among the others.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from bench import can_backend_cycle, can_rig_loop
from bench.can_backend_cycle import BackendCycleResult
from bench.can_rig_loop import CanRigLoopResult
from bench.emulated_rig import EXAMPLE, read_can_config
from drivers.can.bus_load import ChannelLoad, channel_loads, one_bus

ROOT = Path(__file__).resolve().parents[1]


@dataclass(frozen=True, slots=True)
class CanRigResult:
    config: Path
    loads: list[ChannelLoad]
    one_bus: ChannelLoad
    drain_budget_us: int
    cycle: BackendCycleResult
    loop: CanRigLoopResult


def bus_loads(config_path: Path = EXAMPLE) -> tuple[list[ChannelLoad], ChannelLoad, int]:
    """(each channel's load, the one-bus alternative, the drain budget) of a RIG.toml."""
    config = read_can_config(config_path)
    loads = channel_loads(config)
    return loads, one_bus(loads), config.master.drain_budget_us


def measure(quick: bool = False, say: Callable[[str], None] = print) -> CanRigResult:
    loads, both, budget = bus_loads()
    cycle = can_backend_cycle.measure(quick, say)
    loop = can_rig_loop.measure(quick, say)
    return CanRigResult(EXAMPLE, loads, both, budget, cycle, loop)


def main(argv: list[str] | None = None) -> int:
    """Measure, and put §8 into BENCHMARKS.md in place of its previous one."""
    from bench.report_can_rig import can_rig_lines  # noqa: PLC0415 (a cycle)
    from bench.sections import replace_section  # noqa: PLC0415

    parser = argparse.ArgumentParser(prog="python -m bench.can_rig", description=__doc__)
    parser.add_argument("--quick", action="store_true", help="seconds instead of minutes")
    args = parser.parse_args(argv)
    quick = args.quick or os.environ.get("BENCH_QUICK", "") not in ("", "0")
    result = measure(quick, lambda message: print(f"bench: {message}", file=sys.stderr, flush=True))
    lines = can_rig_lines(result)
    path = ROOT / "BENCHMARKS.md"
    path.write_text(replace_section(path.read_text(encoding="utf-8"), lines), encoding="utf-8")
    print(f"bench: wrote the CAN rig section of {path.name}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
