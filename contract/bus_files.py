"""Zenoh configuration files for a lab network, and the rule that keeps clear text local.

On loopback (the default) biartic builds every Zenoh configuration itself. Beyond
loopback every link is TLS with the lab's certificates: `biartic lab init` writes the
configuration files (`operator.json5`, `observer.json5`, `rig.json5`), plain Zenoh
configurations that any Zenoh client opens with `zenoh.Config.from_file`, and every
biartic process takes one with `--zenoh-config`. A clear-text endpoint beyond loopback is
refused unless BIARTIC_INSECURE_NETWORK=1 says the network is trusted.
"""

from __future__ import annotations

import ipaddress
import json
import os
from pathlib import Path

import zenoh

INSECURE_NETWORK_ENV = "BIARTIC_INSECURE_NETWORK"
"""Set to 1 to allow clear-text endpoints beyond loopback (a trusted, closed network)."""

_SECURE_PROTOCOLS = frozenset({"tls", "quic"})
_LOCAL_PROTOCOLS = frozenset({"unixsock-stream", "unixpipe", "vsock"})


class BusConfigError(ValueError):
    """A Zenoh configuration or endpoint biartic will not use; the message says why."""


def endpoint_host(endpoint: str) -> tuple[str, str]:
    """(protocol, host) of `tcp/192.168.1.20:7447` or `tls/[::1]:7447#...`."""
    protocol, sep, rest = endpoint.partition("/")
    if not sep or not protocol:
        raise BusConfigError(
            f"endpoint {endpoint!r} is not PROTOCOL/ADDRESS (e.g. tcp/127.0.0.1:7447)"
        )
    address = rest.split("#", 1)[0].split("?", 1)[0]
    host = address[1 : address.index("]")] if address.startswith("[") else address.rsplit(":", 1)[0]
    return protocol, host


def is_loopback_host(host: str) -> bool:
    """Whether `host` stays on this machine (127.0.0.0/8, ::1, localhost; `[::1]` too)."""
    if host.lower() == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False  # a name: it may resolve anywhere


def check_endpoint_stays_safe(endpoint: str) -> None:
    """Clear text only on loopback (or a local socket); TLS or QUIC anywhere."""
    protocol, host = endpoint_host(endpoint)
    if protocol in _SECURE_PROTOCOLS or protocol in _LOCAL_PROTOCOLS or is_loopback_host(host):
        return
    if os.environ.get(INSECURE_NETWORK_ENV) == "1":
        return
    raise BusConfigError(
        f"{endpoint} leaves this machine in clear text: anyone on that network could command "
        f"the rig. Use the lab's TLS configuration (`biartic lab init DIR`, then "
        f"--zenoh-config DIR/operator.json5 or the rig's DIR/rig.toml), or set "
        f"{INSECURE_NETWORK_ENV}=1 on a closed network you trust"
    )


def load_zenoh_config_file(path: Path) -> zenoh.Config:
    """A Zenoh configuration file, checked: it must parse, name a peer or client, scout
    by multicast not at all, and keep clear text on loopback. Used as it is otherwise."""
    if not path.is_file():
        raise BusConfigError(f"{path}: no such Zenoh configuration file")
    try:
        config = zenoh.Config.from_file(str(path))
    except (zenoh.ZError, ValueError) as error:
        raise BusConfigError(f"{path}: not a Zenoh configuration: {error}") from error
    mode = _json_field(config, "mode")
    if mode not in (None, "peer", "client"):
        raise BusConfigError(f"{path}: mode {mode!r}: a biartic process is a peer or a client")
    if _json_field(config, "scouting/multicast/enabled") is not False:
        config.insert_json5("scouting/multicast/enabled", "false")  # never scout the lab
    for field in ("listen/endpoints", "connect/endpoints"):
        for endpoint in _endpoints(config, field):
            try:
                check_endpoint_stays_safe(endpoint)
            except BusConfigError as error:
                raise BusConfigError(f"{path}: {field}: {error}") from error
    return config


def _json_field(config: zenoh.Config, key: str) -> object:
    try:
        return json.loads(config.get_json(key))
    except (zenoh.ZError, ValueError):
        return None


def _endpoints(config: zenoh.Config, field: str) -> list[str]:
    value = _json_field(config, field)
    if isinstance(value, dict):  # per-mode endpoints: {router: [...], peer: [...], client: [...]}
        value = value.get(str(_json_field(config, "mode") or "peer"), [])
    if isinstance(value, list):
        return [e for e in value if isinstance(e, str)]
    return []


def rig_bus_file(rig_toml: Path) -> Path | None:
    """The `[bus] zenoh_config` of a rig's TOML (relative to it), checked; None without."""
    import tomllib  # noqa: PLC0415 (only rig files have a [bus])

    try:
        document = tomllib.loads(rig_toml.read_text())
    except (OSError, tomllib.TOMLDecodeError) as error:
        raise BusConfigError(f"{rig_toml}: {error}") from error
    section = document.get("bus")
    if section is None:
        return None
    if not isinstance(section, dict):
        raise BusConfigError(f"{rig_toml}: bus: must be a table")
    extra = sorted(set(section) - {"zenoh_config"})
    if extra:
        raise BusConfigError(f"{rig_toml}: bus.{extra[0]}: unknown field (known: zenoh_config)")
    value = section.get("zenoh_config")
    if not isinstance(value, str) or not value:
        raise BusConfigError(f"{rig_toml}: bus.zenoh_config: a path relative to this file")
    path = (rig_toml.parent / value).resolve()
    if not path.is_file():
        raise BusConfigError(f"{rig_toml}: bus.zenoh_config: {path}: no such file")
    return path


def local_endpoint(config_file: Path) -> str:
    """The loopback endpoint a server with this configuration listens on: where the
    console and the recorder on the same machine connect (`biartic up`)."""
    config = load_zenoh_config_file(config_file)
    for endpoint in _endpoints(config, "listen/endpoints"):
        protocol, host = endpoint_host(endpoint)
        if protocol == "tcp" and is_loopback_host(host) and not endpoint.endswith(":0"):
            return endpoint
    raise BusConfigError(
        f"{config_file}: listen/endpoints has no tcp loopback endpoint with a port: the "
        "console and the recorder on this machine connect there (e.g. tcp/127.0.0.1:7447)"
    )


def role_of_file(config_file: Path) -> str | None:
    """The role a lab's Zenoh file names in its metadata (`biartic lab init` writes it:
    "rig", "operator", "observer"), None for a file that names none."""
    metadata = _json_field(load_zenoh_config_file(config_file), "metadata")
    role = metadata.get("biartic_role") if isinstance(metadata, dict) else None
    return role if isinstance(role, str) else None
