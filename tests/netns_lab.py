"""A small lab inside this machine: network namespaces joined by links, a bad network on
demand, and processes run on either side, for the tests of the bus across machines.

A lab is a few hosts, each a network namespace named `bia-<run id>-<host>` (the run id
is random, so labs of concurrent test runs never meet), or the root namespace itself,
`ROOT`: the operator's machine, where the test process, a browser and a console on
127.0.0.1 work as they always do. Every link is a point-to-point cable with a /30 of its
own, `10.77.<lab>.<4 i + 1, 2>`, and every host gets routes to every link of the lab
through its neighbours; a host two links away is reached only where the host between
forwards (`Lab.set_forwarding`), which biartic never needs, since its traffic crosses a
Zenoh router instead.

Cables are veth pairs impaired by `tc qdisc ... netem` where the kernel has netem;
otherwise (a kernel built without CONFIG_NET_SCH_NETEM) TAP pairs joined by
tests/netns_wire.py, which loses and delays frames the same way. `Lab.netem(dev, spec)`
speaks netem's `loss P%` and `delay T [J]` on either kind, on the frames leaving that
device. `Lab.partition(dev)` is `loss 100%` on both ends of the device's link: a switch
that died, not a pulled cable, so neither side gets a reset or a link-down and TCP keeps
retransmitting, as it does when a lab's network fails between two machines.

Everything a lab makes it removes when it closes, whatever happened in the test: the
processes it started (by PID), the wire, the devices in the root namespace, the
namespaces. A marker under /run/biartic-netns-lab names what a lab made and which
process made it; a later lab removes what a crashed run left behind, but only a
namespace whose maker is gone and in which no process runs any more.
"""

from __future__ import annotations

import contextlib
import fcntl
import functools
import ipaddress
import json
import os
import re
import secrets
import shutil
import signal
import subprocess
import sys
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from enum import Enum
from pathlib import Path
from typing import Any

import pytest

from tests.netns_wire import parse_netem

ROOT = "root"
"""The root namespace as a lab host: the operator's machine."""
PREFIX = "bia-"
MARKER_DIR = Path("/run/biartic-netns-lab")
SUBNET_PREFIX = "10.77"
LINKS_MAX = 63
"""/30s in one lab's 10.77.<lab>.0/24."""
PROCESS_STOP_TIMEOUT_S = 5.0
_HOST_NAME = re.compile(r"^[a-z0-9-]{1,20}$")


class LabUnavailableError(RuntimeError):
    """This machine cannot build a lab; the message says what is missing."""


class LinkKind(Enum):
    VETH = "veth"
    """veth pairs, impaired by the kernel's netem."""
    WIRE = "wire"
    """TAP pairs joined by tests/netns_wire.py, impaired there."""


def _run(argv: Sequence[str], check: bool = True) -> subprocess.CompletedProcess[str]:
    result = subprocess.run(list(argv), capture_output=True, text=True, check=False)
    if check and result.returncode != 0:
        raise RuntimeError(f"{' '.join(argv)} failed ({result.returncode}): {result.stderr}")
    return result


def in_netns(netns: str | None, argv: Sequence[str]) -> list[str]:
    """`argv` run in `netns` (None: the root namespace)."""
    return list(argv) if netns is None else ["ip", "netns", "exec", netns, *argv]


def run_in(netns: str | None, argv: Sequence[str], **popen: Any) -> subprocess.Popen[bytes]:
    """Start `argv` in a namespace. `ip netns exec` execs the command in its own process,
    so the Popen's PID is the command's and a signal to it reaches the command."""
    process: subprocess.Popen[bytes] = subprocess.Popen(in_netns(netns, argv), **popen)
    return process


def netem(netns: str | None, dev: str, spec: str) -> None:
    """`tc qdisc replace ... root netem SPEC` on a veth end."""
    parse_netem(spec)
    _run(in_netns(netns, ["tc", "qdisc", "replace", "dev", dev, "root", "netem", *spec.split()]))


def netem_clear(netns: str | None, dev: str) -> None:
    """The device's own qdisc back; nothing to do when it has no netem."""
    _run(in_netns(netns, ["tc", "qdisc", "del", "dev", dev, "root"]), check=False)


@functools.cache
def kernel_has_netem() -> bool:
    """Whether `tc qdisc ... netem` works here, tried on the loopback of a fresh namespace."""
    if shutil.which("tc") is None:
        return False
    probe = f"{PREFIX}{secrets.token_hex(3)}-probe"
    if _run(["ip", "netns", "add", probe], check=False).returncode != 0:
        return False
    try:
        tried = _run(in_netns(probe, ["tc", "qdisc", "add", "dev", "lo", "root", "netem"]), False)
        return tried.returncode == 0
    finally:
        _run(["ip", "netns", "del", probe], check=False)


def check_lab_possible(kind: LinkKind | None) -> None:
    """LabUnavailableError unless this process can build a lab of `kind` (None: either)."""
    if os.geteuid() != 0:
        raise LabUnavailableError(
            "network namespaces need root (run the tests as root, as CI does)"
        )
    if shutil.which("ip") is None:
        raise LabUnavailableError("no `ip` on PATH (install iproute2)")
    if kind is LinkKind.VETH and shutil.which("tc") is None:
        raise LabUnavailableError("no `tc` on PATH (install iproute2)")
    no_tun = kind is not LinkKind.VETH and not os.path.exists("/dev/net/tun")
    if no_tun and (kind is LinkKind.WIRE or not kernel_has_netem()):
        raise LabUnavailableError("no /dev/net/tun, and the kernel has no netem")


@dataclass(frozen=True, slots=True)
class LinkEnd:
    host: str
    netns: str | None
    dev: str
    address: str


@dataclass(frozen=True, slots=True)
class Link:
    subnet: ipaddress.IPv4Network
    a: LinkEnd
    b: LinkEnd

    def end(self, host: str) -> LinkEnd:
        return self.a if host == self.a.host else self.b

    def peer(self, host: str) -> LinkEnd:
        return self.b if host == self.a.host else self.a


def _process_start_ticks(pid: int) -> int | None:
    """When `pid` started (clock ticks since boot), which tells a PID reused from it."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    return int(stat.rsplit(")", 1)[1].split()[19])


def _maker_alive(marker: dict[str, Any]) -> bool:
    pid = int(marker["pid"])
    return bool(_process_start_ticks(pid) == marker["start_ticks"])


def sweep_stale_labs() -> list[str]:
    """Remove what crashed runs left: namespaces whose maker is gone and hold no process.

    A namespace in which a process still runs stays (that process is not ours to end),
    and so does its marker; the names left are returned.
    """
    kept: list[str] = []
    if not MARKER_DIR.is_dir():
        return kept
    existing = set(list_namespaces())
    for path in sorted(MARKER_DIR.glob("*.json")):
        try:
            marker = json.loads(path.read_text())
        except (OSError, ValueError):
            continue
        if _maker_alive(marker):
            continue
        left = []
        for netns in marker["namespaces"]:
            if netns not in existing:
                continue
            if _run(["ip", "netns", "pids", netns], check=False).stdout.strip():
                left.append(netns)
            else:
                _run(["ip", "netns", "del", netns], check=False)
        for dev in marker["root_devices"]:
            _run(["ip", "link", "del", dev], check=False)
        kept.extend(left)
        if not left:
            path.unlink(missing_ok=True)
    return kept


def list_namespaces(prefix: str = PREFIX) -> list[str]:
    listing = _run(["ip", "netns", "list"]).stdout.split("\n")
    names = [line.split()[0] for line in listing if line.strip()]
    return [name for name in names if name.startswith(prefix)]


def _lab_octet() -> int:
    """A third octet whose 10.77.<octet>.0/24 no route of the root namespace touches."""
    routes = _run(["ip", "-4", "route", "show", "table", "all"]).stdout.split("\n")
    used: list[ipaddress.IPv4Network] = []
    for line in routes:
        words = line.split()
        if not words or words[0] in {"default", "broadcast", "local", "unreachable"}:
            continue
        with contextlib.suppress(ValueError):
            used.append(ipaddress.IPv4Network(words[0], strict=False))
    free = [
        octet
        for octet in range(1, 255)
        if not any(ipaddress.IPv4Network(f"{SUBNET_PREFIX}.{octet}.0/24").overlaps(u) for u in used)
    ]
    if not free:
        raise LabUnavailableError(f"every {SUBNET_PREFIX}.x.0/24 is routed already")
    return secrets.choice(free)


class Lab:
    """Hosts, links and processes of one lab; `close` removes every one of them."""

    def __init__(
        self, hosts: Sequence[str], links: Sequence[tuple[str, str]], kind: LinkKind
    ) -> None:
        for host in hosts:
            if host == ROOT or not _HOST_NAME.match(host):
                raise ValueError(f"host name {host!r}: 1-20 of a-z, 0-9, '-', and not {ROOT!r}")
        if len(set(hosts)) != len(hosts):
            raise ValueError(f"host names {list(hosts)} repeat")
        unknown = {host for pair in links for host in pair} - {*hosts, ROOT}
        if unknown:
            raise ValueError(f"links name hosts {sorted(unknown)} not in {list(hosts)}")
        if len(links) > LINKS_MAX:
            raise ValueError(f"{len(links)} links: a lab holds at most {LINKS_MAX}")
        self.kind = kind
        self.run_id = secrets.token_hex(3)
        self.hosts = [ROOT, *hosts]
        self.links: list[Link] = []
        self.processes: list[subprocess.Popen[bytes]] = []
        self.wire: subprocess.Popen[bytes] | None = None
        self.marker = MARKER_DIR / f"{self.run_id}.json"
        self._namespaces = {host: f"{PREFIX}{self.run_id}-{host}" for host in hosts}
        self._made_namespaces: list[str] = []
        self._pairs = list(links)

    # -- building ------------------------------------------------------------------------

    def build(self) -> None:
        MARKER_DIR.mkdir(mode=0o700, exist_ok=True)
        self._write_marker()
        for netns in self._namespaces.values():
            made = _run(["ip", "netns", "add", netns], check=False)
            if made.returncode != 0:
                raise LabUnavailableError(f"cannot create network namespace {netns}: {made.stderr}")
            self._made_namespaces.append(netns)
            self._write_marker()
            _run(["ip", "-n", netns, "link", "set", "lo", "up"])
        # The subnets are chosen and put on the root namespace's devices under one lock,
        # so two labs built at once never take the same one.
        with open(MARKER_DIR / "lock", "w") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)
            octet = _lab_octet()
            self._plan_links(octet)
            self._write_marker()
            self._make_devices()
            for link in self.links:
                for end in (link.a, link.b):
                    self._ip(end.netns, "addr", "add", f"{end.address}/30", "dev", end.dev)
                    self._ip(end.netns, "link", "set", end.dev, "up")
        self._add_routes()

    def _plan_links(self, octet: int) -> None:
        for index, (host_a, host_b) in enumerate(self._pairs):
            subnet = ipaddress.IPv4Network(f"{SUBNET_PREFIX}.{octet}.{4 * index}/30")
            first, second = list(subnet.hosts())
            self.links.append(
                Link(
                    subnet,
                    LinkEnd(
                        host_a, self.netns(host_a), f"{PREFIX}{self.run_id}-{index}a", str(first)
                    ),
                    LinkEnd(
                        host_b, self.netns(host_b), f"{PREFIX}{self.run_id}-{index}b", str(second)
                    ),
                )
            )

    def _make_devices(self) -> None:
        if self.kind is LinkKind.WIRE:
            pairs = [arg for link in self.links for arg in ("--pair", link.a.dev, link.b.dev)]
            self.wire = subprocess.Popen(
                [sys.executable, "-m", "tests.netns_wire", *pairs],
                stdin=subprocess.PIPE,
                stdout=subprocess.PIPE,
            )
            answer = self._wire_answer()
            if not answer.get("ready"):
                raise LabUnavailableError(f"the lab's wire did not start: {answer}")
            for link in self.links:
                for end in (link.a, link.b):
                    if end.netns is not None:
                        _run(["ip", "link", "set", end.dev, "netns", end.netns])
            return
        for link in self.links:
            _run(["ip", "link", "add", link.a.dev, "type", "veth", "peer", "name", link.b.dev])
            for end in (link.a, link.b):
                if end.netns is not None:
                    _run(["ip", "link", "set", end.dev, "netns", end.netns])

    def _add_routes(self) -> None:
        """Each host reaches every link's subnet through the neighbour on its way there."""
        for host in self.hosts:
            hops = self._first_hops(host)
            for link in self.links:
                if host in (link.a.host, link.b.host):
                    continue
                nearer = min(
                    (link.a.host, link.b.host), key=lambda h: hops.get(h, ("", 1 << 30))[1]
                )
                if nearer in hops:
                    self._ip(
                        self.netns(host), "route", "add", str(link.subnet), "via", hops[nearer][0]
                    )

    def _first_hops(self, host: str) -> dict[str, tuple[str, int]]:
        """For every host reachable from `host`: the first hop's address and the hops."""
        found: dict[str, tuple[str, int]] = {}
        frontier = [(host, "", 0)]
        seen = {host}
        while frontier:
            current, via, distance = frontier.pop(0)
            for link in self.links:
                if current not in (link.a.host, link.b.host):
                    continue
                neighbour = link.peer(current)
                if neighbour.host in seen:
                    continue
                seen.add(neighbour.host)
                hop = via or neighbour.address
                found[neighbour.host] = (hop, distance + 1)
                frontier.append((neighbour.host, hop, distance + 1))
        return found

    def _ip(self, netns: str | None, *args: str) -> None:
        _run(["ip", *(["-n", netns] if netns else []), *args])

    def _write_marker(self) -> None:
        root_devices = [
            end.dev for link in self.links for end in (link.a, link.b) if end.netns is None
        ]
        marker = {
            "pid": os.getpid(),
            "start_ticks": _process_start_ticks(os.getpid()),
            "namespaces": self._made_namespaces,
            "root_devices": root_devices,
        }
        self.marker.write_text(json.dumps(marker))

    def _wire_answer(self) -> dict[str, Any]:
        assert self.wire is not None
        assert self.wire.stdout is not None
        line = self.wire.stdout.readline()
        if not line:
            raise RuntimeError(f"the lab's wire ended ({self.wire.poll()})")
        answer: dict[str, Any] = json.loads(line)
        return answer

    # -- using ---------------------------------------------------------------------------

    def netns(self, host: str) -> str | None:
        """The namespace's name (for `ip netns exec`), None for the root namespace."""
        if host == ROOT:
            return None
        if host not in self._namespaces:
            raise ValueError(f"no host {host!r} in this lab: {self.hosts}")
        return self._namespaces[host]

    def link(self, host_a: str, host_b: str) -> Link:
        for link in self.links:
            if {link.a.host, link.b.host} == {host_a, host_b}:
                return link
        raise ValueError(f"no link between {host_a!r} and {host_b!r}")

    def address(self, host: str, toward: str) -> str:
        """`host`'s address on its link to `toward`."""
        return self.link(host, toward).end(host).address

    def dev(self, host: str, toward: str) -> str:
        """`host`'s device on its link to `toward`."""
        return self.link(host, toward).end(host).dev

    def run_in(self, host: str, argv: Sequence[str], **popen: Any) -> subprocess.Popen[bytes]:
        """Start `argv` on `host`; the lab ends it at the latest when it closes."""
        process = run_in(self.netns(host), argv, **popen)
        self.processes.append(process)
        return process

    def _end_of(self, dev: str) -> LinkEnd:
        for link in self.links:
            for end in (link.a, link.b):
                if end.dev == dev:
                    return end
        raise ValueError(f"no device {dev!r} in this lab")

    def netem(self, dev: str, spec: str) -> None:
        """netem's `loss P%` and/or `delay T [J]` on the frames leaving `dev`, replacing
        what was there; a spec it does not understand raises ValueError and changes nothing."""
        end = self._end_of(dev)
        impairment = parse_netem(spec)
        if self.kind is LinkKind.VETH:
            netem(end.netns, dev, spec)
            return
        answer = self._wire_command(
            {
                "dev": dev,
                "loss_ratio": impairment.loss_ratio,
                "delay_s": impairment.delay_s,
                "jitter_s": impairment.jitter_s,
            }
        )
        if not answer.get("ok"):
            raise RuntimeError(f"the wire refused netem {spec!r} on {dev}: {answer}")

    def netem_clear(self, dev: str) -> None:
        end = self._end_of(dev)
        if self.kind is LinkKind.VETH:
            netem_clear(end.netns, dev)
        else:
            self._wire_command({"dev": dev})

    def partition(self, dev: str) -> None:
        """Nothing crosses `dev`'s link any more, either way: a switch that died. TCP on
        both sides stalls and retransmits, nobody gets a reset or sees the link go down."""
        peer = self._peer_of(dev)
        self.netem(dev, "loss 100%")
        self.netem(peer, "loss 100%")

    def heal(self, dev: str) -> None:
        """The partition of `dev`'s link over (and any netem on either end of it)."""
        self.netem_clear(dev)
        self.netem_clear(self._peer_of(dev))

    def _peer_of(self, dev: str) -> str:
        end = self._end_of(dev)
        for link in self.links:
            if end in (link.a, link.b):
                return link.peer(end.host).dev
        raise AssertionError(dev)

    def wire_stats(self) -> dict[str, dict[str, int]]:
        """Frames passed and dropped per device (wire links only)."""
        stats: dict[str, dict[str, int]] = self._wire_command({"stats": True})["stats"]
        return stats

    def _wire_command(self, command: dict[str, object]) -> dict[str, Any]:
        if self.wire is None or self.wire.stdin is None:
            raise RuntimeError("this lab's links are veth pairs: there is no wire")
        self.wire.stdin.write(json.dumps(command).encode() + b"\n")
        self.wire.stdin.flush()
        return self._wire_answer()

    def set_forwarding(self, host: str, enabled: bool) -> None:
        """IP forwarding in `host`: whether hosts on either side reach each other through it."""
        if host == ROOT:
            raise ValueError("the lab never changes the root namespace's forwarding")
        # /proc/sys/net is the namespace's own for a process inside it (no procps needed).
        value = "1" if enabled else "0"
        write = f"echo {value} > /proc/sys/net/ipv4/ip_forward"
        _run(in_netns(self.netns(host), ["sh", "-c", write]))

    # -- tearing down --------------------------------------------------------------------

    def close(self) -> None:
        """Remove everything this lab made; what could not be removed is raised after
        every step was tried."""
        for process in self.processes:
            _end_process(process)
        if self.wire is not None:
            if self.wire.stdin is not None:
                # Its end of file: the wire ends by itself, its devices with it.
                with contextlib.suppress(OSError):
                    self.wire.stdin.close()
            _end_process(self.wire)
        errors = self._remove_root_devices()
        for netns in self._made_namespaces:
            result = _run(["ip", "netns", "del", netns], check=False)
            if result.returncode != 0:
                errors.append(f"{netns}: {result.stderr.strip()}")
        if errors:
            raise RuntimeError(f"the lab left {errors}")
        self.marker.unlink(missing_ok=True)

    def _remove_root_devices(self) -> list[str]:
        """The root namespace's ends of veth pairs (a wire's TAPs went with the wire)."""
        errors: list[str] = []
        for link in self.links:
            for end in (link.a, link.b):
                if end.netns is not None or not Path(f"/sys/class/net/{end.dev}").exists():
                    continue
                result = _run(["ip", "link", "del", end.dev], check=False)
                if result.returncode != 0 and Path(f"/sys/class/net/{end.dev}").exists():
                    errors.append(f"{end.dev}: {result.stderr.strip()}")
        return errors


def _end_process(process: subprocess.Popen[bytes]) -> None:
    """SIGTERM, then SIGKILL, to this one PID (never to anything else); its pipes closed."""
    if process.poll() is None:
        process.send_signal(signal.SIGTERM)
        try:
            process.wait(PROCESS_STOP_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()
    for stream in (process.stdin, process.stdout, process.stderr):
        if stream is not None:
            # A reader thread may be closing it too, at its end of file.
            with contextlib.suppress(OSError, ValueError):
                stream.close()


@contextlib.contextmanager
def network_lab(
    hosts: Sequence[str], links: Sequence[tuple[str, str]], kind: LinkKind | None = None
) -> Iterator[Lab]:
    """A lab of these namespaces (`ROOT` may be one end of a link) and links, removed on
    exit. `kind` None takes veth pairs where the kernel has netem, else the wire.
    LabUnavailableError when this machine cannot build one."""
    check_lab_possible(kind)
    sweep_stale_labs()
    chosen = kind or (LinkKind.VETH if kernel_has_netem() else LinkKind.WIRE)
    lab = Lab(hosts, links, chosen)
    try:
        lab.build()
        yield lab
    finally:
        lab.close()


def lab_fixture(
    hosts: Sequence[str],
    links: Sequence[tuple[str, str]],
    kind: LinkKind | None = None,
    scope: str = "module",
) -> Callable[[], Iterator[Lab]]:
    """A pytest fixture of `network_lab`; skips, saying why, where no lab can be built."""

    def fixture() -> Iterator[Lab]:
        try:
            check_lab_possible(kind)
        except LabUnavailableError as reason:
            pytest.skip(f"no network lab: {reason}")
        try:
            with network_lab(hosts, links, kind) as lab:
                yield lab
        except LabUnavailableError as reason:
            pytest.skip(f"no network lab: {reason}")

    return pytest.fixture(scope=scope)(fixture)  # type: ignore[call-overload,no-any-return]
