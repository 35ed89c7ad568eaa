"""The local CAN hub: one channel's bus, as a thread inside whichever process hosts it.

    with CanHub("emulated-drives") as hub:      # the device emulator hosts it
        ...                                     # any process: can.Bus(interface="biartic-hub",
                                                #                      channel="emulated-drives")

Like a CAN bus, it relays every frame from one client to all the others, and to the
sender too only if it asked (python-can's `receive_own_messages`). It never waits for a
client: a client that does not drain loses frames, as a controller's receive FIFO
overruns, and is told so by an error frame (controller, rx overflow) once it has room.
For tests and fault drills it injects what a real bus does to a node: error frames to
every client or one (`inject_error_frame`), and bus-off (`bus_off`: the client gets the
bus-off error frame, then neither sends nor receives frames until `restart`, which
sends it the restarted error frame, as SocketCAN's `restart-ms` would).
Dataflow position: under python-can, between the drivers and the (emulated) drives.
"""

from __future__ import annotations

import contextlib
import enum
import errno
import os
import selectors
import socket
import struct
import threading
from dataclasses import dataclass
from types import TracebackType
from typing import Self

from drivers.can.error_frames import ControllerStatus, ErrorClass, error_data
from drivers.can.hub_protocol import (
    FLAG_ERROR,
    FLAG_HELLO,
    OPTION_RECEIVE_OWN,
    PROTOCOL_VERSION,
    RECORD,
    RECORD_SIZE,
    HubError,
    hub_address,
)

_SEND_FLAGS = socket.MSG_DONTWAIT | socket.MSG_NOSIGNAL
_BATCH = 64
"""Frames read from one client before the others get their turn."""
_PEERCRED = struct.Struct("3i")


class HubState(enum.Enum):
    NEW = "new"
    RUNNING = "running"
    STOPPED = "stopped"


@dataclass(frozen=True, slots=True)
class HubClient:
    """One connected client, as `CanHub.clients` reports it."""

    client_id: int
    pid: int
    receive_own: bool
    bus_off: bool
    dropped: int
    """Frames it lost because it did not drain in time."""


class _Client:
    __slots__ = (
        "bus_off",
        "client_id",
        "dropped",
        "overflow_pending",
        "pid",
        "ready",
        "receive_own",
        "sock",
    )

    def __init__(self, sock: socket.socket, client_id: int, pid: int) -> None:
        self.sock = sock
        self.client_id = client_id
        self.pid = pid
        self.ready = False
        self.receive_own = False
        self.bus_off = False
        self.dropped = 0
        self.overflow_pending = False


class CanHub:
    """The bus of one channel, relaying between the processes of this machine."""

    def __init__(self, channel: str) -> None:
        self.channel = channel
        self._address = hub_address(channel)
        self._state = HubState.NEW
        self._lock = threading.Lock()
        self._changed = threading.Condition(self._lock)
        self._clients: dict[int, _Client] = {}
        self._next_id = 1
        self._stopping = False
        self._failure: BaseException | None = None
        self._thread: threading.Thread | None = None
        self._listener: socket.socket | None = None
        self._wake_r: socket.socket | None = None
        self._wake_w: socket.socket | None = None
        self._selector: selectors.BaseSelector | None = None
        self._rx = bytearray(RECORD_SIZE)
        self._uid = os.getuid()

    @property
    def state(self) -> HubState:
        return self._state

    def start(self) -> Self:
        """Claim the channel's name and relay from now on; HubError if another hub of
        this user has it."""
        if self._state is not HubState.NEW:
            raise HubError(f"hub {self.channel!r} is {self._state.value}: a hub starts once")
        listener = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        try:
            listener.bind(self._address)
        except OSError as error:
            listener.close()
            if error.errno == errno.EADDRINUSE:
                raise HubError(
                    f"a biartic-hub for channel {self.channel!r} already runs on this machine"
                ) from error
            raise HubError(f"hub {self.channel!r}: {error}") from error
        listener.listen(64)
        listener.setblocking(False)
        self._listener = listener
        self._wake_r, self._wake_w = socket.socketpair()
        self._wake_r.setblocking(False)
        self._selector = selectors.DefaultSelector()
        self._selector.register(listener, selectors.EVENT_READ, None)
        self._selector.register(self._wake_r, selectors.EVENT_READ, None)
        self._thread = threading.Thread(
            target=self._run, name=f"biartic-hub {self.channel}", daemon=True
        )
        self._state = HubState.RUNNING
        self._thread.start()
        return self

    def stop(self) -> None:
        """Disconnect every client (their next recv or send raises) and free the name.
        Raises HubError if the relay thread had failed."""
        if self._state is HubState.NEW:
            self._state = HubState.STOPPED
            self._close_sockets()
            return
        if self._state is HubState.STOPPED:
            return
        with self._lock:
            self._stopping = True
        self._wake()
        if self._thread is not None:
            self._thread.join()
        self._state = HubState.STOPPED
        if self._failure is not None:
            raise HubError(f"hub {self.channel!r} failed: {self._failure}") from self._failure

    def __enter__(self) -> Self:
        return self.start()

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.stop()

    # -- what tests and fault drills ask --

    def clients(self) -> tuple[HubClient, ...]:
        """The clients that completed their handshake, oldest first."""
        with self._lock:
            return tuple(
                HubClient(c.client_id, c.pid, c.receive_own, c.bus_off, c.dropped)
                for c in self._clients.values()
                if c.ready
            )

    def wait_for_clients(self, count: int, timeout_s: float) -> bool:
        """Whether `count` clients are connected within `timeout_s`."""
        with self._changed:
            return self._changed.wait_for(
                lambda: sum(c.ready for c in self._clients.values()) >= count, timeout_s
            )

    def inject_error_frame(
        self, error_class: ErrorClass, data: bytes = bytes(8), client_id: int | None = None
    ) -> int:
        """Send an error frame to one client or to all; returns how many it reached."""
        record = RECORD.pack(int(error_class), FLAG_ERROR, 8, data)
        with self._lock:
            self._require_running()
            targets = [self._client(client_id)] if client_id is not None else self._ready()
            return sum(self._deliver(c, record) for c in targets)

    def bus_off(self, client_id: int) -> None:
        """The client's controller goes bus-off: it gets the error frame, then its frames
        go nowhere and nothing reaches it but error frames, until `restart`."""
        record = RECORD.pack(int(ErrorClass.BUS_OFF), FLAG_ERROR, 8, error_data(tx_errors=255))
        with self._lock:
            self._require_running()
            client = self._client(client_id)
            self._deliver(client, record)
            client.bus_off = True

    def restart(self, client_id: int) -> None:
        """The client's controller is error-active again (SocketCAN's restart)."""
        data = error_data(ControllerStatus.ACTIVE)
        record = RECORD.pack(int(ErrorClass.RESTARTED | ErrorClass.CONTROLLER), FLAG_ERROR, 8, data)
        with self._lock:
            self._require_running()
            client = self._client(client_id)
            client.bus_off = False
            self._deliver(client, record)

    # -- the relay thread --

    def _run(self) -> None:
        assert self._selector is not None
        try:
            while True:
                events = self._selector.select()
                with self._lock:
                    if self._stopping:
                        return
                    for key, mask in events:
                        if key.fileobj is self._listener:
                            self._accept()
                        elif key.fileobj is self._wake_r:
                            self._drain_wake()
                        elif key.data.client_id in self._clients:
                            if mask & selectors.EVENT_WRITE:
                                self._report_overflow(key.data)
                            if mask & selectors.EVENT_READ:
                                self._drain(key.data)
        except BaseException as error:  # the hub must not die silently: stop() reports it
            self._failure = error
        finally:
            with self._lock:
                self._close_sockets()
                self._changed.notify_all()

    def _accept(self) -> None:
        assert self._listener is not None
        while True:
            try:
                sock, _ = self._listener.accept()
            except BlockingIOError:
                return
            pid, uid, _gid = _PEERCRED.unpack(
                sock.getsockopt(socket.SOL_SOCKET, socket.SO_PEERCRED, _PEERCRED.size)
            )
            if uid != self._uid:
                sock.close()  # abstract names have no permissions: refuse other users
                continue
            sock.setblocking(False)
            client = _Client(sock, self._next_id, pid)
            self._next_id += 1
            self._clients[client.client_id] = client
            assert self._selector is not None
            self._selector.register(sock, selectors.EVENT_READ, client)

    def _drain(self, client: _Client) -> None:
        rx = self._rx
        for _ in range(_BATCH):
            try:
                size = client.sock.recv_into(rx)
            except BlockingIOError:
                return
            except OSError:
                self._remove(client)
                return
            if size == 0:
                self._remove(client)
                return
            if size != RECORD_SIZE:
                continue  # not ours: nothing a client of this protocol sends
            flags = rx[4]
            if not client.ready:
                self._hello(client, rx)
                if not client.ready:
                    return
            elif flags & FLAG_HELLO or client.bus_off:
                continue
            else:
                self._relay(client, rx)

    def _hello(self, client: _Client, record: bytearray) -> None:
        version, flags, options, _ = RECORD.unpack(record)
        if not flags & FLAG_HELLO or version != PROTOCOL_VERSION:
            self._remove(client)  # another protocol: the client reports the refusal
            return
        client.receive_own = bool(options & OPTION_RECEIVE_OWN)
        data = struct.pack("<HI2x", PROTOCOL_VERSION, client.client_id)
        try:
            client.sock.send(RECORD.pack(client.client_id, FLAG_HELLO, 0, data), _SEND_FLAGS)
        except OSError:
            self._remove(client)
            return
        client.ready = True
        self._changed.notify_all()

    def _relay(self, sender: _Client, record: bytearray) -> None:
        for client in tuple(self._clients.values()):
            if client.ready and not client.bus_off and (client is not sender or sender.receive_own):
                self._deliver(client, record)

    def _deliver(self, client: _Client, record: bytes | bytearray) -> bool:
        """Send without waiting; a full buffer loses the frame, as an overrun FIFO."""
        if client.overflow_pending and not self._report_overflow(client):
            client.dropped += 1
            return False
        try:
            client.sock.send(record, _SEND_FLAGS)
        except BlockingIOError:
            client.dropped += 1
            client.overflow_pending = True
            # the report goes out as soon as the client has drained room for it
            self._watch(client, selectors.EVENT_READ | selectors.EVENT_WRITE)
            return False
        except OSError:
            self._remove(client)
            return False
        return True

    def _report_overflow(self, client: _Client) -> bool:
        """Tell a client that lost frames, once it has room; whether it was told."""
        try:
            client.sock.send(_OVERFLOW, _SEND_FLAGS)
        except BlockingIOError:
            return False
        except OSError:
            self._remove(client)
            return False
        client.overflow_pending = False
        self._watch(client, selectors.EVENT_READ)
        return True

    def _watch(self, client: _Client, events: int) -> None:
        if self._selector is not None and client.client_id in self._clients:
            self._selector.modify(client.sock, events, client)

    def _remove(self, client: _Client) -> None:
        if self._clients.pop(client.client_id, None) is None:
            return
        if self._selector is not None:
            self._selector.unregister(client.sock)
        client.sock.close()
        self._changed.notify_all()

    def _drain_wake(self) -> None:
        assert self._wake_r is not None
        try:
            while self._wake_r.recv(256):
                pass
        except BlockingIOError:
            return

    def _wake(self) -> None:
        # a full pipe means a wake-up is already pending; a closed one, the thread ended
        with contextlib.suppress(OSError):
            if self._wake_w is not None:
                self._wake_w.send(b"\0", socket.MSG_DONTWAIT)

    def _close_sockets(self) -> None:
        for client in self._clients.values():
            client.sock.close()
        self._clients.clear()
        for sock in (self._listener, self._wake_r, self._wake_w):
            if sock is not None:
                sock.close()
        if self._selector is not None:
            self._selector.close()

    def _ready(self) -> list[_Client]:
        return [c for c in self._clients.values() if c.ready]

    def _client(self, client_id: int) -> _Client:
        client = self._clients.get(client_id)
        if client is None or not client.ready:
            known = ", ".join(str(c.client_id) for c in self._ready()) or "none"
            raise HubError(f"hub {self.channel!r}: no client {client_id} (clients: {known})")
        return client

    def _require_running(self) -> None:
        if self._state is not HubState.RUNNING or self._stopping:
            raise HubError(f"hub {self.channel!r} is {self._state.value}, not running")


_OVERFLOW = RECORD.pack(
    int(ErrorClass.CONTROLLER), FLAG_ERROR, 8, error_data(ControllerStatus.RX_OVERFLOW)
)
"""What a client that lost frames gets before its next frame."""
