"""The bus: key expressions of biartic/<rig>/... and explicit Zenoh configurations.

Shared by the server and every client (console, recorder, a lab's script), so the keys
are spelled once. Zenoh's default configuration listens on all interfaces and scouts by
multicast; biartic never uses it: every session is built here, peer mode, explicit
endpoints, multicast scouting off. docs/bus.md is the contract in prose.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass
from pathlib import Path

import zenoh

from contract.bus_files import BusConfigError, check_endpoint_stays_safe, load_zenoh_config_file

DEFAULT_RIG = "demo"
DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"
"""Where the embedded server listens and where clients connect by default."""
SERVER_VERSION = "0.3.0"

_RIG_NAME = re.compile(r"^[A-Za-z0-9_-]{1,64}$")


def check_rig_name(rig: str) -> str:
    """A rig name is one key chunk: letters, digits, '-' and '_', at most 64."""
    if not _RIG_NAME.match(rig):
        raise ValueError(f"rig name {rig!r} must be 1-64 letters, digits, '-' or '_'")
    return rig


@dataclass(frozen=True, slots=True)
class RigKeys:
    """Every key of one rig."""

    rig: str

    def __post_init__(self) -> None:
        check_rig_name(self.rig)

    def _key(self, leaf: str) -> str:
        return f"biartic/{self.rig}/{leaf}"

    @property
    def telemetry(self) -> str:
        return self._key("telemetry")

    @property
    def telemetry_batch(self) -> str:
        """The same samples as `telemetry`, `TELEMETRY_BATCH_TICKS` to a message."""
        return self._key("telemetry_batch")

    @property
    def status(self) -> str:
        return self._key("status")

    @property
    def events(self) -> str:
        return self._key("events")

    @property
    def params(self) -> str:
        return self._key("params")

    @property
    def command(self) -> str:
        return self._key("command")

    @property
    def design(self) -> str:
        """Queryable: the controllers' design (gains, bandwidths) as the loop built them."""
        return self._key("design")

    @property
    def description(self) -> str:
        """Queryable: what the rig is (contract.description.RigDescription)."""
        return self._key("description")

    @property
    def recorder(self) -> str:
        """Queryable of the rig's recorder: record on or off, the operator's notes."""
        return self._key("recorder")

    @property
    def recorder_status(self) -> str:
        return self._key("recorder/status")

    @property
    def replay(self) -> str:
        """A replay's control queryable (`biartic replay`); live servers have none."""
        return self._key("replay")

    @property
    def security(self) -> str:
        """Security events (contract.access.SecurityEvent): refusals, wrong PINs."""
        return self._key("security")

    @property
    def estop(self) -> str:
        """Queryable: E-STOP with any payload. Its own key, so that access control can
        open it to every authenticated client while `command` stays the operators'."""
        return self._key("estop")

    @property
    def alive(self) -> str:
        """The server's liveliness token."""
        return self._key("alive")

    def heartbeat(self, console_id: str) -> str:
        return self._key(f"heartbeat/{check_rig_name(console_id)}")

    @property
    def heartbeats(self) -> str:
        return self._key("heartbeat/*")


TELEMETRY_BATCH_TICKS = 10
"""Consecutive ticks in one `telemetry_batch` message (10 ms at 1 kHz): displays and
recorders take a hundred messages a second instead of a thousand."""

ANY_LOOPBACK_PORT = "tcp/127.0.0.1:0"
"""The listener of a client that other clients must reach (the recorder, a replay): Zenoh
peers do not pass on each other's traffic, so a console connected to the server reaches
them only by connecting to them, at the address gossip tells it."""

ALL_SERVERS = "biartic/*/alive"
"""Liveliness key expression that matches every rig's server."""


def rig_of_alive_key(key: str) -> str | None:
    parts = key.split("/")
    if len(parts) == 3 and parts[0] == "biartic" and parts[2] == "alive":
        return parts[1]
    return None


def zenoh_config_json(
    listen: list[str] | None = None, connect: list[str] | None = None
) -> dict[str, object]:
    """The one configuration biartic uses: peer mode, these endpoints, no multicast."""
    return {
        "mode": "peer",
        "listen/endpoints": list(listen or []),
        "connect/endpoints": list(connect or []),
        "scouting/multicast/enabled": False,
        "scouting/gossip/enabled": True,
    }


def zenoh_config(
    listen: list[str] | None = None,
    connect: list[str] | None = None,
    config_file: Path | None = None,
) -> zenoh.Config:
    """A zenoh.Config built from `zenoh_config_json`, or the lab's file as it is
    (contract/bus_files.py: `--zenoh-config`). Clear text stays on loopback either way."""
    if config_file is not None:
        if listen or connect:
            raise BusConfigError(
                f"endpoints {[*(listen or []), *(connect or [])]} and {config_file}: give the "
                "endpoints in the Zenoh configuration file or on the command line, not both"
            )
        return load_zenoh_config_file(config_file)
    for endpoint in [*(listen or []), *(connect or [])]:
        check_endpoint_stays_safe(endpoint)
    config = zenoh.Config()
    for key, value in zenoh_config_json(listen, connect).items():
        config.insert_json5(key, json.dumps(value))
    return config


LINK_LEASE_MS = 2000
"""How long a Zenoh link may stay silent before its other end closes it."""
LINK_KEEP_ALIVES_PER_LEASE = 4
"""Keep-alives sent per lease while there is nothing else to send (every 500 ms)."""


def link_resilience_json() -> dict[str, object]:
    """Lease, keep-alive and reconnection settings for every session of a lab network
    (router, server, console, recorder), on top of its endpoints.

    Measured across network namespaces through a router (tests/test_netns_bus.py).
    Zenoh's default 10 s lease keeps a link through a 5 s partition, and TCP delivers what
    was queued 1.6 s after the network is back, but while the network is down nobody
    learns it: tokens stay, a console cannot say "link lost", a recorder cannot end its
    session. With a 2 s lease both ends close a silent link within 2 s and withdraw the
    tokens behind it; the session (client or peer mode) reconnects by itself, and the
    retry at 250 ms doubling to at most 1 s (Zenoh's: 1 s doubling to 4 s) brings the data
    back 0.1-0.3 s after the network rather than 1.1 s, and 0.03 s after a restarted
    router rather than up to 3.4 s. What was sent while the link was down is lost (the new
    link carries the newest puts), which is why the recorder stays on the control PC.
    Under 10 % loss or 100 ms +- 20 ms of delay no lease expired, not even a 1 s one: a
    bad link is kept rather than torn down. Apart from the lease, a link whose BLOCK
    queue stays full for 5 s is closed by Zenoh itself (congestion_control/block).
    """
    return {
        "transport/link/tx/lease": LINK_LEASE_MS,
        "transport/link/tx/keep_alive": LINK_KEEP_ALIVES_PER_LEASE,
        "connect/retry": {
            "period_init_ms": 250,
            "period_max_ms": 1000,
            "period_increase_factor": 2,
        },
    }
