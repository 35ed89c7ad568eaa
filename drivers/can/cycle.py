"""The cyclic part of the CAN rig: SYNC, the master's heartbeat and the drain, per tick.

`CanCycle.sync(t_s)` runs in the loop process, inside the tick, with no thread of its
own: it sends SYNC on every channel, the master's heartbeat on the drives' channels
every `heartbeat_period_ms` of tick time, then drains with `recv(0)`, never waiting,
until every frame this cycle should bring has arrived (two TPDOs per drive, one frame
per sensor) or `drain_budget_us` is spent. Because the loop produces SYNC and heartbeat
itself, a loop that dies stops them and the drives disable (0x6007). Each frame goes to
its device by a look-up of its ID; a frame of a wrong length or an unexpected ID is
counted on its channel, an error frame or a bus-off / error-passive state latches
"bus_error". Dataflow position: `backend.sync` at the top of each tick.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass

import can

from drivers.can.channel import CanChannel
from drivers.can.cia402 import HEARTBEAT_COB_ID_BASE, SYNC_COB_ID, NmtState
from drivers.can.error_frames import ControllerStatus, ErrorClass, describe

EXTENDED_KEY = 1 << 29
"""Added to the ID of an extended frame in the routing tables: 11- and 29-bit IDs differ."""

_INFORMATIONAL_CLASSES = (
    ErrorClass.RESTARTED | ErrorClass.LOST_ARBITRATION | ErrorClass.CONTROLLER | ErrorClass.COUNTERS
)
_INFORMATIONAL_STATUS = (
    ControllerStatus.RX_WARNING | ControllerStatus.TX_WARNING | ControllerStatus.ACTIVE
)

Handler = Callable[[bytes | bytearray, int], None]


@dataclass(frozen=True, slots=True)
class Route:
    """Where frames of one ID go."""

    handler: Handler
    length: int | None
    """The data bytes the frame must have; None: the handler checks."""
    slot: int
    """Its place among the frames expected every cycle; -1: not expected every cycle."""
    what: str
    """The node and frame, for errors."""


def route_key(can_id: int, extended: bool) -> int:
    return can_id | EXTENDED_KEY if extended else can_id


def is_informational(error_class: int, data: bytes | bytearray) -> bool:
    """An error frame that reports no error: a restart after bus-off, back to
    error-active, lost arbitration, error warnings, counters."""
    if not error_class or error_class & ~_INFORMATIONAL_CLASSES:
        return False
    if error_class & ErrorClass.CONTROLLER:
        return len(data) > 1 and not data[1] & ~_INFORMATIONAL_STATUS
    return True


def is_rx_overflow(error_class: int, data: bytes | bytearray) -> bool:
    """A controller's error frame saying its receive queue overflowed (frames lost)."""
    return bool(
        error_class & ErrorClass.CONTROLLER
        and len(data) > 1
        and data[1] & ControllerStatus.RX_OVERFLOW
    )


class CanCycle:
    """SYNC, heartbeat and drain over the configured channels."""

    def __init__(
        self,
        channels: Iterable[tuple[CanChannel, dict[int, Route]]],
        heartbeat_channels: Iterable[CanChannel],
        slot_names: list[str],
        master_node_id: int,
        heartbeat_period_ms: int,
        drain_budget_us: int,
    ) -> None:
        self._channels = tuple((ch, ch.bus, routes) for ch, routes in channels)
        self._heartbeat_channels = tuple(heartbeat_channels)
        self.slot_names = slot_names
        """The device frame of each slot, for errors: "ankle_drive TPDO1", ..."""
        self._seen = [0] * len(slot_names)
        """The cycle in which each slot's frame last arrived; 0: never."""
        self.cycle = 0
        self.missing = 0
        """Expected frames that did not arrive in the last drain."""
        self._sync = can.Message(arbitration_id=SYNC_COB_ID, data=b"", is_extended_id=False)
        self._heartbeat = can.Message(
            arbitration_id=HEARTBEAT_COB_ID_BASE + master_node_id,
            data=bytes((NmtState.OPERATIONAL,)),
            is_extended_id=False,
        )
        self._heartbeat_period_us = heartbeat_period_ms * 1000
        self._next_heartbeat_us: int | None = None
        self._budget_ns = drain_budget_us * 1000
        self._ticked = False
        """Whether a tick's `sync` has drained: until then nobody drained the buses."""

    def sync(self, t_s: float, budget_ns: int | None = None) -> None:
        """One cycle, for the tick's deadline `t_s`: SYNC, the heartbeat when due, drain
        (for `budget_ns`, by default the configured drain budget)."""
        for channel, _, _ in self._channels:
            channel.send(self._sync, "SYNC")
        t_us = round(t_s * 1e6)
        due = self._next_heartbeat_us
        if due is None or t_us >= due:
            for channel in self._heartbeat_channels:
                channel.send(self._heartbeat, "the master's heartbeat")
            due = t_us if due is None else due
            due += self._heartbeat_period_us
            self._next_heartbeat_us = due if due > t_us else t_us + self._heartbeat_period_us
        self.drain(self._budget_ns if budget_ns is None else budget_ns)
        self._ticked = True
        self.check_bus_states()

    def sync_without_heartbeat(self, budget_ns: int) -> None:
        """SYNC and a drain of `budget_ns`, for bring-up: before the first tick the
        drives must not start watching a heartbeat that the loop has yet to produce."""
        for channel, _, _ in self._channels:
            channel.send(self._sync, "SYNC")
        self.drain(budget_ns)
        self.check_bus_states()

    def send_sync(self, channels: Iterable[CanChannel]) -> None:
        for channel in channels:
            channel.send(self._sync, "SYNC")

    def never_seen(self) -> list[str]:
        """The expected frames that have not arrived once."""
        return [name for name, cycle in zip(self.slot_names, self._seen, strict=True) if not cycle]

    def drain(self, budget_ns: int) -> None:
        """Every frame queued now and arriving within `budget_ns`, until all of this
        cycle's expected frames are in and the queues are empty."""
        self.cycle += 1
        cycle = self.cycle
        seen = self._seen
        missing = len(seen)
        clock = time.monotonic_ns
        deadline_ns = clock() + budget_ns
        channels = self._channels
        while True:
            got = False
            for channel, bus, routes in channels:
                try:
                    msg = bus.recv(0.0)
                except (can.CanError, OSError) as error:  # a bus gone: never retried here
                    channel.bus_error(f"receiving failed: {error}")
                    continue
                if msg is None:
                    continue
                got = True
                now_ns = clock()
                if msg.is_error_frame:
                    self._error_frame(channel, msg)
                    continue
                key = msg.arbitration_id
                if msg.is_extended_id:
                    key |= EXTENDED_KEY
                route = routes.get(key)
                data = msg.data
                if route is None or msg.is_remote_frame:
                    kind = "remote frame" if msg.is_remote_frame else "frame"
                    channel.bad_frame(f"unexpected {kind} 0x{msg.arbitration_id:03X}")
                    continue
                if route.length is not None and len(data) != route.length:
                    channel.bad_frame(
                        f"{route.what} with {len(data)} data bytes, not {route.length}"
                    )
                    continue
                route.handler(data, now_ns)
                slot = route.slot
                if slot >= 0 and seen[slot] != cycle:
                    seen[slot] = cycle
                    missing -= 1
            if clock() >= deadline_ns or not (got or missing > 0):
                break
        self.missing = missing

    def check_bus_states(self) -> None:
        """Bus-off and error-passive as the interface reports them (`BusABC.state`)."""
        for channel, bus, _ in self._channels:
            state = bus.state
            if state is not can.BusState.ACTIVE:
                channel.bus_error("bus-off" if state is can.BusState.ERROR else "error passive")

    def _error_frame(self, channel: CanChannel, msg: can.Message) -> None:
        error_class = msg.arbitration_id
        if not self._ticked and is_rx_overflow(error_class, msg.data):
            # between bring-up and the first tick (the controllers are built meanwhile,
            # seconds on a cold design cache) nobody drains, and the drives' heartbeats
            # overflow the receive queue. What was lost is said again: a drive's state
            # is in its next TPDO1, which the first tick's SYNC brings.
            return
        if not is_informational(error_class, msg.data):
            channel.bus_error(f"error frame: {describe(error_class, msg.data)}")
