"""The router's configuration (ROUTER.toml) and the Zenoh configuration built from it.

    [router]
    listen = ["tls/0.0.0.0:7447"]      # where servers, consoles and recorders connect
    [tls]                               # paths relative to this file
    ca = "ca.pem"                       # the lab's certificate authority
    certificate = "router.pem"          # names the router's addresses
    key = "private/router.key"
    [access]                            # certificate common names by role (lab/access.py)
    operators = ["operator"]
    observers = ["observer"]
    [access.rigs]                       # rig name = its server's common name
    demo = "rig-demo"

Without a file the router is the local one: `tcp/127.0.0.1:7447`, no TLS, no access
control (every local process is trusted, as on the embedded default). With `[tls]` every
link is TLS with client certificates, and `[access]` must say who is who. Every error
names the file and the field.
"""

from __future__ import annotations

import json
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import zenoh

from contract.bus import DEFAULT_ENDPOINT, link_resilience_json
from contract.bus_files import BusConfigError, check_endpoint_stays_safe
from lab.access import Roles, access_control_json


class RouterConfigError(ValueError):
    def __init__(self, path: Path | None, field_name: str, problem: str) -> None:
        where = f"{path}: " if path else ""
        super().__init__(f"{where}{field_name}: {problem}")


@dataclass(frozen=True, slots=True)
class TlsFiles:
    ca: Path
    certificate: Path
    key: Path


@dataclass(frozen=True, slots=True)
class RouterConfig:
    listen: tuple[str, ...] = (DEFAULT_ENDPOINT,)
    tls: TlsFiles | None = None
    roles: Roles | None = None
    path: Path | None = field(default=None, compare=False)

    def zenoh_json(self) -> dict[str, object]:
        settings: dict[str, object] = {
            "mode": "router",
            "listen/endpoints": list(self.listen),
            "connect/endpoints": [],
            "scouting/multicast/enabled": False,
            "scouting/gossip/enabled": True,
        }
        if self.tls is not None:  # a lab network: a silent link is closed within its lease
            settings.update(link_resilience_json())
            settings["transport/link/tls"] = {
                "root_ca_certificate": str(self.tls.ca),
                "listen_certificate": str(self.tls.certificate),
                "listen_private_key": str(self.tls.key),
                "enable_mtls": True,
                "verify_name_on_connect": True,
            }
        if self.roles is not None:
            settings["access_control"] = access_control_json(self.roles)
        return settings

    def zenoh_json_tree(self) -> dict[str, object]:
        """`zenoh_json` as one nested document: a file `zenohd -c` reads."""
        tree: dict[str, object] = {}
        for path, value in self.zenoh_json().items():
            node = tree
            *parents, leaf = path.split("/")
            for name in parents:
                child = node.setdefault(name, {})
                assert isinstance(child, dict)
                node = child
            node[leaf] = value
        return tree

    def zenoh_config(self) -> zenoh.Config:
        config = zenoh.Config()
        for key, value in self.zenoh_json().items():
            config.insert_json5(key, json.dumps(value))
        return config


_FIELDS = {
    "router": {"listen"},
    "tls": {"ca", "certificate", "key"},
    "access": {"operators", "observers", "rigs"},
}


def local_router_config(listen: tuple[str, ...] = ()) -> RouterConfig:
    """The router without a file: clear text, so loopback only (contract/bus_files.py)."""
    endpoints = listen or (DEFAULT_ENDPOINT,)
    for endpoint in endpoints:
        check_endpoint_stays_safe(endpoint)
    return RouterConfig(listen=endpoints)


def load_router_config(path: Path, listen: tuple[str, ...] = ()) -> RouterConfig:
    """ROUTER.toml, checked; `listen` (from the command line) replaces the file's."""
    try:
        document = tomllib.loads(path.read_text())
    except OSError as error:
        raise RouterConfigError(path, "file", str(error)) from error
    except tomllib.TOMLDecodeError as error:
        raise RouterConfigError(path, "file", f"not TOML: {error}") from error
    for section, value in document.items():
        if section not in _FIELDS or not isinstance(value, dict):
            raise RouterConfigError(path, section, f"unknown section (known: {', '.join(_FIELDS)})")
        for name in value:
            if name not in _FIELDS[section]:
                known = ", ".join(sorted(_FIELDS[section]))
                raise RouterConfigError(
                    path, f"{section}.{name}", f"unknown field (known: {known})"
                )
    endpoints = listen or tuple(
        _strings(path, document.get("router", {}), "router.listen") or [DEFAULT_ENDPOINT]
    )
    tls = _tls(path, document["tls"]) if "tls" in document else None
    roles = _roles(path, document["access"]) if "access" in document else None
    if roles is not None and tls is None:
        raise RouterConfigError(path, "access", "needs [tls]: roles are certificate common names")
    for endpoint in endpoints:
        protocol = endpoint.partition("/")[0]
        if tls is not None and protocol != "tls":
            raise RouterConfigError(
                path, "router.listen", f"{endpoint}: with [tls] every link is tls/"
            )
        try:
            check_endpoint_stays_safe(endpoint)
        except BusConfigError as error:
            raise RouterConfigError(path, "router.listen", str(error)) from error
    return RouterConfig(listen=endpoints, tls=tls, roles=roles, path=path)


def _strings(path: Path, section: object, name: str) -> list[str]:
    value = section.get(name.rsplit(".", maxsplit=1)[-1], []) if isinstance(section, dict) else []
    if not isinstance(value, list) or not all(isinstance(v, str) and v for v in value):
        raise RouterConfigError(path, name, f"must be a list of strings, got {value!r}")
    return list(value)


def _tls(path: Path, section: dict[str, object]) -> TlsFiles:
    files: dict[str, Path] = {}
    for name in ("ca", "certificate", "key"):
        value = section.get(name)
        if not isinstance(value, str) or not value:
            raise RouterConfigError(path, f"tls.{name}", "missing: a path relative to this file")
        resolved = (path.parent / value).resolve()
        if not resolved.is_file():
            raise RouterConfigError(path, f"tls.{name}", f"{resolved}: no such file")
        files[name] = resolved
    return TlsFiles(**files)


def _roles(path: Path, section: dict[str, object]) -> Roles:
    rigs = section.get("rigs", {})
    if not isinstance(rigs, dict) or not all(isinstance(v, str) for v in rigs.values()):
        raise RouterConfigError(path, "access.rigs", "must be a table of rig name = common name")
    try:
        return Roles(
            rigs={str(k): str(v) for k, v in rigs.items()},
            operators=tuple(_strings(path, section, "access.operators")),
            observers=tuple(_strings(path, section, "access.observers")),
        )
    except ValueError as error:
        raise RouterConfigError(path, "access", str(error)) from error
