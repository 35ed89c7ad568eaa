"""A small Zenoh publisher of a robot's messages, and a viser page's websocket client,
for the console's tests of the test robot (tests/test_console_testrobot.py).

`Bus` serves rigs on a real Zenoh session on loopback: each `BusRig` publishes the
status, description and telemetry a robot's server sends and answers its command
queries; `Page` is what a browser's page receives from the console.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field

import msgspec
import numpy as np
import pytest
import viser
import zenoh

from bench.viser_frames import decode_frame
from contract.bus import RigKeys, zenoh_config
from contract.description import RigDescription
from contract.messages import Reply, Status, TelemetrySample
from contract.testrobot import (
    RobotGeometry,
    RobotSample,
)
from tests.bus_helpers import free_port

NAN = float("nan")
TABLE_1 = RobotGeometry()
OTHER_ROBOT = RobotGeometry(
    thigh_length_m=0.40, shank_length_m=0.50, standoff_m=1.05, carriage_travel_m=(-0.05, 0.25)
)
"""Another robot as its server would describe it: other links, belt and travel."""
GEOMETRIES = pytest.mark.parametrize("g", [TABLE_1, OTHER_ROBOT], ids=["table-1", "other"])

SAMPLE = RobotSample(
    seq=1,
    t_s=0.001,
    gait_phase=0.2,
    stance=False,
    carriage_ref_m=0.03,
    carriage_m=0.03,
    thigh_angle_ref_rad=1.3,
    thigh_angle_rad=1.3,
    knee_angle_rad=0.4,
    ground_force_N=0.0,
    vertical_voltage_V=-0.6,
    rotary_voltage_V=1.0,
    vertical_bias_m=0.0,
    treadmill_speed_m_s=1.0,
)


@dataclass
class BusRig:
    """What a rig's server puts on the bus, for the console: its liveliness token, status,
    description, telemetry batches and command replies, from the test's own session.

    It says what it is told to (the sample, the state, homed) and records the commands;
    it decides nothing but what a server refuses outright (start before homing)."""

    session: zenoh.Session
    keys: RigKeys
    description: RigDescription
    status: Status
    sample: TelemetrySample | RobotSample
    commands: list[str] = field(default_factory=list)
    lock: threading.Lock = field(default_factory=threading.Lock)
    stop: threading.Event = field(default_factory=threading.Event)

    def set(self, **changes: object) -> None:
        with self.lock:
            for name, value in changes.items():
                setattr(self, name, value)

    def _on_description(self, query: zenoh.Query) -> None:
        query.reply(self.keys.description, msgspec.json.encode(self.description))

    def _on_command(self, query: zenoh.Query) -> None:
        payload = query.payload
        request = msgspec.json.decode(b"{}" if payload is None else payload.to_bytes())
        name = str(request["command"])
        with self.lock:
            self.commands.append(name)
            status = self.status
        refused = name == "start" and status.drivers.get("homed") == "no"
        reply = Reply(ok=not refused, state=status.state, error="not homed" if refused else "")
        query.reply(self.keys.command, msgspec.json.encode(reply))

    def publish(self) -> None:
        """Status every 0.1 s, a batch of ten samples every 10 ms (the sample's tick on)."""
        seq = 0
        next_status_s = 0.0
        while not self.stop.wait(0.01):
            with self.lock:
                sample, status = self.sample, self.status
            batch = []
            for _ in range(10):
                seq += 1
                batch.append(msgspec.structs.replace(sample, seq=seq, t_s=seq * 0.001))
            self.session.put(self.keys.telemetry_batch, msgspec.json.encode(batch))
            if time.monotonic() >= next_status_s:
                next_status_s = time.monotonic() + 0.1
                self.session.put(
                    self.keys.status, msgspec.json.encode(msgspec.structs.replace(status, seq=seq))
                )


@dataclass
class Bus:
    """The test's Zenoh session, listening on loopback, and the rigs it speaks for."""

    endpoint: str
    session: zenoh.Session
    rigs: list[BusRig] = field(default_factory=list)
    publishers: list[threading.Thread] = field(default_factory=list)
    declared: list[object] = field(default_factory=list)
    """Kept: a declaration the session no longer references is undeclared."""

    def rig(
        self,
        name: str,
        description: RigDescription,
        status: Status,
        sample: TelemetrySample | RobotSample,
    ) -> BusRig:
        rig = BusRig(self.session, RigKeys(name), description, status, sample)
        self.declared += [
            self.session.declare_queryable(rig.keys.description, rig._on_description),
            self.session.declare_queryable(rig.keys.command, rig._on_command),
            self.session.liveliness().declare_token(rig.keys.alive),
        ]
        publisher = threading.Thread(target=rig.publish, daemon=True)
        publisher.start()
        self.rigs.append(rig)
        self.publishers.append(publisher)
        return rig


@contextmanager
def serving_bus() -> Iterator[Bus]:
    """A Zenoh session listening on a free loopback port, its rigs stopped at the end."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    session = zenoh.open(zenoh_config(listen=[endpoint]))
    served = Bus(endpoint, session)
    try:
        yield served
    finally:
        for rig in served.rigs:
            rig.stop.set()
        for publisher in served.publishers:
            publisher.join(5.0)  # its last put, before the session closes under it
        session.close()  # type: ignore[no-untyped-call]


class Page:
    """What a browser's page receives from the console: a viser websocket client that
    keeps every GUI component's props (by uuid) and every scene node's pose (by name)."""

    def __init__(self, port: int) -> None:
        from websockets.sync.client import connect  # noqa: PLC0415
        from websockets.typing import Subprotocol  # noqa: PLC0415

        protocol = Subprotocol(f"viser-v{viser.__version__}")
        self.socket = connect(f"ws://127.0.0.1:{port}", subprotocols=[protocol])
        self.gui: dict[str, dict[str, object]] = {}
        self.kinds: dict[str, str] = {}
        self.positions: dict[str, np.ndarray] = {}
        self.wxyzs: dict[str, np.ndarray] = {}
        self.nodes: set[str] = set()
        # viser counts a client as connected at its first camera message, as a page sends
        camera = {
            "type": "ViewerCameraMessage", "wxyz": (1.0, 0.0, 0.0, 0.0),
            "position": (0.0, -3.0, 1.0), "fov": 1.0, "near": 0.01, "far": 100.0,
            "image_height": 900, "image_width": 1400, "look_at": (0.0, 0.0, 0.5),
            "up_direction": (0.0, 0.0, 1.0),
        }  # fmt: skip
        self.socket.send(msgspec.msgpack.encode(camera))

    def read(self, seconds: float = 0.2) -> bool:
        deadline = time.monotonic() + seconds
        while (left := deadline - time.monotonic()) > 0:
            try:
                frame = self.socket.recv(timeout=left)
            except TimeoutError:
                break
            if isinstance(frame, bytes):
                for message in decode_frame(frame).messages:
                    self._take(message)
        return True

    def _take(self, message: dict[str, object]) -> None:
        kind = str(message.get("type", ""))
        props, name = message.get("props"), message.get("name")
        if "uuid" in message and isinstance(props, dict):
            uuid = str(message["uuid"])
            self.gui[uuid] = dict(props)
            self.kinds[uuid] = kind
        elif kind == "GuiUpdateMessage" and str(message["uuid"]) in self.gui:
            updates = message["updates"]
            assert isinstance(updates, dict)
            self.gui[str(message["uuid"])].update(updates)
        elif kind == "GuiRemoveMessage":
            self.gui.pop(str(message["uuid"]), None)
        elif isinstance(name, str):
            if kind == "SetPositionMessage":
                self.positions[name] = np.asarray(message["position"], float)
            elif kind == "SetOrientationMessage":
                self.wxyzs[name] = np.asarray(message["wxyz"], float)
            elif kind == "RemoveSceneNodeMessage":
                self.nodes.discard(name)
                for known in list(self.nodes):
                    if known.startswith(name + "/"):
                        self.nodes.discard(known)
            elif isinstance(props, dict) or "wxyz" in message:
                self.nodes.add(name)
                if "position" in message:
                    self.positions[name] = np.asarray(message["position"], float)
                if "wxyz" in message:
                    self.wxyzs[name] = np.asarray(message["wxyz"], float)

    def labelled(self, label: str) -> list[dict[str, object]]:
        return [props for props in self.gui.values() if props.get("label") == label]

    def visible(self, label: str) -> bool:
        return any(props.get("visible", True) for props in self.labelled(label))

    def uuid(self, label: str) -> str:
        (uuid,) = [u for u, props in self.gui.items() if props.get("label") == label]
        return uuid

    def click(self, label: str) -> None:
        update = {"type": "GuiUpdateMessage", "uuid": self.uuid(label), "updates": {"value": True}}
        self.socket.send(msgspec.msgpack.encode(update))

    def plot_titles(self) -> list[str]:
        return [
            str(props.get("title"))
            for uuid, props in self.gui.items()
            if self.kinds[uuid] == "GuiUplotMessage"
        ]

    def plot(self, title: str) -> dict[str, object]:
        """The props of the plot of this title, its data as last sent."""
        (props,) = [
            props
            for uuid, props in self.gui.items()
            if self.kinds[uuid] == "GuiUplotMessage" and props.get("title") == title
        ]
        return props

    def pose(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        identity = np.array([1.0, 0.0, 0.0, 0.0])
        return self.positions.get(name, np.zeros(3)), self.wxyzs.get(name, identity)

    def close(self) -> None:
        self.socket.close()
