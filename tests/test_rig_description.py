"""One parameter table, and the rig's description on the bus.

The table (server/params.py) is what every range comes from: a table with a narrower
kappa is injected into a real control server through its options (`RigSpec`), and a
real console against it builds its kappa slider over the narrower range, as the
websocket frames of a browser's page carry it, while the server rejects a set beyond
it. The server's `description` queryable answers a `RigDescription` equal to the device
parameters. The table's own rules are checked as pure functions.
"""

from __future__ import annotations

import dataclasses
import math
import multiprocessing
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass

import msgspec
import pytest
import viser
import zenoh

from bench.viser_frames import decode_frame
from console.app import Console, ConsoleOptions
from contract.bus import RigKeys, zenoh_config
from contract.description import RigDescription, Segments
from contract.experiments import ExperimentName
from contract.messages import TelemetrySample
from drivers.params.ankle_prosthesis import AnkleProsthesisParams
from drivers.params.bowden_actuator import BowdenActuatorParams
from drivers.sim.wearer_params import WearerParams
from server.app import ControlServer, ServerOptions
from server.description import describe_rig
from server.params import (
    PARAM_TABLE,
    ControlParams,
    ParamSpec,
    ParamTable,
    ParamUpdateError,
    apply_update,
    describe,
)
from server.rig_spec import RigSpec
from server.simulate import SIMULATION_RANGES, SimulationConfig, SimulationConfigError
from tests.bus_helpers import free_port
from tests.process_helpers import START_TIMEOUT_S, wait_until

RIG = "table"
KAPPA_MIN, KAPPA_MAX = 0.1, 0.6


def _narrowed(table: ParamTable, name: str, low: float, high: float) -> ParamTable:
    specs = tuple(
        dataclasses.replace(spec, min=low, max=high) if spec.name == name else spec
        for spec in table.specs
    )
    return ParamTable(specs)


LAB_TABLE = _narrowed(PARAM_TABLE, "kappa", KAPPA_MIN, KAPPA_MAX)
"""A lab that allows kappa only in [0.1, 0.6]."""


# --- the table, pure --------------------------------------------------------------------


def test_control_params_take_their_defaults_and_checks_from_the_table() -> None:
    defaults = ControlParams()
    for spec in PARAM_TABLE.specs:
        assert getattr(defaults, spec.name) == spec.default
        with pytest.raises(ValueError, match=spec.name):
            ControlParams(**{spec.name: spec.max + 1.0})
    assert {f.name for f in dataclasses.fields(ControlParams)} == set(PARAM_TABLE.by_name)
    assert PARAM_TABLE.defaults() == defaults


def test_describe_carries_the_whole_table_entry() -> None:
    described = describe(ControlParams(), {"kappa": 0.25}, LAB_TABLE)
    assert list(described) == [spec.name for spec in LAB_TABLE.specs]
    kappa = described["kappa"]
    assert (kappa.min, kappa.max, kappa.applied) == (KAPPA_MIN, KAPPA_MAX, 0.25)
    assert (kappa.label, kappa.step, kappa.default, kappa.slew_per_s) == (
        "Allocation κ",
        0.01,
        0.3,
        0.5,
    )
    assert described["user_mass_kg"].widget == "number"
    assert described["user_mass_kg"].applied is None  # applied at once: never slewed


def test_an_update_is_checked_against_the_rigs_table() -> None:
    assert apply_update(ControlParams(), {"kappa": 0.8}).kappa == 0.8
    with pytest.raises(ParamUpdateError) as caught:
        apply_update(ControlParams(), {"kappa": 0.8}, LAB_TABLE)
    assert caught.value.problems == {"kappa": "0.8 is outside [0.1, 0.6]"}


def test_a_rig_table_may_narrow_the_controllers_ranges_never_widen_them() -> None:
    assert LAB_TABLE.narrowing_problems(PARAM_TABLE) == {}
    wide = _narrowed(PARAM_TABLE, "user_mass_kg", 20.0, 200.0)
    assert set(wide.narrowing_problems(PARAM_TABLE)) == {"user_mass_kg"}
    with pytest.raises(ParamUpdateError):
        ControlServer(ServerOptions(spec=RigSpec(rig=RIG, param_table=wide)))
    too_high = RigSpec(rig=RIG, params=ControlParams(kappa=0.9), param_table=LAB_TABLE)
    with pytest.raises(ParamUpdateError, match="kappa"):
        ControlServer(ServerOptions(spec=too_high))


@pytest.mark.parametrize(
    "change",
    [{"min": 2.0}, {"default": math.nan}, {"step": 0.0}, {"slew_per_s": 0.0}, {"widget": "knob"}],
)
def test_a_table_entry_that_cannot_be_shown_or_enforced_is_refused(
    change: dict[str, object],
) -> None:
    with pytest.raises(ValueError, match="kappa"):
        dataclasses.replace(PARAM_TABLE["kappa"], **change)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="twice"):
        ParamTable((PARAM_TABLE["kappa"], PARAM_TABLE["kappa"]))


def test_simulate_checks_its_arguments_with_the_table() -> None:
    spec: ParamSpec = PARAM_TABLE["gait_speed_m_s"]
    assert SIMULATION_RANGES["speed_m_s"] == (spec.min, spec.max, spec.unit)
    assert SimulationConfig().kappa == PARAM_TABLE["kappa"].default
    with pytest.raises(SimulationConfigError, match=r"outside \[30, 200\] kg"):
        SimulationConfig(mass_kg=PARAM_TABLE["user_mass_kg"].max + 1.0)


def test_the_contracts_nominal_geometry_is_the_nominal_devices_and_wearer() -> None:
    """The console's fallback for a rig without a description is the nominal rig, and
    the contract's segments are the simulated wearer's."""
    nominal = describe_rig(AnkleProsthesisParams(), BowdenActuatorParams(), Segments())
    assert RigDescription(experiments=nominal.experiments) == nominal
    assert [e.name for e in nominal.experiments] == list(ExperimentName)
    assert RigDescription().experiments == []  # a replay, an older server: none to run
    wearer = WearerParams()
    assert (Segments().thigh_length_m, Segments().shank_length_m) == (
        wearer.thigh_length_m,
        wearer.shank_length_m,
    )


# --- a real server and a real console ---------------------------------------------------


def _serve(options: ServerOptions) -> None:
    """The server process: the injected options, nothing else."""
    raise SystemExit(ControlServer(options).run())


@dataclass
class Served:
    endpoint: str
    session: zenoh.Session
    keys: RigKeys

    def get(self, key: str, payload: bytes | None = None) -> tuple[bool, bytes]:
        for reply in self.session.get(key, payload=payload, attachment=b"test", timeout=10.0):
            if reply.ok is not None:
                return True, reply.ok.payload.to_bytes()
            assert reply.err is not None
            return False, reply.err.payload.to_bytes()
        raise AssertionError(f"no reply from {key}")


@pytest.fixture(scope="module")
def served() -> Iterator[Served]:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    spec = RigSpec(rig=RIG, param_table=LAB_TABLE, realtime=False)
    options = ServerOptions(spec=spec, listen=(endpoint,))
    process = multiprocessing.get_context("spawn").Process(target=_serve, args=(options,))
    process.start()
    session = zenoh.open(zenoh_config(connect=[endpoint]))
    keys = RigKeys(RIG)
    try:

        def alive() -> bool:
            assert process.is_alive(), f"the server exited with {process.exitcode}"
            return any(r.ok is not None for r in session.liveliness().get(keys.alive, timeout=1.0))

        wait_until(alive, START_TIMEOUT_S, "the server's liveliness token")
        yield Served(endpoint, session, keys)
    finally:
        process.terminate()  # SIGTERM: the server stops its rig and returns
        process.join(15.0)
        if process.is_alive():
            process.kill()
            process.join()
        session.close()  # type: ignore[no-untyped-call]


class _Page:
    """What a browser's page receives from the console: a viser websocket client."""

    def __init__(self, port: int) -> None:
        from websockets.sync.client import connect  # noqa: PLC0415
        from websockets.typing import Subprotocol  # noqa: PLC0415

        protocol = Subprotocol(f"viser-v{viser.__version__}")
        self.socket = connect(f"ws://127.0.0.1:{port}", subprotocols=[protocol])
        self.props: dict[str, dict[str, object]] = {}
        """label -> the props of the newest GUI component of that label."""
        # viser counts a client as connected at its first camera message, as a page sends
        camera = {
            "type": "ViewerCameraMessage", "wxyz": (1.0, 0.0, 0.0, 0.0),
            "position": (0.0, -3.0, 1.0), "fov": 1.0, "near": 0.01, "far": 100.0,
            "image_height": 900, "image_width": 1400, "look_at": (0.0, 0.0, 0.5),
            "up_direction": (0.0, 0.0, 1.0),
        }  # fmt: skip
        self.socket.send(msgspec.msgpack.encode(camera))

    def read(self, seconds: float) -> bool:
        deadline = time.monotonic() + seconds
        while (left := deadline - time.monotonic()) > 0:
            try:
                frame = self.socket.recv(timeout=left)
            except TimeoutError:
                break
            if not isinstance(frame, bytes):
                continue
            for message in decode_frame(frame).messages:
                props = message.get("props")
                if "uuid" in message and isinstance(props, dict) and "label" in props:
                    self.props[str(props["label"])] = props
        return True

    def slider_range(self, label: str) -> tuple[object, object] | None:
        props = self.props.get(label)
        return None if props is None else (props.get("min"), props.get("max"))

    def close(self) -> None:
        self.socket.close()


@pytest.mark.slow
def test_the_consoles_slider_follows_the_servers_table(served: Served) -> None:
    port = free_port()
    console = Console(ConsoleOptions(rig=RIG, connect=(served.endpoint,), port=port))
    runner = threading.Thread(target=console.run, daemon=True)
    runner.start()
    page = _Page(port)
    try:
        # what the page is sent: the kappa slider over the lab's range, not [0, 1]
        wait_until(
            lambda: page.read(0.3) and page.slider_range("Allocation κ") == (KAPPA_MIN, KAPPA_MAX),
            30.0,
            "the kappa slider over the lab's range",
        )
        assert page.slider_range("Gait speed [m/s]") == (0.3, 2.0)  # the rest as nominal
        # and the console's own handle of it, in this process
        (operator,) = console.operators.values()
        kappa = operator.controls.inputs["kappa"]
        assert isinstance(kappa, viser.GuiSliderHandle)
        assert (kappa.min, kappa.max, kappa.step) == (KAPPA_MIN, KAPPA_MAX, 0.01)
        # the server decides: a set beyond the lab's range is refused, inside it taken
        refused = console.rig.params({"kappa": 0.8})
        assert not refused.ok
        assert refused.error == "kappa: 0.8 is outside [0.1, 0.6]"
        ok, body = served.get(served.keys.params, b'{"kappa": 0.8}')
        assert not ok
        assert msgspec.json.decode(body)["fields"] == {"kappa": "0.8 is outside [0.1, 0.6]"}
        taken = console.rig.params({"kappa": 0.55})
        assert taken.ok
        assert taken.values["kappa"] == 0.55
    finally:
        page.close()
        console.stop()
        runner.join(5.0)
        console.close()
        served.get(served.keys.params, b'{"kappa": 0.3}')


@pytest.mark.slow
def test_the_description_is_the_rigs_device_parameters(served: Served) -> None:
    ok, body = served.get(served.keys.description)
    assert ok
    description = msgspec.json.decode(body, type=RigDescription)
    ankle, bowden, wearer = AnkleProsthesisParams(), BowdenActuatorParams(), WearerParams()
    assert description == describe_rig(ankle, bowden, Segments())
    geometry = description.geometry
    assert description.rig_type == "bypass"
    assert (geometry.knee_lever_arm_m, geometry.ankle_lever_arm_m) == (
        bowden.knee_lever_arm_m,
        bowden.ankle_lever_arm_m,
    )
    assert (geometry.ankle_min_rad, geometry.ankle_max_rad) == (
        ankle.ankle_min_rad,
        ankle.ankle_max_rad,
    )
    segments = geometry.segments
    assert (segments.thigh_length_m, segments.shank_length_m) == (
        wearer.thigh_length_m,
        wearer.shank_length_m,
    )
    # M_B = r_ankle F_B is plotted with this rig's lever arm
    (cable,) = [s for g in description.plots for s in g.series if s.label == "M_B"]
    assert (cable.field, cable.scale) == ("bowden_force_N", bowden.ankle_lever_arm_m)
    fields = {s.field for g in description.plots for s in g.series}
    assert fields <= set(TelemetrySample.__struct_fields__)
