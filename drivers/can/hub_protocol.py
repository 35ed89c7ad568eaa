"""What the local CAN hub and its clients say to each other (docs/can-transport.md).

One channel is one Linux abstract-namespace Unix socket, `@biartic-hub/<uid>/<channel>`:
no file to clean up, nothing that can leave the machine (abstract names exist only in
the kernel of this machine's network namespace), and only processes of the same user
are served (the hub checks SO_PEERCRED; abstract names have no file permissions).
SOCK_SEQPACKET keeps each frame one record, so a full buffer refuses a whole frame and
never half of one. Every record is RECORD_SIZE bytes:

    arbitration id u32 | flags u8 | dlc u8 | 2 bytes padding | 8 data bytes

A connection opens with a HELLO each way: the client's names the protocol version and
its options, the hub's answers with the client's id once the hub relays to it, so a
client that has connected misses no frame sent after. Receivers stamp frames with
`time.monotonic()` at reception; no sender time is carried.
Dataflow position: under python-can, between the drivers and the drives.
"""

from __future__ import annotations

import os
import struct

PROTOCOL_VERSION = 1
RECORD = struct.Struct("<IBB2x8s")
RECORD_SIZE = RECORD.size

FLAG_EXTENDED = 0x01
FLAG_REMOTE = 0x02
FLAG_ERROR = 0x04
FLAG_HELLO = 0x80
"""A control record of the handshake, never relayed."""

OPTION_RECEIVE_OWN = 0x01
"""In the client's HELLO (its dlc byte): the hub returns the client's own frames to it."""

_MAX_ADDRESS_BYTES = 107
"""sun_path is 108 bytes; an abstract name is its leading NUL and up to 107 more."""


def hub_address(channel: str) -> bytes:
    """The abstract socket name of a channel for this user."""
    if not channel or "\0" in channel:
        raise ValueError(f"a hub channel is a non-empty name without NUL, not {channel!r}")
    name = f"biartic-hub/{os.getuid()}/{channel}".encode()
    if len(name) > _MAX_ADDRESS_BYTES:
        raise ValueError(f"hub channel name {channel!r} is too long for a socket name")
    return b"\0" + name


def channel_of_address(address: str) -> str | None:
    """The channel of an abstract socket name of this user's hubs, as /proc/net/unix
    lists it (`@biartic-hub/1000/emulated-drives`), else None."""
    prefix = f"@biartic-hub/{os.getuid()}/"
    return address[len(prefix) :] if address.startswith(prefix) else None


class HubError(RuntimeError):
    """The hub cannot do what was asked: its channel is taken, it is not running."""
