"""Who a browser is: its address and its cookies, read from viser's websocket connection.

viser 1.1.1 tells a callback the client's id, not its address. Its websocket server keeps
each client's `websockets` `ServerConnection` in `_live_connections[client_id]` (a private
attribute; tests/test_console_https.py fails if viser changes it), which has the peer's
`remote_address` and the upgrade request's headers.

Behind the console's HTTPS proxy (console/https_proxy.py) every connection comes from the
proxy on 127.0.0.1, so the proxy writes the browser's address into `CLIENT_HEADER`, with the
proxy's own random key in `PROXY_KEY_HEADER`; it strips both from the browser's request
first. The header is believed only with the key: a local process that connects to viser's
port directly and writes the header itself is taken for what it is, a loopback client.
Without the proxy the address is the websocket's peer address.
Dataflow position: the console's operator unlock, between viser and console/unlock.py.
"""

from __future__ import annotations

import hmac
from dataclasses import dataclass, field

import viser

CLIENT_HEADER = "X-Biartic-Client-Address"
PROXY_KEY_HEADER = "X-Biartic-Proxy-Key"
UNKNOWN_ADDRESS = "unknown"
"""A client whose connection viser no longer holds (it left), or gave no peer address."""


class ViserInternalsError(RuntimeError):
    """viser no longer keeps its clients' websocket connections where this module looks."""


@dataclass(frozen=True, slots=True)
class ClientRequest:
    """What the console knows of one browser from its websocket upgrade request."""

    address: str
    cookies: dict[str, str] = field(default_factory=dict)


def client_request(
    server: viser.ViserServer, client_id: int, proxy_key: str | None
) -> ClientRequest:
    """The browser's address and cookies; `proxy_key`: the console's proxy's, if it has one.

    ViserInternalsError if viser changed where it keeps connections; a client that has
    already gone is UNKNOWN_ADDRESS without cookies.
    """
    try:
        connections = server._websock_server._live_connections
    except AttributeError as error:
        raise ViserInternalsError(
            f"viser {viser.__version__} keeps no _websock_server._live_connections: "
            "console/client_address.py must learn where it keeps its clients' websockets"
        ) from error
    connection = connections.get(client_id)
    if connection is None:
        return ClientRequest(UNKNOWN_ADDRESS)
    request = connection.request
    headers = request.headers if request is not None else None
    address = _peer(connection.remote_address)
    cookies: dict[str, str] = {}
    if headers is not None:
        key = headers.get(PROXY_KEY_HEADER)
        forwarded = headers.get(CLIENT_HEADER)
        if (
            proxy_key is not None
            and key is not None
            and forwarded
            and hmac.compare_digest(key.encode(), proxy_key.encode())
        ):
            address = forwarded
        for line in headers.get_all("Cookie"):
            cookies.update(parse_cookies(line))
    return ClientRequest(address, cookies)


def _peer(remote: object) -> str:
    """The host of a socket's peer address (IPv4 pair or IPv6 quadruple)."""
    if isinstance(remote, tuple) and remote and isinstance(remote[0], str):
        return remote[0]
    return UNKNOWN_ADDRESS


def parse_cookies(header: str) -> dict[str, str]:
    """A Cookie header's name=value pairs; malformed pieces are skipped."""
    cookies: dict[str, str] = {}
    for piece in header.split(";"):
        name, sep, value = piece.strip().partition("=")
        if sep and name:
            cookies[name] = value.strip().strip('"')
    return cookies
