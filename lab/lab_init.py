"""`biartic lab init DIR`: a lab's certificates and configurations in one command.

    DIR/ca.pem                the lab's certificate authority (give it to every machine)
    DIR/private/ca.key        its key: keep it off the lab network (it makes new members)
    DIR/router.toml           `biartic router --config DIR/router.toml`
    DIR/rig.toml, rig.json5   the rig's server: `biartic up --config DIR/rig.toml`
    DIR/operator.json5        an operator's Zenoh client configuration (console, scripts)
    DIR/observer.json5        an observer's: may subscribe and press E-STOP, nothing else
    DIR/console.pem           the console's HTTPS certificate, and private/console.key

The `.json5` files are plain Zenoh configurations with their certificate and key inlined
(base64), so each is one file to copy to one machine and any Zenoh client opens it with
`zenoh.Config.from_file`; they hold a private key and are written readable by their owner
only. Certificates name the router's (and console's) address, which clients verify.
"""

from __future__ import annotations

import base64
import json
import secrets
from dataclasses import dataclass
from pathlib import Path

from contract.bus import (
    DEFAULT_ENDPOINT,
    LINK_KEEP_ALIVES_PER_LEASE,
    LINK_LEASE_MS,
    check_rig_name,
    link_resilience_json,
)
from lab.certificates import Authority, Issued, authority_pem, issue, new_authority, write_private

DEFAULT_ROUTER_PORT = 7447
LAB_DEADMAN_TIMEOUT_S = 2.0
"""The rig file's deadman (docs/lab-network.md): off by default on one machine, where the
console runs beside the server, but on a lab network a lost operator's link must stop
the rig, and with the lab's 2 s lease (contract.bus.LINK_LEASE_MS) that is noticed within
the same 2 s."""
OPERATOR = "operator"
OBSERVER = "observer"


class LabInitError(ValueError):
    pass


@dataclass(frozen=True, slots=True)
class LabPlan:
    directory: Path
    router_addresses: tuple[str, ...]
    """Where the lab's machines reach the router (one per network it is on): its
    certificate names them all, and clients try them in this order."""
    rigs: tuple[str, ...] = ("demo",)
    console_address: str | None = None
    port: int = DEFAULT_ROUTER_PORT

    def __post_init__(self) -> None:
        if not self.rigs:
            raise LabInitError("a lab has at least one rig")
        for rig in self.rigs:
            check_rig_name(rig)
        if len(set(self.rigs)) != len(self.rigs):
            raise LabInitError(f"rig names {list(self.rigs)} repeat")
        if not 0 < self.port < 65536:
            raise LabInitError(f"port {self.port} is not 1-65535")
        if not self.router_addresses:
            raise LabInitError("the router needs an address")
        for address in (*self.router_addresses, self.console_address or "x"):
            if not address or any(c in address for c in "/ #?[]"):
                raise LabInitError(f"address {address!r} is not a host name or IP address")

    @property
    def router_address(self) -> str:
        return self.router_addresses[0]

    @property
    def router_endpoints(self) -> tuple[str, ...]:
        return tuple(
            f"tls/[{a}]:{self.port}" if ":" in a else f"tls/{a}:{self.port}"
            for a in self.router_addresses
        )

    def rig_file_stem(self, rig: str) -> str:
        return "rig" if len(self.rigs) == 1 else f"rig-{rig}"


def rig_common_name(rig: str) -> str:
    return f"rig-{rig}"


def _b64(data: bytes) -> str:
    return base64.b64encode(data).decode()


ROLE_METADATA = "biartic_role"
"""The key of a lab file's Zenoh `metadata` that says its role (contract/access.py Role):
a console with an observer's file sends no heartbeats and offers no PIN."""


_RETRY: object = link_resilience_json()["connect/retry"]


def client_json(
    endpoints: tuple[str, ...], ca_pem: bytes, issued: Issued, role: str, mode: str = "client"
) -> dict[str, object]:
    """A Zenoh configuration that connects to the router over TLS with this certificate,
    with the lab network's lease and reconnection (contract.bus.link_resilience_json)."""
    return {
        "mode": mode,
        "metadata": {"name": f"biartic {role}", ROLE_METADATA: role},
        "connect": {"endpoints": list(endpoints), "retry": _RETRY},
        "listen": {"endpoints": [DEFAULT_ENDPOINT] if mode == "peer" else []},
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": mode == "peer"}},
        "transport": {
            "link": {
                "tx": {"lease": LINK_LEASE_MS, "keep_alive": LINK_KEEP_ALIVES_PER_LEASE},
                "tls": {
                    "root_ca_certificate_base64": _b64(ca_pem),
                    "connect_certificate_base64": _b64(issued.certificate_pem),
                    "connect_private_key_base64": _b64(issued.key_pem),
                    "enable_mtls": True,
                    "verify_name_on_connect": True,
                },
            }
        },
    }


def _toml_strings(values: list[str]) -> str:
    return "[" + ", ".join(json.dumps(v) for v in values) + "]"


def router_toml(plan: LabPlan) -> str:
    rigs = "\n".join(f"{rig} = {json.dumps(rig_common_name(rig))}" for rig in plan.rigs)
    return f"""# biartic router --config {plan.directory / "router.toml"}
[router]
listen = {_toml_strings([f"tls/0.0.0.0:{plan.port}"])}

[tls]
ca = "ca.pem"
certificate = "router.pem"
key = "private/router.key"

[access]                # certificate common names by role (docs/lab-network.md)
operators = {_toml_strings([OPERATOR])}
observers = {_toml_strings([OBSERVER])}

[access.rigs]           # rig name = its server's certificate common name
{rigs}
"""


def rig_toml(plan: LabPlan, rig: str, pin: str) -> str:
    stem = plan.rig_file_stem(rig)
    return f"""# biartic up --config {plan.directory / f"{stem}.toml"} [--record]
[rig]
name = {json.dumps(rig)}
type = "bypass"
drivers = "sim"         # "can" for the real rig: see examples/rig-emulated.toml

[safety]                # every operator console gone this long while running: the rig faults
deadman_timeout_s = {LAB_DEADMAN_TIMEOUT_S}

[bus]                   # the server's Zenoh configuration: loopback here, TLS to the router
zenoh_config = "{stem}.json5"

[console]               # the console on this machine, reached from the lab over HTTPS
operator_pin = {json.dumps(pin)}
tls_certificate = "console.pem"
tls_key = "private/console.key"
"""


def init_lab(plan: LabPlan) -> list[Path]:
    """Write the lab's files; refuses a directory that already holds a lab."""
    directory = plan.directory
    if (directory / "ca.pem").exists():
        raise LabInitError(
            f"{directory} already holds a lab (ca.pem): a new authority would lock every "
            "member out; choose another directory"
        )
    (directory / "private").mkdir(parents=True, exist_ok=True)
    (directory / "private").chmod(0o700)
    authority: Authority = new_authority(f"biartic lab {directory.resolve().name}")
    ca = authority_pem(authority)
    written: list[Path] = []

    def public(name: str, data: bytes | str) -> None:
        path = directory / name
        path.write_bytes(data.encode() if isinstance(data, str) else data)
        written.append(path)

    def private(name: str, data: bytes | str) -> None:
        path = directory / name
        write_private(path, data.encode() if isinstance(data, str) else data)
        written.append(path)

    def json5(data: dict[str, object]) -> str:
        return json.dumps(data, indent=2) + "\n"

    local = ("localhost", "127.0.0.1")
    public("ca.pem", ca.certificate_pem)
    private("private/ca.key", ca.key_pem)
    router = issue(authority, "router", (*plan.router_addresses, *local))
    public("router.pem", router.certificate_pem)
    private("private/router.key", router.key_pem)
    console = issue(authority, "console", (plan.console_address or plan.router_address, *local))
    public("console.pem", console.certificate_pem)
    private("private/console.key", console.key_pem)
    public("router.toml", router_toml(plan))
    for rig in plan.rigs:
        stem = plan.rig_file_stem(rig)
        issued = issue(authority, rig_common_name(rig))
        private(
            f"{stem}.json5",
            json5(client_json(plan.router_endpoints, ca.certificate_pem, issued, "rig", "peer")),
        )
        private(f"{stem}.toml", rig_toml(plan, rig, f"{secrets.randbelow(10**6):06d}"))
    for role in (OPERATOR, OBSERVER):
        issued = issue(authority, role)
        private(
            f"{role}.json5",
            json5(client_json(plan.router_endpoints, ca.certificate_pem, issued, role)),
        )
    return written
