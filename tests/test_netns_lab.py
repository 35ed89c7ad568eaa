"""The network lab of tests/netns_lab.py itself: who reaches whom, what a partition
cuts, what a bad netem spec does, and that nothing is left behind, whatever happened,
even by a run that crashed. Both kinds of cable: veth pairs (whose impairments need the
kernel's netem) and TAP pairs joined by tests/netns_wire.py. Skipped without root.
"""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from tests.netns_lab import (
    MARKER_DIR,
    PREFIX,
    ROOT,
    Lab,
    LabUnavailableError,
    LinkKind,
    check_lab_possible,
    kernel_has_netem,
    list_namespaces,
    network_lab,
    sweep_stale_labs,
)
from tests.netns_wire import Impairment, parse_netem

PORT = 9000
REACH_TIMEOUT_S = 1.0
"""How long a connection is given while it must fail (a partition drops every frame,
so no wait would make it succeed); one that must succeed gets 10 s."""
SERVE = (
    "import socket, sys\n"
    "server = socket.create_server((sys.argv[1], int(sys.argv[2])))\n"
    "print('listening', flush=True)\n"
    "while True:\n"
    "    connection, _ = server.accept()\n"
    "    connection.sendall(b'hello')\n"
    "    connection.close()\n"
)


def test_netem_specs_the_lab_speaks() -> None:
    assert parse_netem("loss 10%") == Impairment(loss_ratio=0.1)
    assert parse_netem("loss 100%") == Impairment(loss_ratio=1.0)
    assert parse_netem("delay 100ms 20ms") == Impairment(delay_s=0.1, jitter_s=0.02)
    assert parse_netem("delay 0.5s loss 2.5%") == Impairment(0.025, 0.5, 0.0)
    assert parse_netem("delay 250us") == Impairment(delay_s=0.00025)


@pytest.mark.parametrize(
    ("spec", "named"),
    [
        ("", "empty"),
        ("lose 10%", "'lose'"),
        ("loss 10", "percentage"),
        ("loss 120%", "within 0-1"),
        ("delay 100", "'100'"),
        ("delay 10ms 20ms", "jitter"),
        ("delay 100ms 20ms distribution normal", "'distribution'"),
    ],
)
def test_a_netem_spec_it_does_not_speak_is_refused_by_name(spec: str, named: str) -> None:
    with pytest.raises(ValueError, match=named):
        parse_netem(spec)


def kinds() -> list[LinkKind]:
    return [LinkKind.VETH, LinkKind.WIRE]


@pytest.fixture(params=kinds(), ids=lambda kind: kind.value)
def kind(request: pytest.FixtureRequest) -> LinkKind:
    chosen: LinkKind = request.param
    try:
        check_lab_possible(chosen)
    except LabUnavailableError as reason:
        pytest.skip(f"no network lab: {reason}")
    return chosen


@pytest.fixture
def lab(kind: LinkKind) -> Iterator[Lab]:
    with network_lab(["rig", "router"], [("rig", "router"), (ROOT, "router")], kind) as built:
        yield built


def serve(lab: Lab, host: str, toward: str) -> str:
    """A TCP server on `host`'s address toward `toward`; the address."""
    address = lab.address(host, toward)
    server = lab.run_in(
        host, [sys.executable, "-c", SERVE, address, str(PORT)], stdout=subprocess.PIPE
    )
    assert server.stdout is not None
    assert server.stdout.readline() == b"listening\n"
    return address


def reach(address: str, timeout_s: float = 10.0) -> bool:
    """Whether this process (in the root namespace) gets the server's hello."""
    try:
        with socket.create_connection((address, PORT), timeout=timeout_s) as connection:
            return connection.recv(16) == b"hello"
    except OSError:
        return False


def reach_from(lab: Lab, host: str, address: str) -> bool:
    """Whether a process on `host` gets the server's hello."""
    probe = (
        "import socket, sys\n"
        "try:\n"
        "    c = socket.create_connection((sys.argv[1], int(sys.argv[2])), timeout=10)\n"
        "    sys.exit(0 if c.recv(16) == b'hello' else 1)\n"
        "except OSError:\n"
        "    sys.exit(1)\n"
    )
    return lab.run_in(host, [sys.executable, "-c", probe, address, str(PORT)]).wait() == 0


def test_hosts_reach_their_neighbours_and_the_far_side_only_through_forwarding(lab: Lab) -> None:
    router = serve(lab, "router", ROOT)
    rig = serve(lab, "rig", "router")
    assert reach(router)
    assert reach_from(lab, "rig", serve(lab, "router", "rig"))
    assert not reach(rig, REACH_TIMEOUT_S)
    lab.set_forwarding("router", True)
    assert reach(rig)
    lab.set_forwarding("router", False)
    assert not reach(rig, REACH_TIMEOUT_S)
    assert [link.subnet.prefixlen for link in lab.links] == [30, 30]
    assert all(lab.netns(host) is None or lab.run_id in str(lab.netns(host)) for host in lab.hosts)


def test_a_partition_cuts_the_link_both_ways_until_it_heals(lab: Lab) -> None:
    if lab.kind is LinkKind.VETH and not kernel_has_netem():
        pytest.skip("the kernel has no netem (CONFIG_NET_SCH_NETEM): veth links cannot be cut")
    router = serve(lab, "router", ROOT)
    here = serve(lab, ROOT, "router")
    toward_rig = serve(lab, "router", "rig")
    dev = lab.dev(ROOT, "router")
    lab.partition(dev)
    assert not reach(router, REACH_TIMEOUT_S)
    assert not reach_from(lab, "router", here)
    assert reach_from(lab, "rig", toward_rig), "the other link was cut too"
    lab.heal(dev)
    assert reach(router)
    assert reach_from(lab, "router", here)


def test_a_bad_netem_spec_changes_nothing(lab: Lab) -> None:
    if lab.kind is LinkKind.VETH and not kernel_has_netem():
        pytest.skip("the kernel has no netem (CONFIG_NET_SCH_NETEM)")
    router = serve(lab, "router", ROOT)
    dev = lab.dev(ROOT, "router")
    with pytest.raises(ValueError, match="'lose' is not understood"):
        lab.netem(dev, "lose 100%")
    with pytest.raises(ValueError, match="no device 'eth0' in this lab"):
        lab.netem("eth0", "loss 100%")
    assert reach(router)


def fail_inside_a_lab(kind: LinkKind, made: dict[str, Any]) -> None:
    """Build a lab, start processes in it, note what it made in `made`, and fail."""
    with network_lab(["rig", "router"], [("rig", "router"), (ROOT, "router")], kind) as lab:
        serve(lab, "router", ROOT)
        made["sleeper"] = lab.run_in("rig", [sys.executable, "-c", "import time; time.sleep(600)"])
        made["lab"] = lab
        made["namespaces"] = [lab.netns(host) for host in lab.hosts if host != ROOT]
        made["root_devices"] = [lab.dev(ROOT, "router")]
        assert set(made["namespaces"]) <= set(list_namespaces())
        raise RuntimeError("the test failed")


def test_nothing_is_left_behind_even_when_the_test_fails(kind: LinkKind) -> None:
    made: dict[str, Any] = {}
    with pytest.raises(RuntimeError, match="the test failed"):
        fail_inside_a_lab(kind, made)
    lab: Lab = made["lab"]
    assert made["sleeper"].poll() is not None
    assert not set(made["namespaces"]) & set(list_namespaces())
    assert not [dev for dev in made["root_devices"] if Path(f"/sys/class/net/{dev}").exists()]
    assert not lab.marker.exists()
    assert all(process.poll() is not None for process in lab.processes)


def test_a_crashed_run_s_namespaces_are_removed_only_when_safe() -> None:
    try:
        check_lab_possible(None)
    except LabUnavailableError as reason:
        pytest.skip(f"no network lab: {reason}")
    gone = subprocess.Popen([sys.executable, "-c", "pass"])
    gone.wait()
    run_id = os.urandom(3).hex()
    empty, busy, alive = (f"{PREFIX}{run_id}-{n}" for n in ("empty", "busy", "alive"))
    for netns in (empty, busy, alive):
        subprocess.run(["ip", "netns", "add", netns], check=True)
    resident = subprocess.Popen(["ip", "netns", "exec", busy, "sleep", "600"])
    MARKER_DIR.mkdir(mode=0o700, exist_ok=True)
    crashed = MARKER_DIR / f"{run_id}.json"
    running = MARKER_DIR / f"{run_id}-alive.json"
    # The crashed run's process is gone (start_ticks 0 matches no process); this one runs.
    crashed.write_text(
        json.dumps({"pid": gone.pid, "start_ticks": 0, "namespaces": [empty, busy]}).replace(
            "}", ', "root_devices": []}'
        )
    )
    own_start = Path(f"/proc/{os.getpid()}/stat").read_text().rsplit(")", 1)[1].split()[19]
    marker = {"pid": os.getpid(), "start_ticks": int(own_start), "namespaces": [alive]}
    running.write_text(json.dumps({**marker, "root_devices": []}))
    try:
        kept = sweep_stale_labs()
        left = list_namespaces()
        assert empty not in left
        assert busy in left, "a namespace with a process in it was removed"
        assert kept == [busy]
        assert alive in left, "a running lab's namespace was removed"
        assert crashed.exists(), "the marker of what was kept went"
    finally:
        resident.kill()
        resident.wait()
        crashed.unlink(missing_ok=True)
        running.unlink(missing_ok=True)
        for netns in (empty, busy, alive):
            subprocess.run(["ip", "netns", "del", netns], check=False, capture_output=True)
    assert not [n for n in list_namespaces() if run_id in n]
