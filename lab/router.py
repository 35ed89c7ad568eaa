"""`biartic router`: a Zenoh router for a lab, with its access control and its refusals.

Servers, consoles, recorders and a lab's scripts connect to the router; no peer needs
another's address. eclipse-zenoh opens the router in this process (mode "router");
`zenohd` from the Zenoh project does the same job with the Zenoh configuration
`RouterConfig.zenoh_json` builds (docs/lab-network.md). With access control on, this
process reads Zenoh's log from its own standard output (a pipe in its place) and
publishes every refusal on the rig's `security` key; the rest of the log goes on.
"""

from __future__ import annotations

import os
import select
import sys
import threading
from collections.abc import Callable
from types import TracebackType

import msgspec
import zenoh

from contract.access import SecurityEvent
from contract.bus import RigKeys, check_rig_name
from lab.refusals import ACCESS_LOG_FILTER, RefusalReader
from lab.router_config import RouterConfig

IDLE_PERIOD_S = 0.05
"""A quiet log is looked at this often, so a lone refusal is told without waiting for
the next line."""


class LogTap:
    """Standard output (where Zenoh's log goes) replaced by a pipe whose lines go to
    `on_line` first; lines it does not keep for itself go on to the real output. The
    reader only parses and forwards: a slow reader would stall whoever logs."""

    def __init__(self, on_line: Callable[[str], bool], on_idle: Callable[[], None]) -> None:
        self._on_line = on_line
        self._on_idle = on_idle
        sys.stdout.flush()
        self.output = os.dup(1)
        """The real standard output, for what this process says itself."""
        read_end, write_end = os.pipe()
        os.dup2(write_end, 1)
        os.close(write_end)
        self._reader = threading.Thread(target=self._read, args=(read_end,), daemon=True)
        self._reader.start()

    def _read(self, read_end: int) -> None:
        pending = b""
        try:
            while True:
                ready, _, _ = select.select([read_end], [], [], IDLE_PERIOD_S)
                if not ready:
                    self._on_idle()
                    continue
                chunk = os.read(read_end, 65536)
                if not chunk:
                    return  # every writer has gone
                *lines, pending = (pending + chunk).split(b"\n")
                for line in lines:
                    self._take(line.decode(errors="replace") + "\n")
        finally:
            os.close(read_end)

    def _take(self, line: str) -> None:
        try:
            kept = self._on_line(line)
        except Exception:  # a line the reader chokes on still reaches the log
            kept = False
        if not kept:
            os.write(self.output, line.encode())

    def close(self) -> None:
        sys.stdout.flush()
        os.dup2(self.output, 1)  # the pipe's last writer goes: the reader ends
        self._reader.join(1.0)
        os.close(self.output)


class Router:
    """The open router session; a context manager."""

    def __init__(self, config: RouterConfig) -> None:
        self.config = config
        self._encode = msgspec.json.Encoder().encode
        self._tap: LogTap | None = None
        self.reader: RefusalReader | None = None
        self._session: zenoh.Session | None = None
        if config.roles is not None:
            self.reader = RefusalReader(self._publish)
            self._tap = LogTap(self.reader.line, self.reader.flush)
            zenoh.init_log_from_env_or(ACCESS_LOG_FILTER)
        else:
            zenoh.init_log_from_env_or("warn")
        try:
            self._session = zenoh.open(config.zenoh_config())
        except BaseException:
            self._close_tap()
            raise

    @property
    def session(self) -> zenoh.Session:
        assert self._session is not None
        return self._session

    def _publish(self, rig: str | None, event: SecurityEvent) -> None:
        rigs = [rig] if rig is not None and _is_rig(rig) else self._every_rig()
        payload = self._encode(event)
        print(f"biartic router: {event.detail}", file=sys.stderr, flush=True)
        session = self._session  # None while the router is still opening
        if session is None:
            return
        for name in rigs:
            session.put(RigKeys(name).security, payload)

    def _every_rig(self) -> list[str]:
        return sorted(self.config.roles.rigs) if self.config.roles is not None else []

    def _close_tap(self) -> None:
        if self._tap is not None:
            self._tap.close()
            self._tap = None

    def close(self) -> None:
        session, self._session = self._session, None
        if session is not None:
            session.close()  # type: ignore[no-untyped-call]
        self._close_tap()

    def __enter__(self) -> Router:
        return self

    def __exit__(
        self,
        kind: type[BaseException] | None,
        error: BaseException | None,
        traceback: TracebackType | None,
    ) -> None:
        self.close()


def _is_rig(name: str) -> bool:
    try:
        check_rig_name(name)
    except ValueError:
        return False
    return True
