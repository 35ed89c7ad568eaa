"""One configured CAN channel as the cyclic part uses it, and the backend's fault latch.

A `CanChannel` is a python-can bus with the channel's name and its count of bad frames;
`send` never waits and never raises: a frame the bus refuses (a full transmit queue,
bus-off) latches "bus_error" naming the channel, and the caller goes on, since a retry
inside a tick would only delay the rest of it. `FaultLatch` keeps the first fault the
bus reported until the operator's reset (`RigBackend.check` / `clear_faults`).
Dataflow position: under `read sensors` and `write commands`, above python-can.
"""

from __future__ import annotations

import can

from drivers.can.config import ChannelConfig
from drivers.interfaces import BackendFault, BusCounts

DRIVE_FAULT = "drive_fault"
BUS_ERROR = "bus_error"


class FaultLatch:
    """The first fault reported since the last `clear`; later ones add nothing, as the
    server faults on the first and the operator resets them all at once."""

    __slots__ = ("fault",)

    def __init__(self) -> None:
        self.fault: BackendFault | None = None

    def latch(self, code: str, detail: str) -> None:
        if self.fault is None:
            self.fault = BackendFault(code, detail)

    def clear(self) -> None:
        self.fault = None


class CanChannel:
    """A configured channel's bus, its bad-frame count and a send that cannot block."""

    __slots__ = ("_counts", "_latch", "bad_frames", "bus", "config", "max_bad_frames", "name")

    def __init__(
        self,
        config: ChannelConfig,
        bus: can.BusABC,
        latch: FaultLatch,
        max_bad_frames: int,
        counts: BusCounts | None = None,
    ) -> None:
        self.config = config
        self.name = config.name
        self.bus = bus
        self.bad_frames = 0
        """Frames of a wrong length or an unexpected ID since the last reset."""
        self.max_bad_frames = max_bad_frames
        self._latch = latch
        self._counts = BusCounts() if counts is None else counts
        """The backend's, which a reset does not clear."""

    def send(self, msg: can.Message, what: str) -> bool:
        """Put `msg` on the wire now; False (and "bus_error" latched) if the bus refused.
        `timeout=0` means "do not wait" to every python-can interface."""
        try:
            self.bus.send(msg, timeout=0.0)
        except (can.CanError, OSError) as error:
            self._latch.latch(BUS_ERROR, f"{self.name}: sending {what} failed: {error}")
            return False
        return True

    def bad_frame(self, why: str) -> None:
        """Count one malformed or unexpected frame; past `max_bad_frames` it is a fault."""
        self.bad_frames += 1
        self._counts.bad_frames += 1
        if self.bad_frames > self.max_bad_frames:
            self._latch.latch(
                BUS_ERROR,
                f"{self.name}: {self.bad_frames} bad frames (more than {self.max_bad_frames}); "
                f"the last: {why}",
            )

    def bus_error(self, detail: str) -> None:
        self._latch.latch(BUS_ERROR, f"{self.name}: {detail}")

    def shutdown(self) -> None:
        self.bus.shutdown()
