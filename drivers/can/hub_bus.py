"""`can.Bus(interface="biartic-hub", channel=NAME)`: a python-can bus on a local hub.

Registered through python-can's `can.interface` entry points (pyproject.toml), so any
process of this machine reaches the channel that a `drivers.can.hub.CanHub` hosts, and
the drivers do not know which transport they run on. It behaves as SocketCAN does where
a driver can tell: `send` never waits (a full buffer raises CanOperationError with
ENOBUFS, "transmit buffer full"); `recv(0)` returns at once; error frames arrive as
python-can error frames with SocketCAN's class bits (drivers/can/error_frames.py), and
`state` follows them (bus-off -> BusState.ERROR, error-passive -> PASSIVE, restarted ->
ACTIVE); a bus-off client's `send` raises until the hub restarts it. Frames carry
`time.monotonic()` at reception as their timestamp. Filters are applied here, and a
frame that does not match is skipped without ending a `recv(0)` early (which python-can's
fallback filtering would do, PR #1686).
Measured on the 2-CPU development VM (docs/can-transport.md): `recv(0)` on a drained bus
2.5 us, `send` 3 us, a round trip between two processes through the hub 100-120 us at
the median, 140-180 us p99.
Dataflow position: under the drivers; its peer is the hub's relay thread.
"""

from __future__ import annotations

import errno
import math
import select
import socket
import time
from collections.abc import Sequence

import can
from can.typechecking import AutoDetectedConfig, CanFilters, Channel

from drivers.can.error_frames import ControllerStatus, ErrorClass, describe
from drivers.can.hub_protocol import (
    FLAG_ERROR,
    FLAG_EXTENDED,
    FLAG_HELLO,
    FLAG_REMOTE,
    OPTION_RECEIVE_OWN,
    PROTOCOL_VERSION,
    RECORD,
    RECORD_SIZE,
    channel_of_address,
    hub_address,
)

INTERFACE = "biartic-hub"
CONNECT_TIMEOUT_S = 2.0
_SEND_FLAGS = socket.MSG_DONTWAIT | socket.MSG_NOSIGNAL
_PASSIVE = ControllerStatus.RX_PASSIVE | ControllerStatus.TX_PASSIVE


class HubBus(can.BusABC):
    """One client of a channel's hub.

    `bitrate` is accepted for the RIG.toml's sake and not used: the hub has no bit
    timing. `receive_own_messages` asks the hub to return this bus's own frames to it;
    `ignore_rx_error_frames` drops error frames here (the bus state still follows them).
    """

    def __init__(
        self,
        channel: Channel,
        can_filters: CanFilters | None = None,
        receive_own_messages: bool = False,
        ignore_rx_error_frames: bool = False,
        bitrate: int | None = None,
        connect_timeout_s: float = CONNECT_TIMEOUT_S,
        **kwargs: object,
    ) -> None:
        if not isinstance(channel, str):
            raise can.CanInitializationError(f"{INTERFACE}: a channel is a name, not {channel!r}")
        self.channel = channel
        self.bitrate = bitrate
        self._ignore_error_frames = ignore_rx_error_frames
        self._state = can.BusState.ACTIVE
        self._rx = bytearray(RECORD_SIZE)
        self._tx = bytearray(RECORD_SIZE)
        self._sock = _connect(channel, connect_timeout_s)
        try:
            self.client_id = _handshake(self._sock, channel, receive_own_messages)
        except BaseException:
            self._sock.close()
            raise
        self._sock.setblocking(False)
        self._poll = select.poll()
        self._poll.register(self._sock, select.POLLIN)
        self.channel_info = f"{INTERFACE} channel {channel!r}, client {self.client_id}"
        super().__init__(channel, can_filters, **kwargs)

    @property
    def state(self) -> can.BusState:
        """What the error frames received so far say of this node's controller."""
        return self._state

    @state.setter
    def state(self, new_state: can.BusState) -> None:
        raise NotImplementedError(f"{INTERFACE}: the hub decides the bus state")

    def fileno(self) -> int:
        return self._sock.fileno()

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        """Put one frame on the bus, never waiting (`timeout` is not used)."""
        if self._state is can.BusState.ERROR:
            raise can.CanOperationError(
                f"{self.channel_info}: bus-off, nothing is sent until it restarts",
                errno.ENETDOWN,
            )
        if msg.is_fd or msg.dlc > 8 or len(msg.data) > 8:
            raise can.CanOperationError(f"{self.channel_info}: classic CAN frames only: {msg}")
        flags = (
            (FLAG_EXTENDED if msg.is_extended_id else 0)
            | (FLAG_REMOTE if msg.is_remote_frame else 0)
            | (FLAG_ERROR if msg.is_error_frame else 0)
        )
        RECORD.pack_into(self._tx, 0, msg.arbitration_id, flags, msg.dlc, msg.data)
        try:
            self._sock.send(self._tx, _SEND_FLAGS)
        except BlockingIOError as error:
            raise can.CanOperationError(
                f"{self.channel_info}: transmit buffer full (the hub is not draining)",
                errno.ENOBUFS,
            ) from error
        except OSError as error:
            raise self._gone(error) from error

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        deadline_s: float | None = None
        rx = self._rx
        while True:
            try:
                size = self._sock.recv_into(rx)
            except BlockingIOError:
                if timeout is not None and timeout <= 0.0:
                    return None, True  # recv(0): the common case of a drained bus, at once
                if deadline_s is None and timeout is not None:
                    deadline_s = time.monotonic() + timeout
                if not self._wait(deadline_s):
                    return None, True
                continue
            except OSError as error:
                raise self._gone(error) from error
            if size == 0:
                raise self._gone(None)
            stamp_s = time.monotonic()
            arbitration_id, flags, dlc, data = RECORD.unpack_from(rx)
            if flags & FLAG_HELLO:
                continue
            if flags & FLAG_ERROR:
                self._follow(arbitration_id, data)
                if self._ignore_error_frames:
                    continue
            message = can.Message(
                timestamp=stamp_s,
                arbitration_id=arbitration_id,
                is_extended_id=bool(flags & FLAG_EXTENDED),
                is_remote_frame=bool(flags & FLAG_REMOTE),
                is_error_frame=bool(flags & FLAG_ERROR),
                dlc=dlc,
                data=None if flags & FLAG_REMOTE else data[:dlc],
                channel=self.channel,
                is_rx=True,
            )
            if flags & FLAG_ERROR or self._filters is None or self._matches_filters(message):
                return message, True

    def _wait(self, deadline_s: float | None) -> bool:
        """Wait for a frame until the deadline; False when it passed first."""
        if deadline_s is None:
            self._poll.poll()
            return True
        left_s = deadline_s - time.monotonic()
        if left_s <= 0.0:
            return False
        return bool(self._poll.poll(math.ceil(left_s * 1e3)))

    def _follow(self, error_class: int, data: bytes) -> None:
        if error_class & ErrorClass.BUS_OFF:
            self._state = can.BusState.ERROR
        elif error_class & ErrorClass.RESTARTED or (
            error_class & ErrorClass.CONTROLLER and data[1] & ControllerStatus.ACTIVE
        ):
            self._state = can.BusState.ACTIVE
        elif error_class & ErrorClass.CONTROLLER and data[1] & _PASSIVE:
            self._state = can.BusState.PASSIVE

    def _gone(self, error: OSError | None) -> can.CanOperationError:
        why = f" ({error.strerror})" if error is not None and error.strerror else ""
        return can.CanOperationError(
            f"{INTERFACE}: the hub of channel {self.channel!r} is gone{why}",
            error.errno if error is not None and error.errno is not None else errno.ECONNRESET,
        )

    def shutdown(self) -> None:
        self._sock.close()
        super().shutdown()

    @staticmethod
    def _detect_available_configs() -> Sequence[AutoDetectedConfig]:
        """The channels whose hubs this user runs now, from /proc/net/unix."""
        try:
            with open("/proc/net/unix", encoding="ascii", errors="replace") as table:
                lines = table.read().splitlines()[1:]
        except OSError:
            return []
        channels = {
            channel
            for line in lines
            if len(fields := line.split()) >= 8
            and fields[5] == "01"  # listening
            and (channel := channel_of_address(fields[7])) is not None
        }
        return [{"interface": INTERFACE, "channel": channel} for channel in sorted(channels)]


def describe_error_frame(message: can.Message) -> str:
    """`bus-off`, `controller (rx passive)`: an error frame in words, for an event."""
    return describe(message.arbitration_id, message.data)


def _connect(channel: str, timeout_s: float) -> socket.socket:
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
    sock.settimeout(timeout_s)
    try:
        sock.connect(hub_address(channel))
    except (ConnectionRefusedError, FileNotFoundError) as error:
        sock.close()
        raise can.CanInitializationError(
            f"{INTERFACE}: no hub for channel {channel!r} on this machine (a "
            f"drivers.can.hub.CanHub({channel!r}) hosts one; the device emulator starts it)",
            errno.ECONNREFUSED,
        ) from error
    except (OSError, ValueError) as error:
        sock.close()
        raise can.CanInitializationError(f"{INTERFACE}: channel {channel!r}: {error}") from error
    return sock


def _handshake(sock: socket.socket, channel: str, receive_own: bool) -> int:
    """Say HELLO, and wait for the hub's: from then on it relays to this client."""
    options = OPTION_RECEIVE_OWN if receive_own else 0
    try:
        sock.send(RECORD.pack(PROTOCOL_VERSION, FLAG_HELLO, options, bytes(8)))
        reply = sock.recv(RECORD_SIZE)
    except TimeoutError as error:
        raise can.CanInitializationError(
            f"{INTERFACE}: the hub of channel {channel!r} did not answer in {sock.gettimeout()} s"
        ) from error
    except OSError as error:
        reply = b""
        if error.errno not in (errno.ECONNRESET, errno.EPIPE):
            raise can.CanInitializationError(
                f"{INTERFACE}: channel {channel!r}: {error}"
            ) from error
    if len(reply) != RECORD_SIZE or not reply[4] & FLAG_HELLO:
        raise can.CanInitializationError(
            f"{INTERFACE}: the hub of channel {channel!r} refused this client "
            f"(another protocol version than {PROTOCOL_VERSION}, or another user's hub)"
        )
    client_id: int = RECORD.unpack(reply)[0]
    return client_id
