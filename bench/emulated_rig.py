"""`biartic emulate` as a subprocess for the CAN benchmarks, on channels of its own.

`EmulatedRig(workdir, tag)` writes a copy of examples/rig-emulated.toml (and its DBC)
into `workdir` with channel names and a rig name unique to this process and `tag`, so
a benchmark never meets another run's hubs or rig keys, and starts the emulator on it;
stderr goes to a file (the emulator reports there for as long as it runs, and a pipe
nobody reads would stall it). Leaving the block stops it with SIGTERM and keeps its
summary line (`summary`). Dataflow position: outside the rig, as its hardware.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
import tomllib
from pathlib import Path
from types import TracebackType
from typing import Self

from drivers.can.config import CanConfig, load_can_config

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "rig-emulated.toml"
DBC = ROOT / "examples" / "rig-sensors.dbc"
READY_TIMEOUT_S = 30.0
STOP_TIMEOUT_S = 10.0
PREFIX = "biartic emulate: "


def write_config(workdir: Path, tag: str) -> tuple[Path, str]:
    """(the copied RIG.toml, its rig name): channels and rig named after this process."""
    unique = f"bench-{tag}-{os.getpid()}"
    text = EXAMPLE.read_text(encoding="utf-8")
    for old, new in (
        ('"emulated-drives"', f'"{unique}-drives"'),
        ('"emulated-sensors"', f'"{unique}-sensors"'),
        ('name = "emulated"', f'name = "{unique}"'),
    ):
        if old not in text:
            raise RuntimeError(f"{EXAMPLE.name} no longer has {old}: the bench cannot rename it")
        text = text.replace(old, new)
    shutil.copy(DBC, workdir / DBC.name)
    path = workdir / "rig.toml"
    path.write_text(text, encoding="utf-8")
    return path, unique


def read_can_config(path: Path) -> CanConfig:
    table = tomllib.loads(path.read_text(encoding="utf-8"))["can"]
    return load_can_config(table, path.parent)


class EmulatedRig:
    """The emulator on a unique copy of the example, from `__enter__` to `__exit__`."""

    def __init__(self, workdir: Path, tag: str) -> None:
        self.config_path, self.rig_name = write_config(workdir, tag)
        self.config = read_can_config(self.config_path)
        self._log = workdir / "emulate.err"
        self._process: subprocess.Popen[bytes] | None = None
        self.summary = ""
        """The emulator's last line, `stopped: world at t=...; SYNC answered ...`."""

    def __enter__(self) -> Self:
        argv = [sys.executable, "-m", "biartic", "emulate", "--config", str(self.config_path)]
        with self._log.open("wb") as err:
            self._process = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=err)
        deadline_s = time.monotonic() + READY_TIMEOUT_S
        while f"{PREFIX}ready" not in self.stderr():
            if self._process.poll() is not None or time.monotonic() > deadline_s:
                self.__exit__(None, None, None)
                raise RuntimeError(f"biartic emulate did not get ready:\n{self.stderr()}")
            time.sleep(0.05)
        return self

    def stderr(self) -> str:
        return self._log.read_text(encoding="utf-8", errors="replace")

    def lines(self, containing: str) -> list[str]:
        """The emulator's stderr lines with `containing`, its prefix removed."""
        return [
            line.removeprefix(PREFIX) for line in self.stderr().splitlines() if containing in line
        ]

    def __exit__(
        self,
        kind: type[BaseException] | None,
        error: BaseException | None,
        traceback: TracebackType | None,
    ) -> None:
        process = self._process
        if process is None:
            return
        self._process = None
        if process.poll() is None:
            process.send_signal(signal.SIGTERM)
            try:
                process.wait(STOP_TIMEOUT_S)
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait()
        stopped = self.lines("stopped:")
        self.summary = stopped[-1].removeprefix("stopped: ") if stopped else ""
