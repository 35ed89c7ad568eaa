"""How far `biartic emulate` lags a 1 kHz master: SYNC to the cycle's last answer.

    python -m bench.emulator_lag [--cycles 5000]

Starts the emulator on a copy of examples/rig-emulated.toml with channels of its own,
plays the master (NMT start, then per millisecond a SYNC on each channel and a drain of
both buses for up to 0.9 ms), and prints the time from the SYNC to the last of the
cycle's eight answers (four TPDOs at the drives' factory mapping, four sensor frames),
how many cycles did not complete within 0.5 ms (the server's drain budget) and 0.9 ms,
and the emulator's own summary line. The master busy-polls, as the server's drain does.
"""

from __future__ import annotations

import argparse
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import can

ROOT = Path(__file__).resolve().parent.parent
ANSWERS = {0x181, 0x182, 0x281, 0x282, 0x110, 0x111, 0x120, 0x130}


def _frame(can_id: int, data: bytes = b"") -> can.Message:
    return can.Message(arbitration_id=can_id, data=data, is_extended_id=False)


def measure(cycles: int, workdir: Path) -> tuple[list[float], int, str]:
    """(round trips in s of the complete cycles, incomplete cycles, emulator summary)."""
    drives, sensors = f"lag-{os.getpid()}-drives", f"lag-{os.getpid()}-sensors"
    text = (ROOT / "examples" / "rig-emulated.toml").read_text(encoding="utf-8")
    text = text.replace('"emulated-drives"', f'"{drives}"')
    text = text.replace('"emulated-sensors"', f'"{sensors}"')
    (workdir / "rig.toml").write_text(text, encoding="utf-8")
    shutil.copy(ROOT / "examples" / "rig-sensors.dbc", workdir)
    command = [sys.executable, "-m", "biartic", "emulate", "--config", str(workdir / "rig.toml")]
    process = subprocess.Popen(command, stderr=subprocess.PIPE, text=True)
    assert process.stderr is not None
    process.stderr.readline()  # ready
    buses = (
        can.Bus(interface="biartic-hub", channel=drives),
        can.Bus(interface="biartic-hub", channel=sensors),
    )
    try:
        buses[0].send(_frame(0x000, bytes((0x01, 0))))
        trips: list[float] = []
        incomplete = 0
        start = time.monotonic() + 0.05
        for k in range(cycles):
            deadline = start + k * 1e-3
            while time.monotonic() < deadline:
                pass
            sent = time.monotonic()
            for bus in buses:
                bus.send(_frame(0x080))
            got: set[int] = set()
            last = sent
            while got != ANSWERS and time.monotonic() < sent + 0.9e-3:
                for bus in buses:
                    while (msg := bus.recv(0)) is not None:
                        if msg.arbitration_id in ANSWERS:
                            got.add(msg.arbitration_id)
                            last = max(last, msg.timestamp)
            if got == ANSWERS:
                trips.append(last - sent)
            else:
                incomplete += 1
    finally:
        for bus in buses:
            bus.shutdown()
        process.send_signal(signal.SIGTERM)
        summary = process.communicate(timeout=30)[1].strip().splitlines()[-1]
    return trips, incomplete, summary


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cycles", type=int, default=5000)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as workdir:
        trips, incomplete, summary = measure(args.cycles, Path(workdir))
    trips.sort()

    def us(share: float) -> float:
        return trips[min(int(share * len(trips)), len(trips) - 1)] * 1e6 if trips else 0.0

    over = sum(t > 0.5e-3 for t in trips) + incomplete
    print(
        f"{args.cycles} cycles at 1 kHz: SYNC -> last answer p50 {us(0.5):.0f} us, "
        f"p90 {us(0.9):.0f} us, p99 {us(0.99):.0f} us; not complete in 0.5 ms: {over}, "
        f"in 0.9 ms: {incomplete}"
    )
    print(summary)
    return 0


if __name__ == "__main__":
    sys.exit(main())
