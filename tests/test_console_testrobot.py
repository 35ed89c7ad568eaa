"""The console draws and steers the hip test robot (console/robot_scene.py and the
rig-type-generic console).

The drawing's geometry is checked against the plant's own kinematics (the load cell of
eq. (5), drivers/sim/testrobot/model.py) and the scene through the values its handles
send. Then a real console, in this process, follows a rig of type `testrobot` on a real
Zenoh session on loopback: a small publisher of the messages a robot's server sends
(status, description, RobotSample telemetry, command replies). What the page is sent,
read from viser's websocket frames as a browser's page would get them, is asserted: the
carriage, thigh and shank frames at q1, q2, q3, the robot's plots with its fields, a
Home button that sends `home`, a Start disabled until the status says homed, no
Calibrate and no Identify folder; re-targeted at a bypass rig the same console draws the
leg again. In headless Chromium (Debian's `chromium`, skipped where it is not on PATH)
the robot's page renders, its Start button is disabled until the robot is homed and its
Home button sends `home`.
"""

from __future__ import annotations

import math
import shutil
import threading
from collections.abc import Callable, Iterator
from pathlib import Path

import msgspec
import numpy as np
import numpy.typing as npt
import pytest
import viser
import viser.transforms as tf

from console.app import Console, ConsoleOptions
from console.leg_scene import LegScene
from console.plot_buffer import RollingColumns
from console.plots import drawable
from console.robot_geometry import (
    GROUND_FORCE_M_PER_N,
    robot_points,
    switch_heights_m,
)
from console.robot_scene import RobotScene
from console.status_view import NOT_HOMED, details_markdown, drivers_line, status_view
from contract.description import RigDescription
from contract.messages import LoopTiming, ParamInfo, Status, TelemetrySample
from contract.rig_types import sample_fields
from contract.states import RigState
from contract.testrobot import (
    LOWER_LIMIT_SWITCH,
    ROTARY_LIMIT_SWITCH,
    UPPER_LIMIT_SWITCH,
    RobotGeometry,
    RobotSample,
    robot_plot_groups,
)
from drivers.sim.testrobot.model import load_cell_position_m
from drivers.sim.testrobot.params import TestRobotParams as PlantParams
from tests.bus_helpers import free_port
from tests.process_helpers import wait_until
from tests.robot_console_bus import Bus, Page, serving_bus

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


def _with(**changes: object) -> RobotSample:
    return msgspec.structs.replace(SAMPLE, **changes)


def _world(poses: list[tuple[np.ndarray, np.ndarray]]) -> tf.SE3:
    """Compose (position, wxyz) frames, parent first, as the browser does."""
    world = tf.SE3.identity()
    for position, wxyz in poses:
        world = world @ tf.SE3.from_rotation_and_translation(tf.SO3(wxyz), position)
    return world


def _drawn_points(
    poses: dict[str, tuple[np.ndarray, np.ndarray]], g: RobotGeometry
) -> dict[str, np.ndarray]:
    """Hip, knee and foot where the carriage, thigh and shank frames put them."""
    chain = [poses["carriage"], poses["thigh"]]
    hip = _world(chain).translation()
    thigh = _world(chain)
    knee = thigh.apply(np.array([0.0, 0.0, -g.thigh_length_m]))
    shank = _world([*chain, poses["shank"]])
    foot = shank.apply(np.array([0.0, 0.0, -g.shank_length_m]))
    return {"hip": hip, "knee": knee, "foot": foot}


# --- geometry --------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("q1", "q2", "q3"), [(0.0, math.pi / 2, 0.0), (0.05, 1.2, 0.3), (-0.08, 1.9, 1.1)]
)
def test_the_foot_is_drawn_where_the_plants_load_cell_is(q1: float, q2: float, q3: float) -> None:
    """The drawing's frames are the paper's, z0 down, mapped onto z up (eq. 2-5)."""
    plant = PlantParams()
    g = RobotGeometry(
        thigh_length_m=plant.thigh_length_m,
        shank_length_m=plant.shank_com_m + plant.load_cell_x_m,
        standoff_m=plant.standoff_m,
    )
    x0, z0 = load_cell_position_m(plant, np.array([q1, q2, q3]))
    foot = robot_points(q1, q2, q3, g)["foot"]
    np.testing.assert_allclose(foot, [x0, 0.0, plant.standoff_m - z0], atol=1e-12)
    # the plant's contact (eq. 5: Z_LC > s_z) is the drawn foot below the belt's top
    assert (z0 > plant.standoff_m) == (foot[2] < 0.0)


@GEOMETRIES
def test_the_leg_hangs_straight_at_q2_pi_half_and_swings_forward_as_q2_decreases(
    g: RobotGeometry,
) -> None:
    hanging = robot_points(0.0, math.pi / 2, 0.0, g)
    np.testing.assert_allclose(hanging["hip"], [0.0, 0.0, g.standoff_m])
    length = g.thigh_length_m + g.shank_length_m
    np.testing.assert_allclose(hanging["foot"], [0.0, 0.0, g.standoff_m - length], atol=1e-12)
    assert hanging["toe"][0] > hanging["heel"][0]
    assert hanging["toe"][2] == pytest.approx(hanging["heel"][2])
    forward = robot_points(0.0, math.pi / 2 - 0.3, 0.0, g)
    assert forward["foot"][0] > 0.2
    flexed = robot_points(0.0, math.pi / 2, 0.5, g)
    assert flexed["foot"][0] < -0.2  # knee flexion takes the foot backward
    lower = robot_points(0.1, math.pi / 2, 0.0, g)
    assert lower["hip"][2] == pytest.approx(g.standoff_m - 0.1)  # q1 grows downward


def test_the_limit_switches_sit_at_the_ends_of_the_carriages_travel() -> None:
    upper, lower = switch_heights_m(TABLE_1)
    assert upper == pytest.approx(TABLE_1.standoff_m + 0.1)
    assert lower == pytest.approx(TABLE_1.standoff_m - 0.2048)


# --- the scene --------------------------------------------------------------------------


@pytest.fixture
def viser_server() -> Iterator[viser.ViserServer]:
    server = viser.ViserServer(host="127.0.0.1", port=free_port(), verbose=False)
    try:
        yield server
    finally:
        server.stop()


@GEOMETRIES
def test_the_carriage_thigh_and_shank_follow_q1_q2_q3(
    viser_server: viser.ViserServer, g: RobotGeometry
) -> None:
    robot = RobotScene(viser_server.scene, g)
    for seq, (q1, q2, q3) in enumerate(
        [(0.0, math.pi / 2, 0.0), (0.04, 1.25, 0.2), (0.12, 1.8, 0.9), (-0.05, 1.0, 0.0)],
        start=1,
    ):
        robot.update(_with(seq=seq, carriage_m=q1, thigh_angle_rad=q2, knee_angle_rad=q3), 0.04)
        poses = robot.segment_poses
        np.testing.assert_allclose(poses["carriage"][0], [0.0, 0.0, g.standoff_m - q1])
        drawn = _drawn_points(poses, g)
        expected = robot_points(q1, q2, q3, g)
        for name in ("hip", "knee", "foot"):
            np.testing.assert_allclose(drawn[name], expected[name], atol=1e-9)


def test_another_robots_description_redraws_it_in_the_same_pose(
    viser_server: viser.ViserServer,
) -> None:
    robot = RobotScene(viser_server.scene)
    robot.update(_with(carriage_m=0.02, thigh_angle_rad=1.4, knee_angle_rad=0.5), 0.04)
    robot.set_geometry(OTHER_ROBOT)
    assert robot.geometry == OTHER_ROBOT
    drawn = _drawn_points(robot.segment_poses, OTHER_ROBOT)
    np.testing.assert_allclose(drawn["foot"], robot_points(0.02, 1.4, 0.5, OTHER_ROBOT)["foot"])


def test_the_ground_force_is_an_arrow_up_from_the_foot_scaled_by_F_GV(
    viser_server: viser.ViserServer,
) -> None:
    robot = RobotScene(viser_server.scene)
    robot.update(_with(ground_force_N=0.0), 0.04)
    assert _arrow(robot) is None
    lengths: list[float] = []
    for seq, force in enumerate((100.0, 450.0), start=2):
        robot.update(_with(seq=seq, stance=True, ground_force_N=force), 0.04)
        arrow = _arrow(robot)
        assert arrow is not None
        start, end = arrow[0].astype(float)
        foot = robot.joint_positions["foot"]
        np.testing.assert_allclose(start[[0, 2]], foot[[0, 2]], atol=1e-6)
        assert start[1] < -0.05  # on the camera's side of the shank
        np.testing.assert_allclose(end[:2], start[:2], atol=1e-6)  # vertical
        lengths.append(float(end[2] - start[2]))
    assert lengths == pytest.approx([100.0 * GROUND_FORCE_M_PER_N, 450.0 * GROUND_FORCE_M_PER_N])
    robot.update(_with(seq=9, ground_force_N=0.2), 0.04)
    assert _arrow(robot) is None


def _arrow(robot: RobotScene) -> npt.NDArray[np.float32] | None:
    """The arrow as sent now (a call: each update may change it)."""
    return robot.ground_force_points


def test_the_limit_switches_light_while_closed(viser_server: viser.ViserServer) -> None:
    robot = RobotScene(viser_server.scene)
    seen = []
    for seq, bits in enumerate(
        (0, UPPER_LIMIT_SWITCH, UPPER_LIMIT_SWITCH | ROTARY_LIMIT_SWITCH, LOWER_LIMIT_SWITCH, 0),
        start=1,
    ):
        robot.update(_with(seq=seq, limit_switches=bits), 0.04)
        seen.append(tuple(name for name, lit in robot.switches_lit.items() if lit))
    assert seen == [(), ("upper",), ("upper", "rotary"), ("lower",), ()]


def test_the_belt_moves_backward_at_the_commanded_speed(viser_server: viser.ViserServer) -> None:
    robot = RobotScene(viser_server.scene)
    before = robot.stripe_x_m
    robot.update(_with(treadmill_speed_m_s=0.8), 0.05)
    moved = (before - robot.stripe_x_m) % 1.8
    np.testing.assert_allclose(moved, 0.04, atol=1e-5)
    held = robot.stripe_x_m
    robot.update(_with(seq=2, treadmill_speed_m_s=0.0), 0.05)
    np.testing.assert_array_equal(robot.stripe_x_m, held)


def test_a_nan_reading_keeps_the_last_good_pose(viser_server: viser.ViserServer) -> None:
    robot = RobotScene(viser_server.scene)
    robot.update(_with(ground_force_N=300.0), 0.04)
    joints = robot.joint_positions
    robot.update(
        _with(
            seq=2,
            carriage_m=NAN,
            thigh_angle_rad=NAN,
            knee_angle_rad=float("inf"),
            ground_force_N=NAN,
            treadmill_speed_m_s=NAN,
        ),
        NAN,
    )
    for name, point in joints.items():
        np.testing.assert_array_equal(robot.joint_positions[name], point)
    assert robot.ground_force_points is not None
    for position, wxyz in robot.segment_poses.values():
        assert np.all(np.isfinite(position))
        assert np.all(np.isfinite(wxyz))


# --- plots and status, pure --------------------------------------------------------------


def test_the_robots_plots_are_drawn_from_its_own_fields() -> None:
    robot_fields = sample_fields("testrobot")
    groups = robot_plot_groups()
    assert drawable(groups, robot_fields) == groups
    # with the leg's fields only the knee, which both have, would be drawn
    assert [g.title for g in drawable(groups, sample_fields("bypass"))] == ["Knee angle"]
    columns = RollingColumns(capacity=50)
    assert columns.fields == TelemetrySample.__struct_fields__  # until the type is known
    columns.set_fields(robot_fields)
    columns.extend([_with(seq=k, t_s=k * 0.001, carriage_m=k * 1e-3) for k in range(80)])
    rows = columns.window(1.0)
    assert list(rows[:, columns.index["carriage_m"]]) == pytest.approx(
        [k * 1e-3 for k in range(30, 80)]
    )
    columns.set_fields(sample_fields("bypass"))
    assert len(columns.window(1.0)) == 0  # another type's window starts empty


def _status(state: str = "idle", homed: str = "no", rig_type: str = "testrobot") -> Status:
    loop = LoopTiming(
        ticks=1000,
        lateness_p50_us=10.0,
        lateness_p99_us=40.0,
        lateness_max_us=80.0,
        overruns=0,
        compute_p99_us=30.0,
    )
    params = {
        "gait_speed_m_s": ParamInfo(
            value=1.0, unit="m/s", min=0.5, max=1.4, label="Gait speed [m/s]", step=0.05
        ),
        "vertical_bias_m": ParamInfo(
            value=0.0, unit="m", min=-0.03, max=0.03, label="Vertical bias [m]", step=0.001
        ),
        "force_peak_N": ParamInfo(
            value=450.0, unit="N", min=0.0, max=800.0, label="Force peak [N]", step=10.0
        ),
        "treadmill_speed_m_s": ParamInfo(
            value=1.0, unit="m/s", min=0.0, max=1.4, label="Treadmill speed [m/s]", step=0.05
        ),
    }
    drivers = {"kind": "simulated", "health": "ok", "newest_sample_age_ms": "0.2"}
    if rig_type == "testrobot":
        drivers["homed"] = homed
    return Status(
        rig="robot",
        server_version="test",
        state=RigState(state),
        faults=[],
        params=params,
        seq=1,
        uptime_s=1.0,
        loop_last_second=loop,
        loop_since_start=loop,
        realtime={"scheduler": "SCHED_OTHER"},
        drivers=drivers,
        telemetry_dropped=0,
        consoles=1,
        deadman_timeout_s=None,
        rig_type=rig_type,
    )


def test_the_status_says_homing_and_whether_the_robot_is_homed() -> None:
    idle = status_view(_status(), True, 0.0, False)
    assert (idle.headline, idle.detail) == ("STOPPED", NOT_HOMED)
    homed = status_view(_status(homed="yes"), True, 0.0, False)
    assert (homed.headline, homed.detail) == ("STOPPED", "")
    homing = status_view(_status("homing"), True, 0.0, False)
    assert homing.headline == "HOMING"
    assert homing.colour != idle.colour
    assert status_view(_status(rig_type="bypass"), True, 0.0, False).detail == ""
    assert drivers_line(_status(homed="yes").drivers).endswith("· **homed** yes")
    details = details_markdown(
        _status(), _with(stance=True, ground_force_N=412.4, limit_switches=ROTARY_LIMIT_SWITCH)
    )
    assert "stance · **F_GV** 412 N · **switches closed** rotary home" in details


# --- a real console against a robot on the bus ----------------------------------------------


def _until(page: Page, what: str, predicate: Callable[[], object], timeout_s: float = 30.0) -> None:
    wait_until(lambda: page.read() and predicate(), timeout_s, what)


ROBOT = RigDescription(rig_type="testrobot", robot=OTHER_ROBOT, plots=robot_plot_groups())
"""The robot's description: not Table 1's geometry, so the console is seen to use it."""


@pytest.fixture
def bus() -> Iterator[Bus]:
    with serving_bus() as served:
        yield served


@pytest.fixture
def console(bus: Bus) -> Iterator[tuple[Console, Page]]:
    port = free_port()
    running = Console(ConsoleOptions(rig="robot", connect=(bus.endpoint,), port=port))
    runner = threading.Thread(target=running.run, daemon=True)
    runner.start()
    page = Page(port)
    try:
        yield running, page
    finally:
        page.close()
        running.stop()
        runner.join(5.0)
        running.close()


def test_the_console_draws_and_steers_a_robot_on_the_bus(
    bus: Bus, console: tuple[Console, Page]
) -> None:
    app, page = console
    robot = bus.rig("robot", ROBOT, _status(homed="no"), SAMPLE)
    # the robot's scene, with its own geometry, and the robot's plots
    _until(page, "the robot's scene", lambda: "/robot/carriage/thigh/shank" in page.nodes)
    _until(page, "the robot's liveliness token", lambda: app.rig.server_alive)
    scene = _scene(app)
    assert isinstance(scene, RobotScene)
    assert scene.geometry == OTHER_ROBOT
    assert not any(node.startswith("/leg/") for node in page.nodes)
    titles = [f"{group.title} [{group.unit}]" for group in robot_plot_groups()]
    _until(page, "the robot's plots", lambda: sorted(page.plot_titles()) == sorted(titles))
    assert app.rig.window.fields == RobotSample.__struct_fields__

    # the frames the page is sent follow q1, q2, q3
    for q1, q2, q3 in ((0.03, 1.3, 0.4), (0.11, 1.75, 1.0)):
        robot.set(sample=_with(carriage_m=q1, thigh_angle_rad=q2, knee_angle_rad=q3))
        expected = robot_points(q1, q2, q3, OTHER_ROBOT)

        def drawn_there(expected: dict[str, np.ndarray] = expected) -> bool:
            poses = {
                "carriage": page.pose("/robot/carriage"),
                "thigh": page.pose("/robot/carriage/thigh"),
                "shank": page.pose("/robot/carriage/thigh/shank"),
            }
            drawn = _drawn_points(poses, OTHER_ROBOT)
            return all(np.allclose(drawn[n], expected[n], atol=1e-6) for n in drawn)

        _until(page, f"the robot drawn at q = ({q1}, {q2}, {q3})", drawn_there)

    # the plotted series are the samples' fields
    def plotted_q1_mm() -> float:
        data = page.plot("Vertical stage [mm]").get("data")
        return float(np.asarray(data[2])[-1]) if isinstance(data, list) and data else NAN

    _until(page, "q1 plotted in mm", lambda: plotted_q1_mm() == pytest.approx(110.0))
    plotted_force = page.plot("Ground force [N]")["data"]
    assert isinstance(plotted_force, list)
    assert np.all(np.asarray(plotted_force[1]) == 0.0)  # F_GV of the samples, in swing

    # the robot's buttons: Home, no Calibrate, no Identify folder; Start waits for homing
    _until(page, "the Home button", lambda: page.visible("Home"))
    assert not page.visible("Calibrate")
    _until(page, "no Identify folder", lambda: not page.visible("Identify"))
    _until(page, "Start disabled", lambda: page.labelled("Start")[0].get("disabled") is True)
    assert "Home the robot first" in str(page.labelled("Start")[0].get("hint"))
    assert page.labelled("Home")[0].get("disabled") is False  # idle
    for label in ("Gait speed [m/s]", "Vertical bias [m]", "Force peak [N]"):
        assert page.labelled(label), label  # the robot's own parameters
    page.click("Home")
    wait_until(lambda: "home" in robot.commands, 10.0, "the home command")
    robot.set(status=_status("homing", homed="no"))
    _until(page, "Home disabled while homing", lambda: page.labelled("Home")[0]["disabled"])
    robot.set(status=_status("idle", homed="yes"))
    _until(page, "Start enabled", lambda: page.labelled("Start")[0].get("disabled") is False)
    page.click("Start")
    wait_until(lambda: "start" in robot.commands, 10.0, "the start command")

    # a bypass rig on the same bus: the same console draws the leg again
    bypass_status = msgspec.structs.replace(_status(rig_type="bypass"), rig="leg")
    bus.rig("leg", RigDescription(), bypass_status, _bypass_sample())
    robot.set(status=_status("idle", homed="yes"))
    (client_id,) = app.operators
    assert app.switch_rig("leg", client_id) == ""
    _until(page, "the leg", lambda: "/leg/thigh/shank/foot" in page.nodes)
    assert isinstance(_scene(app), LegScene)
    assert not any(node.startswith("/robot") for node in page.nodes)
    _until(page, "the leg's plots", lambda: "Ankle torque [Nm]" in page.plot_titles())
    _until(page, "Calibrate back", lambda: page.visible("Calibrate"))
    assert not page.visible("Home")
    _until(page, "the Identify folder back", lambda: page.visible("Identify"))
    assert app.rig.window.fields == TelemetrySample.__struct_fields__
    wait_until(lambda: isinstance(app.rig.latest, TelemetrySample), 10.0, "the leg's telemetry")


CHROMIUM = shutil.which("chromium")


@pytest.mark.slow
@pytest.mark.skipif(CHROMIUM is None, reason="no chromium on PATH")
def test_the_robots_page_renders_in_a_browser(bus: Bus, tmp_path: Path) -> None:
    from playwright.sync_api import expect, sync_playwright  # noqa: PLC0415

    robot = bus.rig("robot", ROBOT, _status(homed="no"), _with(ground_force_N=300.0))
    port = free_port()
    app = Console(ConsoleOptions(rig="robot", connect=(bus.endpoint,), port=port))
    runner = threading.Thread(target=app.run, daemon=True)
    runner.start()
    try:
        with sync_playwright() as playwright:
            browser = playwright.chromium.launch(
                executable_path=CHROMIUM, args=["--no-sandbox", "--use-gl=swiftshader"]
            )
            try:
                page = browser.new_page(viewport={"width": 1400, "height": 900})
                page.goto(f"http://127.0.0.1:{port}")
                page.get_by_text("Vertical stage [mm]").first.wait_for(timeout=60_000)
                page.locator("canvas").first.wait_for(timeout=30_000)
                for group in robot_plot_groups():
                    assert page.get_by_text(f"{group.title} [{group.unit}]").count() >= 1
                page.get_by_text(NOT_HOMED).first.wait_for(timeout=30_000)
                assert page.get_by_text("server not running").count() == 0
                start = page.get_by_role("button", name="Start", exact=True)
                home = page.get_by_role("button", name="Home", exact=True)
                expect(start).to_be_disabled(timeout=30_000)
                assert page.get_by_role("button", name="Calibrate", exact=True).count() == 0
                home.click()
                wait_until(lambda: "home" in robot.commands, 10.0, "the home command")
                robot.set(status=_status("idle", homed="yes"))
                expect(start).to_be_enabled(timeout=30_000)
                page.wait_for_timeout(1000)  # the scene's first frames, for the picture
                shot = tmp_path / "robot.png"
                page.screenshot(path=str(shot))
                assert shot.stat().st_size > 30_000  # a real picture, not a blank page
            finally:
                browser.close()
    finally:
        app.stop()
        runner.join(5.0)
        app.close()


def _scene(app: Console) -> LegScene | RobotScene:
    """The console's scene now (a call: a description may change it)."""
    return app.scene


def _bypass_sample() -> TelemetrySample:
    base = dict.fromkeys(TelemetrySample.__struct_fields__, 0.0) | {"touchdown": False}
    return msgspec.convert(base | {"seq": 0, "tick_monotonic_ns": 0}, TelemetrySample)
