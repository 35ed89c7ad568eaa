"""The console on a lab network: HTTPS in front of viser, which speaks only plain HTTP.

Beyond loopback the operator PIN must not travel in clear text. viser 1.1.1 has no TLS,
so the console runs viser on 127.0.0.1 (an ephemeral port) and this proxy on the address
and port the operator asked for: an asyncio TLS server with the lab's certificate
(`[console] tls_certificate`, `tls_key`, or `--tls-certificate/--tls-key`) that forwards
the bytes of each connection both ways, the page and its websocket alike. It reads only the
head of each connection's first request, to

- write the browser's address into it (console/client_address.py `CLIENT_HEADER`, with the
  proxy's key), after striking any such header the browser sent itself;
- answer `UNLOCK_PATH` itself: the one-time claim of an unlock token
  (console/unlock_tokens.py) becomes a Secure HttpOnly SameSite=Strict cookie, which the
  browser's next websocket upgrade carries to the console.

viser's server closes every connection after one plain HTTP response, so one request per
connection is all the proxy ever forwards; a websocket upgrade then carries frames only.
`serving(host, tls, insecure_http)` decides how the page is served: on loopback (127.0.0.0/8,
::1, localhost) plain HTTP from viser itself with no set-up, unless a certificate is named
on the command line; beyond loopback through the proxy, with TLS, or in clear text only with
`--insecure-http`; without a certificate it refuses, naming the address and the fix.
Dataflow position: the console process, between the browsers and viser.
"""

from __future__ import annotations

import asyncio
import contextlib
import secrets
import ssl
import threading
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from urllib.parse import parse_qs, urlsplit

from console.client_address import CLIENT_HEADER, PROXY_KEY_HEADER
from contract.bus_files import is_loopback_host

UNLOCK_PATH = "/.biartic/unlock"
"""GET UNLOCK_PATH?claim=CLAIM: the proxy's own answer, the unlock token's cookie."""
COOKIE_PREFIX = "biartic_unlock_"
_HEAD_LIMIT_BYTES = 32 * 1024
_HEAD_TIMEOUT_S = 10.0
_CHUNK_BYTES = 64 * 1024
_START_TIMEOUT_S = 10.0
_PIXEL_GIF = bytes.fromhex(
    "47494638396101000100800000000000ffffff21f90401000000002c00000000010001000002024401003b"
)
"""A transparent 1x1 GIF: the unlock image's body."""
_STRUCK = frozenset({CLIENT_HEADER.lower().encode(), PROXY_KEY_HEADER.lower().encode()})


class ConsoleServingError(ValueError):
    """The console cannot serve its page as asked (the message says why and what to do)."""


@dataclass(frozen=True, slots=True)
class TlsFiles:
    certificate: Path
    key: Path


@dataclass(frozen=True, slots=True)
class Serving:
    """How the page is served: through the proxy or by viser itself, with TLS or not."""

    proxied: bool
    tls: TlsFiles | None

    @property
    def scheme(self) -> str:
        return "https" if self.tls is not None else "http"


def serving(host: str, tls: TlsFiles | None, insecure_http: bool, *, tls_asked: bool) -> Serving:
    """How a console on `host` serves its page; ConsoleServingError if it must not.

    `tls_asked`: the certificate was named on the command line, which asks for HTTPS on
    loopback too (a configured one serves only beyond loopback, where it is needed).
    """
    if is_loopback_host(host):
        return Serving(True, tls) if tls is not None and tls_asked else Serving(False, None)
    if tls is not None:
        return Serving(True, tls)
    if insecure_http:
        return Serving(True, None)
    raise ConsoleServingError(
        f"the console would serve on {host}, beyond loopback, without a TLS certificate: "
        "the operator PIN would cross the network in clear text. Run `biartic lab init DIR` "
        "and start the console with `--config DIR/rig.toml` (its [console] tls_certificate "
        "and tls_key), or pass --tls-certificate and --tls-key, or pass --insecure-http "
        "to accept a clear-text PIN on a network you trust"
    )


def tls_context(files: TlsFiles) -> ssl.SSLContext:
    """The proxy's server context (TLS 1.2 or newer); ConsoleServingError naming the files."""
    context = ssl.create_default_context(ssl.Purpose.CLIENT_AUTH)
    context.minimum_version = ssl.TLSVersion.TLSv1_2
    try:
        context.load_cert_chain(files.certificate, files.key)
    except (OSError, ssl.SSLError) as error:
        raise ConsoleServingError(
            f"cannot load the console's TLS certificate {files.certificate} with key "
            f"{files.key}: {error}"
        ) from None
    return context


def cookie_name(port: int) -> str:
    """The unlock cookie of the console on `port` (a browser shares cookies across ports)."""
    return f"{COOKIE_PREFIX}{port}"


Redeem = Callable[[str], tuple[str, float] | None]
"""A claim -> (token, seconds left), or None: console/unlock_tokens.py UnlockTokens.redeem."""


class ConsoleProxy:
    """Listens on host:port (TLS with `context`), forwards to viser on 127.0.0.1.

    `start()` binds (OSError if the port is taken) and serves from a thread of its own;
    `stop()` closes the listener and every connection.
    """

    def __init__(
        self,
        host: str,
        port: int,
        upstream_port: int,
        context: ssl.SSLContext | None,
        redeem: Redeem,
    ) -> None:
        self.host = host
        self.port = port
        self.upstream_port = upstream_port
        self.key = secrets.token_urlsafe(24)
        """Written with the browser's address: the console believes the address only with it."""
        self._context = context
        self._redeem = redeem
        self._loop = asyncio.new_event_loop()
        self._loop.set_exception_handler(_quiet_handshakes)
        self._thread = threading.Thread(target=self._loop.run_forever, daemon=True, name="proxy")
        self._server: asyncio.Server | None = None
        self._connections: set[asyncio.Task[None]] = set()

    def start(self) -> None:
        self._thread.start()
        try:
            future = asyncio.run_coroutine_threadsafe(self._listen(), self._loop)
            future.result(_START_TIMEOUT_S)
        except BaseException:
            self.stop()
            raise

    async def _listen(self) -> None:
        self._server = await asyncio.start_server(
            self._serve, self.host, self.port, ssl=self._context, limit=_HEAD_LIMIT_BYTES
        )
        sockets = self._server.sockets
        if sockets and self.port == 0:
            self.port = int(sockets[0].getsockname()[1])

    def stop(self) -> None:
        if self._loop.is_closed():
            return
        if self._thread.is_alive():
            future = asyncio.run_coroutine_threadsafe(self._close(), self._loop)
            with contextlib.suppress(Exception):
                future.result(_START_TIMEOUT_S)
            self._loop.call_soon_threadsafe(self._loop.stop)
            self._thread.join(_START_TIMEOUT_S)
        self._loop.close()

    async def _close(self) -> None:
        if self._server is not None:
            self._server.close()
        for task in list(self._connections):
            task.cancel()
        await asyncio.gather(*self._connections, return_exceptions=True)
        if self._server is not None:
            await self._server.wait_closed()

    # one connection ---------------------------------------------------------------------

    async def _serve(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        task = asyncio.current_task()
        if task is not None:
            self._connections.add(task)
        try:
            await self._forward(reader, writer)
        except (ConnectionError, ssl.SSLError, TimeoutError, asyncio.IncompleteReadError):
            pass
        except asyncio.CancelledError:
            # `stop()`: this task is the connection's only, and asyncio's stream server
            # reports a cancelled one as an error, so it ends here as if the peer had left
            pass
        finally:
            if task is not None:
                self._connections.discard(task)
            writer.close()
            with contextlib.suppress(ConnectionError, ssl.SSLError, TimeoutError):
                await writer.wait_closed()

    async def _forward(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        try:
            head = await asyncio.wait_for(reader.readuntil(b"\r\n\r\n"), _HEAD_TIMEOUT_S)
        except asyncio.LimitOverrunError:
            await _respond(writer, "431 Request Header Fields Too Large", [], b"")
            return
        peer = writer.get_extra_info("peername")
        address = str(peer[0]) if isinstance(peer, tuple) and peer else "unknown"
        request = rewrite_head(head, address, self.key)
        if request is None:
            await _respond(writer, "400 Bad Request", [], b"")
            return
        target = urlsplit(head.split(b" ", 2)[1].decode("latin-1"))
        if target.path == UNLOCK_PATH:
            await self._answer_claim(writer, parse_qs(target.query).get("claim", [""])[0])
            return
        up_reader, up_writer = await asyncio.open_connection("127.0.0.1", self.upstream_port)
        try:
            up_writer.write(request)
            await up_writer.drain()
            pipes = [
                asyncio.ensure_future(_pipe(reader, up_writer)),
                asyncio.ensure_future(_pipe(up_reader, writer)),
            ]
            try:
                await asyncio.wait(pipes, return_when=asyncio.FIRST_COMPLETED)
            finally:
                for pipe in pipes:
                    pipe.cancel()
                await asyncio.gather(*pipes, return_exceptions=True)
        finally:
            up_writer.close()
            with contextlib.suppress(ConnectionError):
                await up_writer.wait_closed()

    async def _answer_claim(self, writer: asyncio.StreamWriter, claim: str) -> None:
        redeemed = self._redeem(claim) if claim else None
        if redeemed is None:
            await _respond(writer, "404 Not Found", [], b"")
            return
        token, _ = redeemed
        # no Max-Age: the browser keeps the cookie for its session and the console decides
        # when the token has expired, so an expired one is told apart from an unknown one
        cookie = f"{cookie_name(self.port)}={token}; Path=/; HttpOnly; SameSite=Strict"
        if self._context is not None:
            cookie += "; Secure"
        headers = [("Content-Type", "image/gif"), ("Set-Cookie", cookie)]
        await _respond(writer, "200 OK", headers, _PIXEL_GIF)


def rewrite_head(head: bytes, address: str, key: str) -> bytes | None:
    """A request head with the browser's address (and the proxy's key) written in, any
    such header of the browser's own struck out; None for a head that is not HTTP/1.x."""
    lines = head.split(b"\r\n")
    request_line = lines[0].split(b" ")
    if len(request_line) != 3 or not request_line[2].startswith(b"HTTP/1."):
        return None
    kept = [lines[0]]
    for line in lines[1:]:
        if not line:
            continue
        if line[:1] in (b" ", b"\t"):
            return None  # obsolete line folding: nobody sends it, and it hides headers
        name, sep, _ = line.partition(b":")
        if not sep or name != name.strip():
            return None
        if name.lower() not in _STRUCK:
            kept.append(line)
    kept.append(f"{CLIENT_HEADER}: {address}".encode("latin-1"))
    kept.append(f"{PROXY_KEY_HEADER}: {key}".encode("latin-1"))
    return b"\r\n".join(kept) + b"\r\n\r\n"


async def _pipe(source: asyncio.StreamReader, sink: asyncio.StreamWriter) -> None:
    with contextlib.suppress(ConnectionError, ssl.SSLError):
        while chunk := await source.read(_CHUNK_BYTES):
            sink.write(chunk)
            await sink.drain()


async def _respond(
    writer: asyncio.StreamWriter, status: str, headers: list[tuple[str, str]], body: bytes
) -> None:
    lines = [f"HTTP/1.1 {status}", *(f"{name}: {value}" for name, value in headers)]
    lines += [f"Content-Length: {len(body)}", "Cache-Control: no-store", "Connection: close"]
    writer.write(("\r\n".join(lines) + "\r\n\r\n").encode("latin-1") + body)
    await writer.drain()


def _quiet_handshakes(loop: asyncio.AbstractEventLoop, context: dict[str, object]) -> None:
    """A browser that refuses the lab's certificate ends its handshake: not an error here."""
    if isinstance(context.get("exception"), ssl.SSLError | ConnectionError):
        return
    loop.default_exception_handler(context)
