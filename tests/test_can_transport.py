"""The local CAN transport: python-can buses in several processes on one hub, the
behaviour a driver relies on (no own frames, recv(0) at once, errors it can name), and
the bus states a hub injects. Every channel name is unique to this test process."""

from __future__ import annotations

import errno
import multiprocessing
import os
import select
import socket
import threading
from collections.abc import Iterator
from multiprocessing.queues import Queue

import can
import pytest

from drivers.can.error_frames import ControllerStatus, ErrorClass, error_data
from drivers.can.hub import CanHub, HubState
from drivers.can.hub_bus import HubBus
from drivers.can.hub_protocol import FLAG_HELLO, RECORD, RECORD_SIZE, HubError, hub_address

TIMEOUT_S = 10.0
"""How long any awaited frame may take before a test fails (never reached when it works)."""
EXCHANGES = 200
STOP_ID = 0x7FF


def _channel(name: str) -> str:
    return f"test-{os.getpid()}-{name}"


def _bus(
    channel: str,
    receive_own_messages: bool = False,
    ignore_rx_error_frames: bool = False,
    can_filters: can.typechecking.CanFilters | None = None,
) -> HubBus:
    bus = can.Bus(
        interface="biartic-hub",
        channel=channel,
        receive_own_messages=receive_own_messages,
        ignore_rx_error_frames=ignore_rx_error_frames,
        can_filters=can_filters,
    )
    assert isinstance(bus, HubBus)
    return bus


def _frame(arbitration_id: int, data: bytes = b"") -> can.Message:
    return can.Message(arbitration_id=arbitration_id, data=data, is_extended_id=False)


def _recv(bus: can.BusABC) -> can.Message:
    message = bus.recv(TIMEOUT_S)
    assert message is not None, f"no frame on {bus} in {TIMEOUT_S} s"
    return message


def _state(bus: HubBus) -> can.BusState:
    """The bus state now (a call, so that the type checker does not carry it over)."""
    return bus.state


def _hub_state(hub: CanHub) -> HubState:
    return hub.state


@pytest.fixture
def hub(request: pytest.FixtureRequest) -> Iterator[CanHub]:
    with CanHub(_channel(request.node.name)) as running:
        yield running


# -- two processes through a hub in this one -------------------------------------------------


def _echo(channel: str) -> None:
    """Answer every frame with its id + 0x80 until STOP_ID."""
    with can.Bus(interface="biartic-hub", channel=channel) as bus:
        while True:
            message = bus.recv(TIMEOUT_S)
            if message is None or message.arbitration_id == STOP_ID:
                return
            bus.send(_frame(message.arbitration_id + 0x80, bytes(message.data)))


def _exchange(channel: str, results: Queue[tuple[object, ...]]) -> None:
    """Send EXCHANGES frames one at a time, report what came back, then await bus-off."""
    with can.Bus(interface="biartic-hub", channel=channel) as bus:
        received = []
        for i in range(EXCHANGES):
            bus.send(_frame(0x200 + i % 0x80, i.to_bytes(4, "little")))
            reply = bus.recv(TIMEOUT_S)
            received.append(None if reply is None else (reply.arbitration_id, bytes(reply.data)))
        results.put(("exchanged", received, bus.recv(0) is None))
        error = bus.recv(TIMEOUT_S)
        assert error is not None
        try:
            bus.send(_frame(0x201))
        except can.CanOperationError as refusal:
            refused = str(refusal)
        else:
            refused = ""
        results.put(("bus-off", error.is_error_frame, error.arbitration_id, bus.state, refused))


def test_two_processes_exchange_frames_through_the_hub(hub: CanHub) -> None:
    context = multiprocessing.get_context("spawn")
    results: Queue[tuple[object, ...]] = context.Queue()
    echo = context.Process(target=_echo, args=(hub.channel,))
    echo.start()
    try:
        assert hub.wait_for_clients(1, TIMEOUT_S)
        sender = context.Process(target=_exchange, args=(hub.channel, results))
        sender.start()
        try:
            expected = [(0x280 + i % 0x80, i.to_bytes(4, "little")) for i in range(EXCHANGES)]
            # the echo's answers, in order, and never the sender's own frames
            assert results.get(timeout=TIMEOUT_S * 3) == ("exchanged", expected, True)
            assert sender.pid is not None
            (client,) = [c for c in hub.clients() if c.pid == sender.pid]
            hub.bus_off(client.client_id)
            report = results.get(timeout=TIMEOUT_S)
            assert report[:4] == ("bus-off", True, ErrorClass.BUS_OFF, can.BusState.ERROR)
            assert "bus-off" in str(report[4])
            sender.join(TIMEOUT_S)
            assert sender.exitcode == 0
        finally:
            if sender.is_alive():
                sender.kill()
        with _bus(hub.channel) as stopper:
            stopper.send(_frame(STOP_ID))
        echo.join(TIMEOUT_S)
        assert echo.exitcode == 0
    finally:
        if echo.is_alive():
            echo.kill()


# -- what a driver relies on --------------------------------------------------------------


def test_interface_is_registered(hub: CanHub) -> None:
    assert "biartic-hub" in can.interfaces.VALID_INTERFACES
    assert {"interface": "biartic-hub", "channel": hub.channel} in can.detect_available_configs(
        interfaces=["biartic-hub"]
    )


def test_a_sender_does_not_receive_its_own_frames(hub: CanHub) -> None:
    with _bus(hub.channel) as a, _bus(hub.channel) as b, _bus(hub.channel) as c:
        a.send(_frame(0x181, b"\x37\x02\x00\x10\x00\x00"))
        for receiver in (b, c):
            message = _recv(receiver)
            assert (message.arbitration_id, bytes(message.data)) == (
                0x181,
                b"\x37\x02\x00\x10\x00\x00",
            )
            assert message.is_rx
            assert message.channel == hub.channel
        b.send(_frame(0x182))
        assert _recv(c).arbitration_id == 0x182
        assert _recv(a).arbitration_id == 0x182  # a's own 0x181 never came back before it
        assert a.recv(0) is None


def test_receive_own_messages_when_asked(hub: CanHub) -> None:
    with _bus(hub.channel, receive_own_messages=True) as a, _bus(hub.channel) as b:
        a.send(_frame(0x080))
        assert _recv(a).arbitration_id == 0x080
        assert _recv(b).arbitration_id == 0x080


def test_frame_fields_survive(hub: CanHub) -> None:
    with _bus(hub.channel) as a, _bus(hub.channel) as b:
        sent = [
            can.Message(arbitration_id=0x1ABCDEF0, data=b"\x01\x02", is_extended_id=True),
            can.Message(arbitration_id=0x601, is_remote_frame=True, dlc=8, is_extended_id=False),
            can.Message(arbitration_id=0x080, data=b"", is_extended_id=False),
            can.Message(arbitration_id=0x7FF, data=bytes(range(8)), is_extended_id=False),
        ]
        for message in sent:
            a.send(message)
        for message in sent:
            got = _recv(b)
            assert got.equals(message, timestamp_delta=None, check_channel=False)


def test_timestamps_are_the_monotonic_clock_at_reception(hub: CanHub) -> None:
    import time  # noqa: PLC0415 (the clock under test, read only here)

    with _bus(hub.channel) as a, _bus(hub.channel) as b:
        a.send(_frame(0x100))
        before_s = time.monotonic()
        message = _recv(b)
        assert before_s <= message.timestamp <= time.monotonic()


def test_recv_0_on_an_empty_bus_returns_none(hub: CanHub) -> None:
    with _bus(hub.channel) as a:
        assert a.recv(0) is None
        assert a.recv(0.0) is None


def test_filters_skip_frames_without_ending_recv_0(hub: CanHub) -> None:
    filters: list[can.typechecking.CanFilter] = [{"can_id": 0x200, "can_mask": 0x7FF}]
    with (
        _bus(hub.channel) as a,
        _bus(hub.channel, can_filters=filters) as b,
        _bus(hub.channel) as c,
    ):
        a.send(_frame(0x100))
        a.send(_frame(0x200))
        assert _recv(c).arbitration_id == 0x100
        assert _recv(c).arbitration_id == 0x200  # relayed to b as well, in that order
        got = b.recv(0)
        assert got is not None
        assert got.arbitration_id == 0x200
        assert b.recv(0) is None


def test_no_hub_fails_at_once_naming_the_channel() -> None:
    channel = _channel("nobody-hosts-this")
    with pytest.raises(can.CanInitializationError, match=f"no hub for channel '{channel}'"):
        _bus(channel)


def test_a_hub_gone_makes_recv_and_send_raise() -> None:
    with CanHub(_channel("gone")) as hub:
        a = _bus(hub.channel)
        b = _bus(hub.channel)
    try:
        assert hub.state is HubState.STOPPED
        with pytest.raises(can.CanOperationError, match=r"the hub of channel .* is gone"):
            a.recv(TIMEOUT_S)
        with pytest.raises(can.CanOperationError, match=r"the hub of channel .* is gone"):
            b.send(_frame(0x100))
    finally:
        a.shutdown()
        b.shutdown()


def _hub_that_never_reads(listener: socket.socket, accepted: list[socket.socket]) -> None:
    """Accept one client and answer its HELLO, then read nothing more."""
    connection, _ = listener.accept()
    accepted.append(connection)
    hello = connection.recv(RECORD_SIZE)
    assert hello[4] & FLAG_HELLO
    connection.send(RECORD.pack(7, FLAG_HELLO, 0, bytes(8)))


def _send_until_refused(bus: HubBus) -> can.CanOperationError:
    for _ in range(1_000_000):
        try:
            bus.send(_frame(0x201, b"\x0f\x00\x00\x00"))
        except can.CanOperationError as refusal:
            return refusal
    raise AssertionError("a million frames and the buffer never filled")


def test_a_full_buffer_raises_at_once() -> None:
    channel = _channel("stuck")
    listener = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
    listener.bind(hub_address(channel))
    listener.listen(1)
    accepted: list[socket.socket] = []
    thread = threading.Thread(target=_hub_that_never_reads, args=(listener, accepted))
    thread.start()
    try:
        with _bus(channel) as bus:
            thread.join(TIMEOUT_S)
            refusal = _send_until_refused(bus)
            assert "transmit buffer full" in str(refusal)
            assert refusal.error_code == errno.ENOBUFS
    finally:
        thread.join(TIMEOUT_S)
        for connection in accepted:
            connection.close()
        listener.close()


def _send_when_room(bus: HubBus, message: can.Message) -> None:
    """Send, awaiting room in the socket when the hub has not caught up yet."""
    while True:
        try:
            bus.send(message)
        except can.CanOperationError:
            assert select.select([], [bus.fileno()], [], TIMEOUT_S)[1]
        else:
            return


def test_a_client_that_does_not_drain_loses_frames_and_is_told(hub: CanHub) -> None:
    with _bus(hub.channel) as a, _bus(hub.channel) as slow:
        sent = 0
        while not any(c.dropped for c in hub.clients()):
            _send_when_room(a, _frame(0x300, sent.to_bytes(4, "little")))
            sent += 1
        before = 0
        while not (message := _recv(slow)).is_error_frame:  # reported once there is room
            assert message.arbitration_id == 0x300
            before += 1
        assert 0 < before < sent
        assert message.arbitration_id == ErrorClass.CONTROLLER
        assert message.data[1] & ControllerStatus.RX_OVERFLOW
        _send_when_room(a, _frame(0x301))
        while (message := _recv(slow)).arbitration_id != 0x301:  # a's backlog, then 0x301
            assert message.arbitration_id == 0x300


# -- bus states the hub injects -------------------------------------------------------------


def test_error_frames_reach_every_client(hub: CanHub) -> None:
    with _bus(hub.channel) as a, _bus(hub.channel) as b:
        passive = error_data(ControllerStatus.RX_PASSIVE | ControllerStatus.TX_PASSIVE, 128, 130)
        assert hub.inject_error_frame(ErrorClass.CONTROLLER | ErrorClass.COUNTERS, passive) == 2
        for bus in (a, b):
            message = _recv(bus)
            assert message.is_error_frame
            assert message.arbitration_id == ErrorClass.CONTROLLER | ErrorClass.COUNTERS
            assert bytes(message.data) == b"\x00\x30\x00\x00\x00\x00\x80\x82"
            assert bus.state is can.BusState.PASSIVE
        active = error_data(ControllerStatus.ACTIVE)
        assert hub.inject_error_frame(ErrorClass.CONTROLLER, active, client_id=a.client_id) == 1
        assert _recv(a).is_error_frame
        assert _state(a) is can.BusState.ACTIVE
        assert b.recv(0) is None
        assert _state(b) is can.BusState.PASSIVE


def test_ignored_error_frames_still_move_the_state(hub: CanHub) -> None:
    with _bus(hub.channel, ignore_rx_error_frames=True) as a:
        hub.bus_off(a.client_id)  # its error frame is in a's socket when this returns
        assert a.recv(0) is None
        assert a.state is can.BusState.ERROR
        with pytest.raises(can.CanOperationError, match="bus-off"):
            a.send(_frame(0x100))


def test_bus_off_isolates_one_client_until_restart(hub: CanHub) -> None:
    with _bus(hub.channel) as a, _bus(hub.channel) as b, _bus(hub.channel) as witness:
        hub.bus_off(b.client_id)
        error = _recv(b)
        assert error.is_error_frame
        assert error.arbitration_id == ErrorClass.BUS_OFF
        assert b.state is can.BusState.ERROR
        with pytest.raises(can.CanOperationError, match="bus-off") as refusal:
            b.send(_frame(0x100))
        assert refusal.value.error_code == errno.ENETDOWN
        a.send(_frame(0x101))
        assert _recv(witness).arbitration_id == 0x101  # relayed, and not to b
        assert [c.bus_off for c in hub.clients()] == [False, True, False]
        hub.restart(b.client_id)
        restarted = _recv(b)
        assert restarted.is_error_frame
        assert restarted.arbitration_id & ErrorClass.RESTARTED
        assert _state(b) is can.BusState.ACTIVE
        a.send(_frame(0x102))
        assert _recv(b).arbitration_id == 0x102
        b.send(_frame(0x103))
        assert _recv(a).arbitration_id == 0x103


# -- the hub's lifecycle ----------------------------------------------------------------------


def test_one_hub_per_channel_and_an_explicit_lifecycle() -> None:
    hub = CanHub(_channel("lifecycle"))
    assert hub.state is HubState.NEW
    with pytest.raises(HubError, match="not running"):
        hub.inject_error_frame(ErrorClass.BUS_ERROR)
    with hub:
        assert _hub_state(hub) is HubState.RUNNING
        with pytest.raises(HubError, match="already runs"):
            CanHub(hub.channel).start()
        with pytest.raises(HubError, match="starts once"):
            hub.start()
        with pytest.raises(HubError, match="no client 99"):
            hub.bus_off(99)
    assert _hub_state(hub) is HubState.STOPPED
    hub.stop()
    with CanHub(hub.channel) as again, _bus(again.channel) as bus:  # the name is free
        assert bus.recv(0) is None
