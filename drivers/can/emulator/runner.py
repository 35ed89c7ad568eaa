"""The device emulator as a process: hubs, buses, the emulated rig and its main loop.

`biartic emulate` builds an `Emulator` and calls `run` until told to stop. The hubs of
the config's "biartic-hub" channels run in a child process the emulator starts and
stops (hub_host.py says why); any other python-can interface, a lab's vcan say, is
opened as it is. The emulator joins each channel as one client for all of that
channel's nodes; the server joins as another. The main loop waits in `select` for frames,
at most 1 ms, so the drives' timers run every millisecond or more often whether SYNCs
come or not; it drains every bus with `recv(0)`, hands each frame to the rig (rig.py:
the world runs one period per SYNC cycle), lets due periods run, applies due faults,
and only then writes the log, so a SYNC's answers leave before anything else is done.
The drives of a hub channel are switched on when the master (a client of another
process) has joined it, so a master that starts after the emulator sees their boot-up;
a later master resets them (NMT) to see it again. Nothing here is real-time:
`LatencyStats` measures how long after its reception each SYNC was answered, and a pass
that ended more than `STALL_REPORT_S` after its wait should have is reported as a stall
(`stalled 4.9 ms at monotonic ...`): the process did not run, so its nodes could not
answer, which a server rightly finds stale; that is the machine, not the rig. The drives'
heartbeat consumers are checked in `rig.tick`, after every queued frame is read, so the
master's beats that queued during a stall count as a drive with a timer of its own would
have seen them.
Dataflow position: the world and its bus, in a process of their own.
"""

from __future__ import annotations

import contextlib
import os
import queue
import select
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import Self

import can

from drivers.backends import SimSettings
from drivers.can.config import CanConfig
from drivers.can.emulator.fault_schedule import ScheduledFault
from drivers.can.emulator.frame_log import FaultRecord, FrameLog
from drivers.can.emulator.hub_host import ERROR, JOINED, READY
from drivers.can.emulator.rig import EmulatedRig
from drivers.can.error_frames import ErrorClass, error_data
from drivers.can.hub_protocol import HubError
from drivers.can.sensor_codecs import SensorCodec
from drivers.interfaces import WearerGait

HUB_INTERFACE = "biartic-hub"
POLL_MS = 1
"""The longest wait for a frame: the drives' timers run at least this often."""
PREFIX = "biartic emulate:"
STALL_REPORT_S = 0.001
"""A pass that ends this much later than its wait should have is a stall, reported."""
STALLS_REPORTED = 50
"""Stalls reported line by line; the summary counts every one."""
HOST_EXIT_TIMEOUT_S = 5.0


@dataclass(frozen=True, slots=True)
class EmulatorSettings:
    rig_name: str
    config: CanConfig
    codecs: dict[str, SensorCodec]
    sim: SimSettings
    gait: WearerGait
    faults: tuple[ScheduledFault, ...] = ()
    log_path: Path | None = None
    refusals: tuple[tuple[str, int, int], ...] = ()
    """(drive, index, sub-index) of each object whose SDO writes the drive refuses."""
    stand_until_driven: bool = True
    """The wearer stands in the reference pose until a drive first carries a current
    (EmulatedRig); False: it walks from the first SYNC."""


@dataclass(slots=True)
class LatencyStats:
    """From a SYNC's reception to its answers sent, in 10 us bins up to 10 ms."""

    bins: list[int] = field(default_factory=lambda: [0] * 1001)
    count: int = 0
    max_us: float = 0.0
    queued: int = 0
    """SYNCs found waiting behind another of the same channel: cycles the loop was late."""

    def add(self, latency_s: float) -> None:
        us = latency_s * 1e6
        self.bins[min(max(int(us // 10), 0), 1000)] += 1
        self.count += 1
        self.max_us = max(self.max_us, us)

    def percentile_us(self, share: float) -> float:
        """The upper edge of the bin holding that share of the SYNCs."""
        wanted = share * self.count
        seen = 0
        for index, hits in enumerate(self.bins):
            seen += hits
            if seen >= wanted and hits:
                return 10.0 * (index + 1)
        return 0.0

    def summary(self) -> str:
        if not self.count:
            return "no SYNC answered"
        return (
            f"SYNC answered {self.percentile_us(0.5):.0f} / {self.percentile_us(0.99):.0f} / "
            f"{self.max_us:.0f} us after its reception (median / p99 / max, "
            f"{self.count} SYNCs), {self.queued} found queued behind another"
        )


class _HubHost:
    """The child process that hosts the hub channels' hubs (hub_host.py)."""

    def __init__(self, channels: list[str]) -> None:
        self.channels = channels
        self._process = subprocess.Popen(
            [sys.executable, "-m", "drivers.can.emulator.hub_host", *channels],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
        )
        assert self._process.stdout is not None
        self._stdout = self._process.stdout
        first = self._stdout.readline().decode(errors="replace").strip()
        if first != READY:
            self.close()
            problem = first.removeprefix(f"{ERROR} ") or "the hub host ended at start-up"
            raise HubError(problem)
        os.set_blocking(self._stdout.fileno(), False)
        self._partial = b""

    def fileno(self) -> int:
        return self._stdout.fileno()

    def joined(self) -> list[str]:
        """The channels whose master joined since the last call."""
        try:
            chunk = os.read(self.fileno(), 4096)
        except BlockingIOError:
            return []
        if not chunk:
            raise HubError("the hubs' process ended: every hub is gone")
        lines = (self._partial + chunk).split(b"\n")
        self._partial = lines.pop()
        prefix = f"{JOINED} "
        return [
            text.removeprefix(prefix)
            for line in lines
            if (text := line.decode()).startswith(prefix)
        ]

    def close(self) -> None:
        """Its stdin closed, it stops the hubs and exits; killed if it does not."""
        process = self._process
        if process.stdin is not None and not process.stdin.closed:
            with contextlib.suppress(OSError):
                process.stdin.close()
        try:
            process.wait(HOST_EXIT_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()
        self._stdout.close()


class _Channel:
    """One configured channel and our client bus on it."""

    def __init__(self, key: str, interface: str, channel: str, bitrate: int) -> None:
        self.key = key
        self.name = channel
        self.on_hub = interface == HUB_INTERFACE
        self.bus = can.Bus(interface=interface, channel=channel, bitrate=bitrate)
        self.powered = False

    def fileno(self) -> int | None:
        try:
            return self.bus.fileno()
        except NotImplementedError:
            return None  # drained every loop pass all the same

    def close(self) -> None:
        with contextlib.suppress(can.CanError):
            self.bus.shutdown()


class Emulator:
    """The emulated rig on its buses; a context manager that closes hubs and log."""

    def __init__(self, settings: EmulatorSettings, report: Callable[[str], None]) -> None:
        """`report` gets one line of text for each thing worth saying (stderr)."""
        self.settings = settings
        self._report = report
        self._channels: dict[str, _Channel] = {}
        self._host: _HubHost | None = None
        self._log: FrameLog | None = None
        self._rig: EmulatedRig | None = None
        self.stats = LatencyStats()
        self.stalls = 0
        self.longest_stall_s = 0.0
        self.first_sync_s: float | None = None
        self._cpu_at_first_sync_s = 0.0
        self.send_failures = 0
        self._pending_faults = sorted(settings.faults, key=lambda f: f.after_first_sync_s)
        self.poses: queue.SimpleQueue[str] = queue.SimpleQueue()
        """Poses the wearer is to take (`EmulatedRig.take_pose`), from any thread; the
        main loop takes them between passes."""

    def __enter__(self) -> Self:
        channels = self.settings.config.channels
        try:
            hub_channels = [c.channel for c in channels.values() if c.interface == HUB_INTERFACE]
            if hub_channels:
                self._host = _HubHost(hub_channels)
            for key, channel in channels.items():
                self._channels[key] = _Channel(
                    key, channel.interface, channel.channel, channel.bitrate
                )
            if self.settings.log_path is not None:
                self._log = FrameLog(self.settings.log_path)
            s = self.settings
            self._rig = EmulatedRig(
                s.config,
                s.codecs,
                s.sim,
                s.gait,
                self._send,
                self._bus_off,
                stand_until_driven=s.stand_until_driven,
            )
            for drive, index, subindex in s.refusals:
                self._rig.drives[drive].refuse_writes(index, subindex)
        except BaseException:
            self.close()
            raise
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    @property
    def rig(self) -> EmulatedRig:
        if self._rig is None:
            raise RuntimeError("the emulator is not open: use it as a context manager")
        return self._rig

    def ready_line(self) -> str:
        channels = ", ".join(
            f"{c.key}={c.name} ({'hub' if c.on_hub else c.bus.channel_info})"
            for c in self._channels.values()
        )
        nodes = ", ".join(
            f"{name} 0x{drive.node_id:02X}" for name, drive in self.rig.drives.items()
        )
        log = f"; log {self._log.path} (faults: {self._log.sidecar})" if self._log else ""
        return (
            f"{PREFIX} ready: rig {self.settings.rig_name!r} on {channels}; drives {nodes}; "
            f"sensors {', '.join(self.rig.sensors)}{log}; the world runs "
            f"{self.settings.sim.period_s * 1e3:g} ms per SYNC and stands still without it"
        )

    # the main loop ------------------------------------------------------------------

    def run(self, should_stop: Callable[[], bool]) -> None:
        """Serve the buses until `should_stop()` says so (checked every pass)."""
        rig = self.rig
        readable = [fd for c in self._channels.values() if (fd := c.fileno()) is not None]
        channels = tuple(self._channels.values())
        by_name = {channel.name: channel for channel in channels}
        host = self._host
        if host is not None:
            readable.append(host.fileno())
        monotonic_ns = time.monotonic_ns
        for channel in channels:  # a lab bus has no hub to tell who joined: on at once
            if not channel.on_hub:
                channel.powered = True
                rig.power_on(channel.key, monotonic_ns())
        while not should_stop():
            # at most 1 ms, or until a drive's heartbeat consumer times out: select's
            # timeout has microseconds, poll's whole milliseconds would make it late
            due_ns = rig.next_timer_ns()
            wait_s = POLL_MS * 1e-3
            waited_ns = monotonic_ns()
            if due_ns is not None:
                wait_s = min(wait_s, max(due_ns - waited_ns, 0) * 1e-9)
            select.select(readable, (), (), wait_s)
            drained = True
            while drained:  # until a pass over every bus finds nothing more
                drained = False
                for channel in channels:
                    drained |= self._drain(channel)
                rig.advance_due()
            now_ns = monotonic_ns()
            rig.tick(now_ns)
            while not self.poses.empty():
                pose = self.poses.get_nowait()
                rig.take_pose(pose)
                self._report(f"{PREFIX} the wearer takes the pose {pose}")
            if host is not None:
                for name in host.joined():
                    rig.power_on(by_name[name].key, now_ns)
            self._apply_due_faults()
            if self._log is not None:
                self._log.write_pending(now_ns * 1e-9)
            self._note_stall(waited_ns, wait_s)

    def _note_stall(self, waited_ns: int, wait_s: float) -> None:
        """Report a pass that ended `STALL_REPORT_S` later than its wait should have."""
        late_s = (time.monotonic_ns() - waited_ns) * 1e-9 - wait_s
        if late_s <= STALL_REPORT_S:
            return
        self.stalls += 1
        self.longest_stall_s = max(self.longest_stall_s, late_s)
        if self.stalls <= STALLS_REPORTED:
            self._report(
                f"{PREFIX} stalled {late_s * 1e3:.1f} ms at monotonic "
                f"{time.monotonic_ns() * 1e-9:.6f}: the process did not run, its nodes could "
                "not answer"
            )

    def _drain(self, channel: _Channel) -> bool:
        bus, rig, log = channel.bus, self.rig, self._log
        syncs = 0
        got = False
        while (msg := bus.recv(0)) is not None:
            got = True
            msg.channel = channel.name
            if log is not None:
                log.add(msg)
            if rig.on_frame(channel.key, msg, time.monotonic_ns()):
                self.stats.add(time.monotonic() - msg.timestamp)
                syncs += 1
                if self.first_sync_s is None:
                    self._first_sync(msg.timestamp)
        self.stats.queued += max(syncs - 1, 0)
        return got

    def _send(self, key: str, msg: can.Message) -> None:
        channel = self._channels[key]
        msg.timestamp = time.monotonic()
        msg.channel = channel.name
        msg.is_rx = False
        try:
            channel.bus.send(msg)
        except can.CanOperationError as error:
            self.send_failures += 1
            if self.send_failures == 1:
                self._report(f"{PREFIX} a frame was not sent on {channel.name}: {error}")
            return
        if self._log is not None:
            self._log.add(msg)

    def _bus_off(self, node: str, key: str) -> None:
        """The others on the channel see the failing node's error flags: one bus-error
        frame (what a controller with bus-error reporting gives), as it falls silent."""
        frame = can.Message(
            arbitration_id=int(ErrorClass.PROTOCOL | ErrorClass.BUS_ERROR),
            is_error_frame=True,
            is_extended_id=False,
            dlc=8,
            data=error_data(),
        )
        self._send(key, frame)

    # faults -------------------------------------------------------------------------

    def _first_sync(self, stamp_s: float) -> None:
        self.first_sync_s = stamp_s
        self._cpu_at_first_sync_s = time.process_time()
        self._report(f"{PREFIX} first SYNC at monotonic {stamp_s:.6f}: fault times count from it")
        if self._log is not None:
            self._log.first_sync(stamp_s)

    def _apply_due_faults(self) -> None:
        first = self.first_sync_s
        if first is None:
            return
        while self._pending_faults:
            fault = self._pending_faults[0]
            effect_s = time.monotonic()
            if effect_s < first + fault.after_first_sync_s:
                return
            self._pending_faults.pop(0)
            self.rig.inject(fault.node, fault.fault)
            t_s = effect_s - first
            self._report(
                f"{PREFIX} fault {fault.label} at t={t_s:.3f} s (monotonic {effect_s:.6f})"
            )
            if self._log is not None:
                self._log.fault(
                    FaultRecord(
                        fault.node, fault.fault.value, fault.after_first_sync_s, effect_s, t_s
                    )
                )

    # closing ------------------------------------------------------------------------

    def summary_line(self) -> str:
        world_s = self._rig.world.time_s if self._rig is not None else 0.0
        failures = f", {self.send_failures} frames not sent" if self.send_failures else ""
        frames = f", {self._log.frames} frames logged" if self._log is not None else ""
        summary = self.stats.summary()
        if self.stalls:
            summary += (
                f"; {self.stalls} stall{'' if self.stalls == 1 else 's'} of more than "
                f"{STALL_REPORT_S * 1e3:g} ms, "
                f"the longest {self.longest_stall_s * 1e3:.1f} ms"
            )
        cost = ""
        if self.first_sync_s is not None and world_s > 0.0:
            cycles = world_s / self.settings.sim.period_s
            cpu_us = (time.process_time() - self._cpu_at_first_sync_s) / cycles * 1e6
            cost = f"; {cpu_us:.0f} us of CPU per cycle (this process, its hubs not counted)"
        return f"{PREFIX} stopped: world at t={world_s:.3f} s; {summary}{failures}{frames}{cost}"

    def close(self) -> None:
        """Drives at zero current, buses and hubs down, the log closed; idempotent."""
        if self._rig is not None:
            self._rig.close()
        for channel in self._channels.values():
            channel.close()
        self._channels.clear()
        if self._host is not None:
            self._host.close()
            self._host = None
        if self._log is not None:
            self._log.close()
