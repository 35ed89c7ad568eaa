"""The lab network of docs/lab-network.md inside this machine, with biartic's own
processes: a lab of network namespaces (tests/netns_lab.py) and the files of `biartic lab
init`, for tests/test_netns_lab_network.py.

Three hosts, as a lab has them:

    A  `control`  the control PC: `biartic server --config rig.toml` (its peer listens on
                  tcp/127.0.0.1 for what runs beside it, a RigWatch here)
    B  `router`   `biartic router --config router.toml`, on both links
    C  ROOT       the operator's laptop: `biartic console --zenoh-config operator.json5`,
                  a recorder, the test's own sessions and a browser on 127.0.0.1

A and C each have one link, to B: everything between them crosses the router, over TLS
with the certificates lab init wrote for the router's two addresses (one per link, both
in its certificate). Lab init lists every router address in every file, in order; each
host's files are rewritten to name the one on its own link, as a lab whose machines sit
on different networks would edit them, and each rig's loopback listener gets a port of
its own, so two servers share the control PC.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import zenoh

from contract.bus import RigKeys
from contract.bus_files import load_zenoh_config_file
from lab.lab_init import LabPlan, init_lab
from tests.child_stderr import StderrLines
from tests.netns_lab import ROOT, Lab
from tests.netns_rig_watch import RigWatch
from tests.process_helpers import START_TIMEOUT_S, WALKING_STALL_LIMIT, stop_process

CONTROL = "control"
ROUTER = "router"
HOSTS = (CONTROL, ROUTER)
LINKS = ((CONTROL, ROUTER), (ROOT, ROUTER))
ROUTER_PORT = 7447
FIRST_RIG_PORT = 7447
"""The first rig's loopback listener on the control PC (lab init's); the next ones count up."""
QUERY_TIMEOUT_S = 10.0


@dataclass
class LabNetwork:
    """A lab of namespaces with lab init's files in `directory`, rewritten per host."""

    lab: Lab
    directory: Path
    plan: LabPlan
    rig_ports: dict[str, int]

    @classmethod
    def create(cls, lab: Lab, directory: Path, rigs: tuple[str, ...]) -> LabNetwork:
        addresses = (lab.address(ROUTER, CONTROL), lab.address(ROUTER, ROOT))
        plan = LabPlan(directory, addresses, rigs, port=ROUTER_PORT)
        init_lab(plan)
        network = cls(lab, directory, plan, {})
        for index, rig in enumerate(rigs):
            port = FIRST_RIG_PORT + index
            network.rig_ports[rig] = port
            _rewrite(
                directory / f"{plan.rig_file_stem(rig)}.json5",
                connect=network.router_endpoint(CONTROL),
                listen=f"tcp/127.0.0.1:{port}",
            )
        for role in ("operator", "observer"):
            _rewrite(directory / f"{role}.json5", connect=network.router_endpoint(ROOT))
        return network

    def router_endpoint(self, host: str) -> str:
        """The router's TLS endpoint on `host`'s link."""
        return f"tls/{self.lab.address(ROUTER, host)}:{ROUTER_PORT}"

    @property
    def operator_devs(self) -> tuple[str, str]:
        """Both ends of the operator's link (C's, the router's)."""
        return self.lab.dev(ROOT, ROUTER), self.lab.dev(ROUTER, ROOT)

    def rig_toml(self, rig: str) -> Path:
        return self.directory / f"{self.plan.rig_file_stem(rig)}.toml"

    def client_file(self, role: str) -> Path:
        return self.directory / f"{role}.json5"

    def session(self, role: str) -> zenoh.Session:
        """A session of this process (on C) from the role's file, as a lab's script opens it."""
        return zenoh.open(load_zenoh_config_file(self.client_file(role)))

    # processes --------------------------------------------------------------------------

    def start(self, host: str, argv: list[str]) -> StderrLines:
        """`biartic ARGV...` on `host`; the lab ends it at the latest when it closes."""
        env = dict(os.environ, OPENBLAS_NUM_THREADS="1")
        process = self.lab.run_in(
            host,
            [sys.executable, "-m", "biartic", *argv],
            env=env,
            stderr=subprocess.PIPE,
            stdout=subprocess.DEVNULL,
        )
        return StderrLines(process, START_TIMEOUT_S)

    def start_router(self) -> StderrLines:
        router = self.start(ROUTER, ["router", "--config", str(self.directory / "router.toml")])
        router.wait_line(r"biartic router: listening on")
        return router

    def start_server(self, rig: str) -> StderrLines:
        """The rig's server on the control PC, from the rig file as lab init wrote it."""
        argv = ["server", "--config", str(self.rig_toml(rig)), *WALKING_STALL_LIMIT]
        server = self.start(CONTROL, argv)
        server.wait_line(rf"biartic server: rig '{rig}'")
        return server

    def watch(self, rig: str) -> RigWatch:
        """The rig as its control PC sees it, from beside its server (started already)."""
        endpoint = f"tcp/127.0.0.1:{self.rig_ports[rig]}"
        watch = RigWatch.start(self.lab, CONTROL, rig, endpoint)
        watch.wait_status(lambda status: True, "status on the control PC")
        return watch

    def start_console(self, rig: str, port: int) -> StderrLines:
        """An operator's console on the operator's laptop, its page on 127.0.0.1:`port`."""
        argv = [
            "console", "--rig", rig, "--zenoh-config", str(self.client_file("operator")),
            "--port", str(port),
        ]  # fmt: skip
        console = self.start(ROOT, argv)
        console.wait_line(r"biartic console: http://127\.0\.0\.1")
        return console

    def start_recorder(self, rig: str, out: Path) -> StderrLines:
        """A recorder on the operator's laptop, far from the server: what it gets crossed
        both links and the router."""
        argv = [
            "record", "--rig", rig, "--zenoh-config", str(self.client_file("operator")),
            "--out", str(out),
        ]  # fmt: skip
        recorder = self.start(ROOT, argv)
        recorder.wait_line(r"biartic record: rig")
        return recorder


def stop(process: StderrLines) -> None:
    """Ctrl-C to one of the lab's processes, as an operator would end it."""
    stop_process(process.process)


def _rewrite(path: Path, connect: str, listen: str | None = None) -> None:
    """The file's connect endpoints (and listen endpoints), everything else as it was."""
    config = json.loads(path.read_text())
    config["connect"]["endpoints"] = [connect]
    if listen is not None:
        config["listen"]["endpoints"] = [listen]
    path.write_text(json.dumps(config, indent=2) + "\n")  # the file keeps its 0600


def ask(session: zenoh.Session, key: str, payload: object | None = None) -> list[dict[str, object]]:
    """Every reply's JSON (an error reply's too); empty when the request never got an answer,
    which is what the router's access control does to a request it refuses."""
    body = None if payload is None else json.dumps(payload).encode()
    answers = []
    for reply in session.get(key, payload=body, attachment=b"test", timeout=QUERY_TIMEOUT_S):
        sample = reply.ok if reply.ok is not None else reply.err
        assert sample is not None
        decoded = json.loads(sample.payload.to_bytes())
        assert isinstance(decoded, dict)
        answers.append(decoded)
    return answers


def command(session: zenoh.Session, rig: str, name: str) -> dict[str, object]:
    """One command from an operator's session, which the server must answer."""
    (reply,) = ask(session, RigKeys(rig).command, {"command": name})
    return reply


def kappa(session: zenoh.Session, rig: str) -> float:
    (params,) = ask(session, RigKeys(rig).params)
    value = params["kappa"]
    assert isinstance(value, dict)
    return float(value["value"])
