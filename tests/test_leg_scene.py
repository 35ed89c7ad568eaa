"""The console's 3D leg on a real viser server (no browser): what each sample makes it show.

The geometry is checked as a pure function (lever arms, the cable path's convention),
for the nominal rig and for a description of another one; the scene through the values
its handles send to the browsers.
"""

from __future__ import annotations

import math
import socket
from collections.abc import Iterator

import msgspec
import numpy as np
import numpy.typing as npt
import pytest
import viser
import viser.transforms as tf

from console.leg_geometry import (
    BELT_LENGTH_M,
    CABLE_PIECE_LENGTH_M,
    CABLE_PIECES,
    HIP_HEIGHT_MIN_M,
    SHANK_LEAK_TIME_CONSTANT_S,
    SIDE_VIEW_FOV_RAD,
    SIDE_VIEW_LOOK_AT_M,
    at_end_stop,
    cable_color,
    leg_points,
    side_view_position,
    torque_arc,
)
from console.leg_scene import (
    LegScene,
)
from contract.description import RigDescription, RigGeometry, Segments
from contract.messages import TelemetrySample

NAN = float("nan")
Vec = npt.NDArray[np.float64]
NOMINAL = RigGeometry()
OTHER_RIG = msgspec.json.decode(
    b'{"rig_type": "biarticular-transtibial", "geometry": {"knee_lever_arm_m": 0.09,'
    b' "ankle_lever_arm_m": 0.11, "ankle_min_rad": -0.4, "ankle_max_rad": 0.3,'
    b' "segments": {"thigh_length_m": 0.41, "shank_length_m": 0.5, "ankle_height_m": 0.07}}}',
    type=RigDescription,
).geometry
"""Another rig as its server would describe it: other lever arms, stops and segments."""
GEOMETRIES = pytest.mark.parametrize("g", [NOMINAL, OTHER_RIG], ids=["nominal", "other-rig"])


def _free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return int(probe.getsockname()[1])


@pytest.fixture
def leg() -> Iterator[LegScene]:
    server = viser.ViserServer(host="127.0.0.1", port=_free_port(), verbose=False)
    try:
        yield LegScene(server.scene)
    finally:
        server.stop()


SAMPLE = TelemetrySample(
    seq=1,
    t_s=0.001,
    gait_phase=0.3,
    touchdown=False,
    stride_time_s=1.1,
    ankle_angle_rad=0.1,
    ankle_angle_ref_rad=0.12,
    normative_torque_Nm=60.0,
    ankle_torque_ref_Nm=62.0,
    ankle_torque_Nm=61.0,
    prosthesis_torque_des_Nm=40.0,
    prosthesis_torque_Nm=39.0,
    bowden_force_des_N=140.0,
    bowden_force_N=138.0,
    knee_torque_Nm=8.3,
    knee_angle_rad=0.2,
    shank_angular_velocity_rad_s=0.0,
    prosthesis_current_A=5.0,
    bowden_current_A=3.0,
    kappa=0.35,
    tick_monotonic_ns=123,
)


def _with(**changes: object) -> TelemetrySample:
    return msgspec.structs.replace(SAMPLE, **changes)


def _sweep_rad(points: npt.NDArray[np.float32]) -> float:
    """Signed angle an arc sweeps about its origin, counter-clockwise on screen (x, z)."""
    x, z = points[:, 0].astype(float), points[:, 2].astype(float)
    cross = x[:-1] * z[1:] - z[:-1] * x[1:]
    dot = x[:-1] * x[1:] + z[:-1] * z[1:]
    return float(np.sum(np.arctan2(cross, dot)))


def _off_chord_m(points: npt.NDArray[np.float32]) -> float:
    start, end = points[0].astype(float), points[-1].astype(float)
    chord = (end - start) / np.linalg.norm(end - start)
    rel = points.astype(float) - start
    return float(np.max(np.linalg.norm(rel - np.outer(rel @ chord, chord), axis=1)))


def _assert_pieces_draw(pieces: list[tuple[Vec, Vec]], points: npt.NDArray[np.float32]) -> None:
    """The rigid pieces start and end at the polyline's ends and leave no gaps."""
    ends = []
    for position, wxyz in pieces:
        half = tf.SO3(wxyz).apply(np.array([0.0, 0.0, CABLE_PIECE_LENGTH_M / 2]))
        ends.append((position - half, position + half))
    np.testing.assert_allclose(ends[0][0], points[0], atol=1e-5)
    np.testing.assert_allclose(ends[-1][1], points[-1], atol=1e-5)
    for point in points:
        distances = []
        for a, b in ends:
            t = np.clip((point - a) @ (b - a) / ((b - a) @ (b - a)), 0.0, 1.0)
            distances.append(float(np.linalg.norm(a + t * (b - a) - point)))
        assert min(distances) < 1e-4


# --- geometry --------------------------------------------------------------------------


def test_the_nominal_drawing_is_the_rig_the_console_always_drew() -> None:
    p = leg_points(0.0, 0.0, 0.0, NOMINAL)
    np.testing.assert_allclose(p["ankle"], [0.0, 0.0, -0.9])
    np.testing.assert_allclose(p["cable_heel"], p["ankle"] + [-0.15, 0.0, 0.0])
    np.testing.assert_allclose(p["cable_thigh"], p["knee"] + [-0.06, 0.0, 0.0])
    assert p["toe"][0] - p["heel"][0] == pytest.approx(0.26)


@GEOMETRIES
def test_straight_leg_stands_on_its_sole(g: RigGeometry) -> None:
    seg = g.segments
    p = leg_points(0.0, 0.0, 0.0, g)
    np.testing.assert_allclose(p["knee"], [0.0, 0.0, -seg.thigh_length_m])
    np.testing.assert_allclose(p["ankle"], [0.0, 0.0, -seg.thigh_length_m - seg.shank_length_m])
    assert p["heel"][2] == pytest.approx(p["toe"][2])
    assert p["ankle"][2] - p["heel"][2] == pytest.approx(seg.ankle_height_m)
    length = seg.heel_behind_ankle_m + seg.toe_ahead_of_ankle_m
    assert p["toe"][0] - p["heel"][0] == pytest.approx(length)
    np.testing.assert_allclose(p["cable_heel"], p["ankle"] + [-g.ankle_lever_arm_m, 0.0, 0.0])
    np.testing.assert_allclose(p["cable_thigh"], p["knee"] + [-g.knee_lever_arm_m, 0.0, 0.0])


@GEOMETRIES
@pytest.mark.parametrize(("thigh", "knee", "ankle"), [(0.3, 0.1, -0.2), (-0.4, 1.1, 0.25)])
def test_segments_keep_their_lengths(
    g: RigGeometry, thigh: float, knee: float, ankle: float
) -> None:
    seg = g.segments
    p = leg_points(thigh, knee, ankle, g)
    assert np.linalg.norm(p["knee"] - p["hip"]) == pytest.approx(seg.thigh_length_m)
    assert np.linalg.norm(p["ankle"] - p["knee"]) == pytest.approx(seg.shank_length_m)
    assert np.linalg.norm(p["cable_heel"] - p["ankle"]) == pytest.approx(g.ankle_lever_arm_m)
    assert np.linalg.norm(p["cable_thigh"] - p["knee"]) == pytest.approx(g.knee_lever_arm_m)
    # knee flexion takes the shank's distal end backward of the thigh's line
    assert p["ankle"][0] < p["knee"][0] + seg.shank_length_m * math.sin(thigh)


@GEOMETRIES
def test_cable_path_follows_the_lever_arms(g: RigGeometry) -> None:
    """x_L = r_knee knee - r_ankle alpha is the path's shortening (docs/conventions.md),
    with the lever arms the rig describes."""

    def path_m(knee: float, ankle: float) -> float:
        p = leg_points(0.0, knee, ankle, g)
        return float(np.linalg.norm(p["cable_heel"] - p["cable_thigh"]))

    h = 1e-4
    r_knee = -(path_m(h, 0.0) - path_m(-h, 0.0)) / (2 * h)
    r_ankle = (path_m(0.0, h) - path_m(0.0, -h)) / (2 * h)
    assert r_knee == pytest.approx(g.knee_lever_arm_m, rel=0.05)
    assert r_ankle == pytest.approx(g.ankle_lever_arm_m, rel=0.05)


def test_end_stops_are_the_described_ones() -> None:
    assert at_end_stop(math.radians(-29.9), NOMINAL)
    for angle_rad in (0.35, -0.45):  # inside the nominal stops, beyond the other rig's
        assert not at_end_stop(angle_rad, NOMINAL)
        assert at_end_stop(angle_rad, OTHER_RIG)
    assert not at_end_stop(0.0, OTHER_RIG)
    assert OTHER_RIG.segments == Segments(
        thigh_length_m=0.41, shank_length_m=0.5, ankle_height_m=0.07
    )


def test_cable_colour_runs_from_grey_to_red() -> None:
    grey, red = cable_color(0.0), cable_color(1000.0)
    assert len(set(grey)) == 1
    assert red[0] > 200
    assert red[1] < 20
    assert red[2] < 20
    assert cable_color(5000.0) == red
    assert cable_color(-10.0) == grey
    assert cable_color(NAN) == grey
    mid = cable_color(500.0)
    assert mid[0] == 255
    assert 100 < mid[1] < 200
    greens = [cable_color(f)[1] for f in (500.0, 700.0, 900.0)]
    assert greens == sorted(greens, reverse=True)


def test_torque_arc_is_a_quarter_circle_per_100_Nm_and_flips_with_sign() -> None:
    arc, head = torque_arc(100.0, 0.1, 0.0)
    assert _sweep_rad(arc) == pytest.approx(-math.pi / 2, abs=0.02)
    np.testing.assert_allclose(np.linalg.norm(arc, axis=1), 0.1, atol=1e-6)
    assert head.shape == (1, 2, 3)
    np.testing.assert_allclose(head[0, 0], arc[-1])
    back, _ = torque_arc(-40.0, 0.1, 0.0)
    assert _sweep_rad(back) == pytest.approx(math.pi / 2 * 0.4, abs=0.02)
    huge, _ = torque_arc(1e6, 0.1, 0.0)
    assert _sweep_rad(huge) == pytest.approx(-1.5 * math.pi, abs=0.02)


@pytest.mark.parametrize("aspect", [1.6, 0.4, 3.0])
def test_side_view_shows_the_leg_whole_on_any_canvas(aspect: float) -> None:
    eye = side_view_position(aspect)
    forward = np.asarray(SIDE_VIEW_LOOK_AT_M) - eye
    forward /= np.linalg.norm(forward)
    assert forward[1] > 0.99  # from the side, looking along +y: walking to the right
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    assert right[0] > 0.99
    tan_v = math.tan(SIDE_VIEW_FOV_RAD / 2)
    # hip at its highest to the belt, the foot's reach forward and the lever's backward
    for x in (-0.7, 0.8):
        for z in (-0.1, 1.2):
            rel = np.array([x, 0.0, z]) - eye
            depth = rel @ forward
            assert abs(rel @ right / depth) <= tan_v * aspect * 1.001
            assert abs(rel @ up / depth) <= tan_v * 1.001


# --- the scene --------------------------------------------------------------------------


def test_cable_is_straight_when_pulling_and_sags_when_slack(leg: LegScene) -> None:
    taut = []
    # taut above three times the load cell's noise (1.5 N), slack below 1.5 N, and in
    # between as it was
    forces = (0.0, 1.5, 3.0, 6.0, 300.0, 3.0, 1.0, 3.0, 300.0)
    for seq, force in enumerate(forces, start=1):
        leg.update(_with(seq=seq, bowden_force_N=force), 1.0, 0.04)
        taut.append(leg.cable_taut)
    assert taut == [False, False, False, True, True, True, False, False, True]
    taut_points = leg.cable_points
    assert _off_chord_m(taut_points) < 1e-4
    _assert_pieces_draw(leg.cable_pieces, taut_points)
    joints = leg.joint_positions
    np.testing.assert_allclose(taut_points[0, [0, 2]], joints["cable_thigh"][[0, 2]], atol=1e-6)
    np.testing.assert_allclose(taut_points[-1, [0, 2]], joints["cable_heel"][[0, 2]], atol=1e-6)
    taut_colour = leg.cable_color

    leg.update(_with(seq=10, bowden_force_N=0.5), 1.0, 0.04)
    slack_points = leg.cable_points
    assert _off_chord_m(slack_points) > 0.02
    _assert_pieces_draw(leg.cable_pieces, slack_points)
    middle_piece, _ = leg.cable_pieces[CABLE_PIECES // 2]
    assert _off_chord_m(np.stack([slack_points[0], middle_piece, slack_points[-1]])) > 0.02
    # it bows backward, away from the shank
    middle = slack_points[len(slack_points) // 2]
    assert middle[0] < (slack_points[0][0] + slack_points[-1][0]) / 2
    assert leg.cable_color == cable_color(0.0)
    assert leg.cable_color != taut_colour

    leg.update(_with(seq=11, bowden_force_N=1200.0), 1.0, 0.04)
    assert leg.cable_color == cable_color(1000.0)


def test_ankle_arrow_flips_with_the_torque_sign(leg: LegScene) -> None:
    leg.update(_with(ankle_torque_Nm=80.0), 1.0, 0.04)
    plantar = leg.ankle_arc_points
    assert plantar is not None
    assert _sweep_rad(plantar) == pytest.approx(-math.pi / 2 * 0.8, abs=0.02)

    leg.update(_with(seq=2, ankle_torque_Nm=-30.0), 1.0, 0.04)
    dorsi = leg.ankle_arc_points
    assert dorsi is not None
    assert _sweep_rad(dorsi) == pytest.approx(math.pi / 2 * 0.3, abs=0.02)

    leg.update(_with(seq=3, ankle_torque_Nm=0.2), 1.0, 0.04)
    assert leg.ankle_arc_points is None


def test_knee_arrow_shows_flexion_torque(leg: LegScene) -> None:
    leg.update(_with(knee_torque_Nm=50.0), 1.0, 0.04)
    arc = leg.knee_arc_points
    assert arc is not None
    assert _sweep_rad(arc) < -0.5
    leg.update(_with(seq=2, knee_torque_Nm=0.0), 1.0, 0.04)
    assert leg.knee_arc_points is None


def test_belt_stripes_move_backward_by_speed_times_dt(leg: LegScene) -> None:
    before = leg.stripe_x_m
    leg.update(SAMPLE, 1.25, 0.04)
    after = leg.stripe_x_m
    np.testing.assert_allclose((before - after) % BELT_LENGTH_M, 0.05, atol=1e-5)
    for seq in range(2, 40):
        leg.update(_with(seq=seq), 1.25, 0.04)
    later = leg.stripe_x_m
    np.testing.assert_allclose(
        (before - later) % BELT_LENGTH_M, (39 * 0.05) % BELT_LENGTH_M, atol=1e-4
    )
    assert np.all(np.abs(later) <= BELT_LENGTH_M / 2 + 1e-6)
    leg.update(_with(seq=40), 0.0, 0.04)
    np.testing.assert_array_equal(leg.stripe_x_m, later)


def test_knee_flexion_moves_the_foot_and_the_drawn_frames_agree(leg: LegScene) -> None:
    leg.update(_with(knee_angle_rad=0.0), 1.0, 0.04)
    straight = leg.joint_positions
    leg.update(_with(seq=2, knee_angle_rad=0.9), 1.0, 0.04)
    flexed = leg.joint_positions
    assert np.linalg.norm(flexed["ankle"] - straight["ankle"]) > 0.1
    assert np.linalg.norm(flexed["heel"] - straight["heel"]) > 0.1
    # the shank keeps its (gyro) angle, so the thigh turns forward by the knee angle
    assert leg.thigh_angle_rad == pytest.approx(leg.shank_angle_rad + 0.9)
    assert flexed["knee"][0] > straight["knee"][0] + 0.2

    # compose the frames as the browser does: they put the ankle where leg_points does
    poses = leg.segment_poses
    world = tf.SE3.identity()
    for name in ("thigh", "shank", "foot"):
        position, wxyz = poses[name]
        world = world @ tf.SE3.from_rotation_and_translation(tf.SO3(wxyz), position)
        if name == "thigh":
            np.testing.assert_allclose(world.translation(), flexed["hip"], atol=1e-6)
            knee = world.apply(np.array([0.0, 0.0, -NOMINAL.segments.thigh_length_m]))
            np.testing.assert_allclose(knee, flexed["knee"], atol=1e-6)
    np.testing.assert_allclose(world.translation(), flexed["ankle"], atol=1e-6)
    heel = world.apply(np.array([-0.06, 0.0, -NOMINAL.segments.ankle_height_m]))
    np.testing.assert_allclose(heel, flexed["heel"], atol=1e-6)


def test_the_ankle_turns_red_at_its_end_stops(leg: LegScene) -> None:
    red = []
    for seq, degrees in enumerate((6.0, -30.0, -45.0, 21.0, 22.0), start=1):
        leg.update(_with(seq=seq, ankle_angle_rad=math.radians(degrees)), 1.0, 0.04)
        red.append(leg.ankle_at_end_stop)
        if degrees == -30.0:
            _, at_stop = leg.segment_poses["foot"]
    assert red == [False, True, True, False, True]
    # a reading past the stop (a bumper compressed, a glitch) is drawn at the stop
    leg.update(_with(seq=9, ankle_angle_rad=math.radians(-45.0)), 1.0, 0.04)
    np.testing.assert_allclose(leg.segment_poses["foot"][1], at_stop)


def test_another_rigs_description_redraws_the_leg_in_the_same_pose(leg: LegScene) -> None:
    # -0.45 rad: inside the nominal stops (-30 deg), beyond the other rig's (-0.4 rad)
    leg.update(_with(knee_angle_rad=0.4, ankle_angle_rad=-0.45, bowden_force_N=300.0), 1.0, 0.04)
    red_before = leg.ankle_at_end_stop
    nominal_foot = leg.segment_poses["foot"][1]
    leg.set_geometry(OTHER_RIG)
    assert leg.geometry == OTHER_RIG
    assert (red_before, leg.ankle_at_end_stop) == (False, True)
    joints = leg.joint_positions
    heel_lever = joints["cable_heel"] - joints["ankle"]
    thigh_bracket = joints["cable_thigh"] - joints["knee"]
    assert np.linalg.norm(heel_lever) == pytest.approx(OTHER_RIG.ankle_lever_arm_m)
    assert np.linalg.norm(thigh_bracket) == pytest.approx(OTHER_RIG.knee_lever_arm_m)
    cable = leg.cable_points
    np.testing.assert_allclose(cable[-1, [0, 2]], joints["cable_heel"][[0, 2]], atol=1e-6)
    _assert_pieces_draw(leg.cable_pieces, cable)
    foot_position, foot_wxyz = leg.segment_poses["foot"]
    np.testing.assert_allclose(foot_position, [0.0, 0.0, -OTHER_RIG.segments.shank_length_m])
    drawn = tf.SO3(foot_wxyz).inverse() @ tf.SO3(nominal_foot)  # drawn at -0.4, not -0.45
    assert np.linalg.norm(drawn.log()) == pytest.approx(0.05, abs=1e-6)


def test_hip_keeps_the_shoe_on_or_above_the_belt(leg: LegScene) -> None:
    leg.update(_with(knee_angle_rad=0.0, ankle_angle_rad=0.0), 1.0, 0.04)
    standing = leg.joint_positions
    lowest = min(standing["heel"][2], standing["toe"][2])
    assert lowest == pytest.approx(0.0, abs=1e-9)
    assert standing["hip"][2] > HIP_HEIGHT_MIN_M

    leg.update(_with(seq=2, knee_angle_rad=1.1, ankle_angle_rad=-0.1), 1.0, 0.04)
    swing = leg.joint_positions
    assert swing["hip"][2] == pytest.approx(HIP_HEIGHT_MIN_M)
    assert min(swing["heel"][2], swing["toe"][2]) > 0.02


def test_shank_angle_is_the_leaky_integral_of_minus_the_gyro(leg: LegScene) -> None:
    # the distal end moving backward (positive rate) turns the shank backward
    for seq in range(1, 11):
        leg.update(_with(seq=seq, knee_angle_rad=0.0, shank_angular_velocity_rad_s=1.0), 1.0, 0.02)
    assert leg.shank_angle_rad == pytest.approx(-0.2, rel=0.06)
    assert leg.shank_angle_rad > -0.2

    # a stalled stream (same seq) does not integrate its rate again
    held = leg.shank_angle_rad
    leg.update(_with(seq=10, shank_angular_velocity_rad_s=1.0), 1.0, 0.02)
    assert leg.shank_angle_rad == held

    # with the shank at rest, the leak brings the thigh back to vertical
    for seq in range(11, 11 + int(3 * SHANK_LEAK_TIME_CONSTANT_S / 0.05)):
        leg.update(_with(seq=seq, knee_angle_rad=0.3), 1.0, 0.05)
    assert leg.shank_angle_rad == pytest.approx(-0.3, abs=0.05 * abs(held + 0.3))
    assert abs(leg.thigh_angle_rad) < 0.05 * abs(held + 0.3)


def test_a_stride_is_tracked_at_the_screen_rate(leg: LegScene) -> None:
    """A shank swinging at stride frequency about -0.25 rad, knee held at 0.25 rad."""
    omega = 2 * math.pi / 1.1
    dt = 1 / 30
    errors = []
    for seq in range(1, 301):
        t = seq * dt
        shank = -0.25 + 0.4 * math.sin(omega * t)
        rate = -0.4 * omega * math.cos(omega * t)
        leg.update(_with(seq=seq, knee_angle_rad=0.25, shank_angular_velocity_rad_s=rate), 1.0, dt)
        if t > 6.0:
            errors.append(leg.shank_angle_rad - shank)
    assert max(abs(e) for e in errors) < 0.1


def test_a_nan_sample_keeps_the_last_good_pose(leg: LegScene) -> None:
    leg.update(_with(shank_angular_velocity_rad_s=-2.0, bowden_force_N=400.0), 1.0, 0.04)
    joints = leg.joint_positions
    cable = leg.cable_points
    colour = leg.cable_color
    stripes = leg.stripe_x_m
    broken = _with(
        seq=2,
        ankle_angle_rad=NAN,
        knee_angle_rad=NAN,
        shank_angular_velocity_rad_s=NAN,
        bowden_force_N=NAN,
        ankle_torque_Nm=NAN,
        knee_torque_Nm=float("inf"),
    )
    leg.update(broken, NAN, NAN)
    after = leg.joint_positions
    for name, point in joints.items():
        np.testing.assert_array_equal(after[name], point)
    np.testing.assert_array_equal(leg.cable_points, cable)
    np.testing.assert_array_equal(leg.stripe_x_m, stripes)
    assert leg.cable_color == colour
    assert leg.cable_taut
    ankle_arc = leg.ankle_arc_points
    assert ankle_arc is not None
    assert np.all(np.isfinite(ankle_arc))
    for position, wxyz in leg.segment_poses.values():
        assert np.all(np.isfinite(position))
        assert np.all(np.isfinite(wxyz))

    # and the next good sample moves it again
    leg.update(_with(seq=3, knee_angle_rad=0.7), 1.0, 0.04)
    assert not np.allclose(leg.joint_positions["ankle"], joints["ankle"])
