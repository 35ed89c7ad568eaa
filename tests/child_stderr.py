"""A child process's stderr, line by line: what tests of real processes wait on.

A thread reads the child's stderr into a queue as it comes, so the child never blocks
on a full pipe; `wait_line` waits for a line (from the start) that matches, and fails
naming every line seen when the child ends first or the time runs out.
"""

from __future__ import annotations

import contextlib
import queue
import re
import subprocess
import threading
import time


class StderrLines:
    """The stderr lines of `process`, which must have been started with stderr=PIPE."""

    def __init__(self, process: subprocess.Popen[bytes], timeout_s: float) -> None:
        self.process = process
        self.timeout_s = timeout_s
        """How long `wait_line` waits by default (never reached when all is well)."""
        self.lines: queue.Queue[str] = queue.Queue()
        self.seen: list[str] = []
        self.pump = threading.Thread(target=self._pump, daemon=True)
        self.pump.start()

    def _pump(self) -> None:
        stream = self.process.stderr
        assert stream is not None
        with stream:
            for raw in stream:
                self.lines.put(raw.decode(errors="replace").rstrip("\n"))

    def refresh(self) -> list[str]:
        """Every line so far, without waiting."""
        while True:
            try:
                self.seen.append(self.lines.get_nowait())
            except queue.Empty:
                return self.seen

    def wait_line(self, pattern: str, timeout_s: float | None = None) -> re.Match[str]:
        """The first line (from the start) that matches `pattern`."""
        deadline = time.monotonic() + (self.timeout_s if timeout_s is None else timeout_s)
        while True:
            for line in self.refresh():
                if match := re.search(pattern, line):
                    return match
            ended = not self.pump.is_alive() and self.lines.empty()
            assert not ended, f"the process ended without a line like {pattern!r}: {self.seen}"
            assert time.monotonic() < deadline, f"no line like {pattern!r}: {self.seen}"
            with contextlib.suppress(queue.Empty):
                self.seen.append(self.lines.get(timeout=0.05))
