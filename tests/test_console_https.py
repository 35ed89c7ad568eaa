"""The console on a lab network: HTTPS through its proxy, the client's address, the PIN's
attempt limit and the unlock token, with a throwaway certificate authority.

How the page is served (loopback plain, beyond loopback HTTPS or a clear refusal), the
request head the proxy hands viser, the `[console]` fields of a rig config, the client's
address as read from viser's private connection table (it fails if viser changes it), and a
real console over HTTPS in headless Chromium (Debian's `chromium`, Playwright): wrong PINs
are slowed, each one is a SecurityEvent a real Zenoh subscriber receives, the right PIN
unlocks, a reload keeps the controls with the token's cookie, an expired token shows the
PIN box again. The console's clock is the test's, so no test waits out a delay.
"""

from __future__ import annotations

import shutil
import socket
import ssl
import subprocess
import sys
import threading
import urllib.error
import urllib.request
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import msgspec
import pytest
import viser
import zenoh

from console.app import Console, ConsoleOptions
from console.client_address import CLIENT_HEADER, PROXY_KEY_HEADER, ClientRequest, client_request
from console.console_config import ConsoleConfigError, load_console_config
from console.https_proxy import (
    UNLOCK_PATH,
    ConsoleProxy,
    ConsoleServingError,
    TlsFiles,
    cookie_name,
    rewrite_head,
    serving,
    tls_context,
)
from console.unlock_tokens import DEFAULT_LIFETIME_S, UnlockTokens
from contract.access import SecurityEvent
from contract.bus import RigKeys, zenoh_config
from contract.bus_files import is_loopback_host
from tests.bus_helpers import free_port
from tests.process_helpers import wait_until
from tests.tls_certificates import CertificateFiles, write_certificates

PIN = "4321"
RIG = "lan"
TOKEN_LIFETIME_S = 3600.0


@pytest.fixture(scope="module")
def certificates(tmp_path_factory: pytest.TempPathFactory) -> CertificateFiles:
    return write_certificates(tmp_path_factory.mktemp("tls"))


def _tls(certificates: CertificateFiles) -> TlsFiles:
    return TlsFiles(certificates.certificate, certificates.key)


# how the page is served --------------------------------------------------------------


@pytest.mark.parametrize(
    ("host", "loopback"),
    [
        ("127.0.0.1", True),
        ("127.0.0.2", True),
        ("127.255.0.9", True),
        ("::1", True),
        ("[::1]", True),
        ("localhost", True),
        ("0.0.0.0", False),
        ("10.0.0.5", False),
        ("192.168.1.20", False),
        ("fe80::1", False),
        ("lab-pc.local", False),
    ],
)
def test_loopback_is_127_0_0_0_8_and_the_ipv6_loopback(host: str, loopback: bool) -> None:
    assert is_loopback_host(host) is loopback


def test_loopback_stays_plain_http_without_set_up(certificates: CertificateFiles) -> None:
    tls = _tls(certificates)
    assert serving("127.0.0.1", None, False, tls_asked=False).proxied is False
    # a rig config's certificate serves beyond loopback only: `biartic up --config` stays http
    assert serving("127.0.0.1", tls, False, tls_asked=False).scheme == "http"
    asked = serving("127.0.0.2", tls, False, tls_asked=True)  # named on the command line
    assert (asked.proxied, asked.scheme) == (True, "https")


def test_beyond_loopback_the_page_is_https_or_refused(certificates: CertificateFiles) -> None:
    lab = serving("10.0.0.5", _tls(certificates), False, tls_asked=False)
    assert (lab.proxied, lab.scheme) == (True, "https")
    insecure = serving("10.0.0.5", None, True, tls_asked=False)
    assert (insecure.proxied, insecure.scheme) == (True, "http")
    with pytest.raises(ConsoleServingError) as refused:
        serving("10.0.0.5", None, False, tls_asked=False)
    message = str(refused.value)
    for part in ("10.0.0.5", "clear text", "biartic lab init", "--insecure-http"):
        assert part in message


def test_beyond_loopback_without_a_certificate_the_console_does_not_start() -> None:
    argv = [
        sys.executable, "-m", "biartic", "console", "--host", "10.1.2.3",
        "--operator-pin", PIN, "--connect", f"tcp/127.0.0.1:{free_port()}",
    ]  # fmt: skip
    done = subprocess.run(argv, capture_output=True, text=True, timeout=60, check=False)
    assert done.returncode == 2
    assert "biartic console: error: the console would serve on 10.1.2.3" in done.stderr
    assert "biartic lab init" in done.stderr
    assert "--insecure-http" in done.stderr


def test_half_a_certificate_pair_is_refused(certificates: CertificateFiles) -> None:
    argv = [
        sys.executable, "-m", "biartic", "console",
        "--tls-certificate", str(certificates.certificate),
    ]  # fmt: skip
    done = subprocess.run(argv, capture_output=True, text=True, timeout=60, check=False)
    assert done.returncode == 2
    assert "--tls-certificate and --tls-key go together" in done.stderr


def test_a_certificate_that_does_not_load_names_its_files(
    certificates: CertificateFiles, tmp_path: Path
) -> None:
    wrong_key = tmp_path / "other.key"
    wrong_key.write_text("not a key\n")
    with pytest.raises(ConsoleServingError, match=r"other\.key"):
        tls_context(TlsFiles(certificates.certificate, wrong_key))


# the request head --------------------------------------------------------------------


def test_the_proxy_strikes_a_forged_address_and_writes_the_peers() -> None:
    head = (
        b"GET / HTTP/1.1\r\nHost: lab:8443\r\nx-biartic-client-address: 10.9.9.9\r\n"
        b"X-BIARTIC-PROXY-KEY: guessed\r\nUpgrade: websocket\r\n\r\n"
    )
    rewritten = rewrite_head(head, "10.0.0.7", "the-key")
    assert rewritten is not None
    lines = rewritten.decode().split("\r\n")
    assert lines[0] == "GET / HTTP/1.1"
    assert "Host: lab:8443" in lines
    assert "Upgrade: websocket" in lines
    assert f"{CLIENT_HEADER}: 10.0.0.7" in lines
    assert f"{PROXY_KEY_HEADER}: the-key" in lines
    assert "10.9.9.9" not in rewritten.decode()
    assert "guessed" not in rewritten.decode()
    assert rewritten.endswith(b"\r\n\r\n")


@pytest.mark.parametrize(
    "head",
    [
        b"GET /\r\n\r\n",
        b"GET / SPDY/3\r\nHost: x\r\n\r\n",
        b"GET / HTTP/1.1\r\nHost: x\r\n X-Biartic-Client-Address: 10.9.9.9\r\n\r\n",
        b"GET / HTTP/1.1\r\nX-Biartic-Client-Address : 10.9.9.9\r\n\r\n",
        b"GET / HTTP/1.1\r\nno colon here\r\n\r\n",
    ],
)
def test_a_head_that_could_hide_a_header_is_refused(head: bytes) -> None:
    assert rewrite_head(head, "10.0.0.7", "k") is None


# the rig config ----------------------------------------------------------------------


def test_the_config_names_the_certificate_relative_to_itself(
    certificates: CertificateFiles,
) -> None:
    directory = certificates.certificate.parent
    path = directory / "rig.toml"
    path.write_text(
        '[rig]\nname = "lab-a"\n[console]\noperator_pin = "4711"\n'
        'tls_certificate = "console.pem"\ntls_key = "console.key"\n'
        "unlock_token_lifetime_s = 600\n"
    )
    config = load_console_config(path)
    assert config.tls_certificate == certificates.certificate.resolve()
    assert config.tls_key == certificates.key.resolve()
    assert config.unlock_token_lifetime_s == 600.0
    path.write_text("[console]\n")
    assert load_console_config(path).unlock_token_lifetime_s == DEFAULT_LIFETIME_S == 43200.0


@pytest.mark.parametrize(
    ("section", "field", "problem"),
    [
        ('tls_certificate = "console.pem"', "console.tls_key", "is needed with"),
        ('tls_key = "console.key"', "console.tls_certificate", "is needed with"),
        ('tls_certificate = "gone.pem"\ntls_key = "console.key"', "tls_certificate", "not a file"),
        ("tls_key = 3", "console.tls_key", "must be a file name"),
        ("unlock_token_lifetime_s = 0", "unlock_token_lifetime_s", "positive, finite"),
        ("unlock_token_lifetime_s = inf", "unlock_token_lifetime_s", "positive, finite"),
        ('unlock_token_lifetime_s = "12h"', "unlock_token_lifetime_s", "positive, finite"),
        ("tls_cert = 1", "console.tls_cert", "unknown field"),
    ],
)
def test_a_bad_console_field_is_named(
    certificates: CertificateFiles, section: str, field: str, problem: str
) -> None:
    path = certificates.certificate.parent / "bad.toml"
    path.write_text(f"[console]\n{section}\n")
    with pytest.raises(ConsoleConfigError, match=f"bad.toml: .*{field}: .*{problem}"):
        load_console_config(path)


# the client's address, from viser's private connection table --------------------------


@dataclass
class Proxied:
    """A bare viser server behind the console's TLS proxy on 127.0.0.2."""

    server: viser.ViserServer
    proxy: ConsoleProxy
    tokens: UnlockTokens
    client_context: ssl.SSLContext
    seen: list[ClientRequest] = field(default_factory=list)
    arrived: threading.Event = field(default_factory=threading.Event)


@pytest.fixture
def proxied(certificates: CertificateFiles) -> Iterator[Proxied]:
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    tokens = UnlockTokens()
    proxy = ConsoleProxy(
        "127.0.0.2", 0, server.get_port(), tls_context(_tls(certificates)), tokens.redeem
    )
    proxy.start()
    client_context = ssl.create_default_context(cafile=str(certificates.ca))
    bench = Proxied(server, proxy, tokens, client_context)

    @server.on_client_connect
    def _(client: viser.ClientHandle) -> None:
        bench.seen.append(client_request(server, client.client_id, proxy.key))
        bench.arrived.set()

    try:
        yield bench
    finally:
        proxy.stop()
        server.stop()


def _camera() -> bytes:
    """viser counts a client as connected at its first camera message, as a page sends."""
    return msgspec.msgpack.encode({
        "type": "ViewerCameraMessage", "wxyz": (1.0, 0.0, 0.0, 0.0),
        "position": (0.0, -3.0, 1.0), "fov": 1.0, "near": 0.01, "far": 100.0,
        "image_height": 900, "image_width": 1400, "look_at": (0.0, 0.0, 0.5),
        "up_direction": (0.0, 0.0, 1.0),
    })  # fmt: skip


def _websocket(
    uri: str, source: str, headers: dict[str, str], context: ssl.SSLContext | None
) -> None:
    """Connect from `source` (a loopback address of its own), send the camera, close."""
    from websockets.sync.client import connect  # noqa: PLC0415
    from websockets.typing import Subprotocol  # noqa: PLC0415

    host, port = uri.split("//")[1].rsplit(":", 1)
    sock = socket.create_connection((host, int(port)), timeout=10.0, source_address=(source, 0))
    protocol = Subprotocol(f"viser-v{viser.__version__}")
    with connect(
        uri,
        sock=sock,
        ssl=context,
        server_hostname=host if context is not None else None,
        subprotocols=[protocol],
        additional_headers=headers,
        proxy=None,
        max_size=None,
    ) as websocket:
        websocket.send(_camera())


def test_behind_the_proxy_the_address_is_the_browsers_not_a_forged_one(
    proxied: Proxied,
) -> None:
    forged = {CLIENT_HEADER: "10.9.9.9", PROXY_KEY_HEADER: "guessed", "Cookie": "a=1; b=two"}
    _websocket(f"wss://127.0.0.2:{proxied.proxy.port}", "127.0.0.3", forged, proxied.client_context)
    assert proxied.arrived.wait(30.0)
    assert proxied.seen == [ClientRequest("127.0.0.3", {"a": "1", "b": "two"})]


def test_without_the_proxys_key_the_address_is_the_websockets_peer(proxied: Proxied) -> None:
    """A local process at viser's own port cannot claim another address (nor can a viser
    that stopped keeping its connections where client_address.py looks: this fails)."""
    forged = {CLIENT_HEADER: "10.9.9.9", PROXY_KEY_HEADER: "guessed"}
    _websocket(f"ws://127.0.0.1:{proxied.server.get_port()}", "127.0.0.4", forged, None)
    assert proxied.arrived.wait(30.0)
    assert proxied.seen == [ClientRequest("127.0.0.4", {})]


def test_the_proxy_turns_a_claim_into_a_secure_http_only_cookie_once(proxied: Proxied) -> None:
    page_url = f"https://127.0.0.2:{proxied.proxy.port}"
    url = f"{page_url}{UNLOCK_PATH}?claim="
    claim = proxied.tokens.issue()
    with urllib.request.urlopen(url + claim, context=proxied.client_context) as answer:
        cookie = answer.headers["Set-Cookie"]
        assert answer.headers["Content-Type"] == "image/gif"
    name, _, rest = cookie.partition("=")
    token, *attributes = rest.split("; ")
    assert name == cookie_name(proxied.proxy.port)
    assert proxied.tokens.check(token) == "valid"
    assert {"Path=/", "HttpOnly", "SameSite=Strict", "Secure"} <= set(attributes)
    with pytest.raises(urllib.error.HTTPError, match="404"):
        urllib.request.urlopen(url + claim, context=proxied.client_context)
    # the page itself comes through the proxy, from viser
    with urllib.request.urlopen(page_url, context=proxied.client_context) as page:
        assert b"<title>Viser</title>" in page.read()


# a real console over HTTPS, in headless Chromium -------------------------------------


class Clock:
    """The console's monotonic clock, moved by the test."""

    def __init__(self) -> None:
        self.now_s = 1000.0
        self._lock = threading.Lock()

    def __call__(self) -> float:
        with self._lock:
            return self.now_s

    def advance(self, seconds: float) -> None:
        with self._lock:
            self.now_s += seconds


@dataclass
class Lan:
    console: Console
    clock: Clock
    events: list[SecurityEvent]
    lock: threading.Lock

    def security(self) -> list[SecurityEvent]:
        with self.lock:
            return list(self.events)


@pytest.fixture
def lan(certificates: CertificateFiles) -> Iterator[Lan]:
    """A console with a PIN over HTTPS on 127.0.0.2, connected to the test's Zenoh peer,
    whose subscriber takes every SecurityEvent the console publishes."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    session = zenoh.open(zenoh_config(listen=[endpoint]))
    events: list[SecurityEvent] = []
    lock = threading.Lock()

    def on_security(sample: zenoh.Sample) -> None:
        event = msgspec.json.decode(sample.payload.to_bytes(), type=SecurityEvent)
        with lock:
            events.append(event)

    subscriber = session.declare_subscriber(RigKeys(RIG).security, on_security)
    clock = Clock()
    options = ConsoleOptions(
        rig=RIG, connect=(endpoint,), host="127.0.0.2", port=0, operator_pin=PIN,
        tls=_tls(certificates), tls_asked=True, unlock_token_lifetime_s=TOKEN_LIFETIME_S,
    )  # fmt: skip
    console = Console(options, clock)
    runner = threading.Thread(target=console.run, daemon=True)
    runner.start()
    try:
        yield Lan(console, clock, events, lock)
    finally:
        console.stop()
        runner.join(10.0)
        console.close()
        subscriber.undeclare()  # type: ignore[no-untyped-call]
        session.close()  # type: ignore[no-untyped-call]


CHROMIUM = shutil.which("chromium")


@pytest.mark.slow
@pytest.mark.timeout(300)  # three page loads in software-rendered Chromium, on a busy machine
@pytest.mark.skipif(CHROMIUM is None, reason="no chromium on PATH (.ci/run installs it)")
def test_a_browser_over_https_is_slowed_unlocked_and_kept_unlocked_for_the_tokens_life(
    lan: Lan,
) -> None:
    from playwright.sync_api import Page, sync_playwright  # noqa: PLC0415

    url = lan.console.url
    assert url.startswith("https://127.0.0.2:")

    def try_pin(page: Page, pin: str) -> None:
        row = page.locator("label", has_text="Operator PIN").first.locator("xpath=ancestor::div[2]")
        row.locator("input:not([type=hidden])").first.fill(pin)
        page.get_by_role("button", name="Unlock controls").click()

    def estop(page: Page) -> int:
        return page.get_by_role("button", name="E-STOP", exact=True).count()

    def kinds() -> list[str]:
        return [event.kind for event in lan.security()]

    with sync_playwright() as playwright:
        browser = playwright.chromium.launch(
            executable_path=CHROMIUM, args=["--no-sandbox", "--use-gl=swiftshader"]
        )
        context = browser.new_context(
            ignore_https_errors=True, viewport={"width": 1400, "height": 900}
        )
        page = context.new_page()
        page.goto(url)
        page.get_by_text("Operator PIN").first.wait_for(timeout=60_000)
        assert estop(page) == 0
        try_pin(page, "0000")  # a typo: no wait
        wait_until(lambda: kinds() == ["wrong_pin"], what="the first wrong_pin event")
        try_pin(page, "1111")  # the second in a row: 1 s
        wait_until(lambda: kinds() == ["wrong_pin"] * 2, what="the second wrong_pin event")
        try_pin(page, PIN)  # the right PIN, but the second is not over on the console's clock
        page.get_by_text("Wait 1 s").first.wait_for(timeout=10_000)
        wait_until(lambda: len(kinds()) == 3, what="the pin_slowed event")
        assert estop(page) == 0
        first, second, slowed = lan.security()
        source = f"console/{lan.console.options.console_id}"
        assert all(event.source == source for event in lan.security())
        assert first.client.startswith("127.")  # the browser's address, through the proxy
        assert (first.failures, first.retry_after_s) == (1, 0.0)
        assert (second.kind, second.failures, second.retry_after_s) == ("wrong_pin", 2, 1.0)
        assert (slowed.kind, slowed.failures, slowed.retry_after_s) == ("pin_slowed", 2, 1.0)

        lan.clock.advance(1.0)
        try_pin(page, PIN)
        page.get_by_role("button", name="E-STOP", exact=True).wait_for(timeout=10_000)
        wait_until(lambda: kinds()[3:] == ["unlocked"], what="the unlocked event")
        cookie = cookie_name(int(url.rsplit(":", 1)[1]))
        wait_until(
            lambda: any(c.get("name") == cookie for c in context.cookies()),
            what="the unlock cookie",
        )
        (jar,) = [c for c in context.cookies() if c.get("name") == cookie]
        assert (jar.get("httpOnly"), jar.get("secure"), jar.get("sameSite")) == (
            True,
            True,
            "Strict",
        )

        page.reload()  # within the token's life: unlocked at once, no PIN box
        page.get_by_role("button", name="E-STOP", exact=True).wait_for(timeout=60_000)
        assert page.get_by_text("Operator PIN").count() == 0
        wait_until(lambda: len(kinds()) == 5, what="the token's unlocked event")
        assert lan.security()[4].kind == "unlocked"
        assert "token" in lan.security()[4].detail

        stranger = context.browser
        assert stranger is not None
        other = stranger.new_context(ignore_https_errors=True).new_page()  # no cookie
        other.goto(url)
        other.get_by_text("Operator PIN").first.wait_for(timeout=60_000)
        assert estop(other) == 0

        lan.clock.advance(TOKEN_LIFETIME_S)
        page.reload()  # the token has expired: the PIN box again, and an event says so
        page.get_by_text("Operator PIN").first.wait_for(timeout=60_000)
        page.get_by_text("Unlock expired").first.wait_for(timeout=10_000)
        assert estop(page) == 0
        wait_until(lambda: kinds()[-1:] == ["token_expired"], what="the token_expired event")
        assert len(kinds()) == 6
        browser.close()


def test_up_passes_the_certificate_to_its_console(certificates: CertificateFiles) -> None:
    from biartic.cli import build_parser  # noqa: PLC0415
    from biartic.commands.up import children  # noqa: PLC0415

    flags = ["--tls-certificate", str(certificates.certificate), "--tls-key", str(certificates.key)]
    args = build_parser("up").parse_args(["up", *flags])
    (console,) = [argv for name, argv in children(args) if name == "console"]
    assert console[console.index("--tls-certificate") + 1] == str(certificates.certificate)
    assert console[console.index("--tls-key") + 1] == str(certificates.key)
