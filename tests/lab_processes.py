"""A lab on loopback for the access-control tests: `biartic lab init` into a temporary
directory, `biartic router` with its file, servers with the rig's file, and Zenoh
sessions opened from the operator's and observer's files."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import zenoh

from contract.bus_files import load_zenoh_config_file
from lab.lab_init import LabPlan, init_lab
from tests.bus_helpers import free_port
from tests.child_stderr import StderrLines
from tests.process_helpers import WALKING_STALL_LIMIT, stop_process

START_TIMEOUT_S = 60.0


@dataclass(frozen=True)
class Lab:
    directory: Path
    plan: LabPlan
    local_ports: dict[str, int]
    """Each rig's loopback port, where its console and recorder connect."""

    def rig_toml(self, rig: str) -> Path:
        return self.directory / f"{self.plan.rig_file_stem(rig)}.toml"

    def client_file(self, role: str) -> Path:
        return self.directory / f"{role}.json5"

    def session(self, role: str) -> zenoh.Session:
        return zenoh.open(load_zenoh_config_file(self.client_file(role)))


def make_lab(directory: Path, rigs: tuple[str, ...] = ("demo",)) -> Lab:
    """A lab whose router listens on a free loopback port; each rig's own loopback
    listener moved to a free port too (lab init writes 7447, the embedded default's)."""
    plan = LabPlan(directory, ("127.0.0.1",), rigs, port=free_port())
    init_lab(plan)
    ports: dict[str, int] = {}
    for rig in rigs:
        path = directory / f"{plan.rig_file_stem(rig)}.json5"
        config = json.loads(path.read_text())
        ports[rig] = free_port()
        config["listen"]["endpoints"] = [f"tcp/127.0.0.1:{ports[rig]}"]
        path.write_text(json.dumps(config, indent=2))
    return Lab(directory, plan, ports)


def _popen(argv: list[str]) -> tuple[subprocess.Popen[bytes], StderrLines]:
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1")
    process = subprocess.Popen(argv, env=env, stderr=subprocess.PIPE, stdout=subprocess.DEVNULL)
    return process, StderrLines(process, START_TIMEOUT_S)


@contextmanager
def running_router(lab: Lab) -> Iterator[StderrLines]:
    argv = [
        sys.executable, "-m", "biartic", "router", "--config", str(lab.directory / "router.toml"),
        "--listen", lab.plan.router_endpoints[0],
    ]  # fmt: skip
    process, lines = _popen(argv)
    try:
        lines.wait_line(r"biartic router: listening on")
        yield lines
    finally:
        stop_process(process)


@contextmanager
def running_lab_server(lab: Lab, rig: str, *extra: str) -> Iterator[StderrLines]:
    argv = [
        sys.executable, "-m", "biartic", "server", "--config", str(lab.rig_toml(rig)),
        *WALKING_STALL_LIMIT, *extra,
    ]  # fmt: skip
    process, lines = _popen(argv)
    try:
        lines.wait_line(rf"biartic server: rig '{rig}'")
        yield lines
    finally:
        stop_process(process)
