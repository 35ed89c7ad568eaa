"""Geometry of the console's 3D leg, as pure functions: no viser, no state.

Where the joints, the cable and the torque arcs are for given angles, torques and forces.
The rig's own dimensions (segment lengths, the cable's lever arms, the ankle's end stops)
are the `RigGeometry` the server describes (contract/description.py); the constants here
are the drawing's. Kept apart from the scene so it is tested without a browser or a server.
Dataflow position: the console, under console/leg_scene.py.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from contract.description import RigGeometry

HIP_HEIGHT_MIN_M = 0.90
SHANK_LEAK_TIME_CONSTANT_S = 2.0
MAX_STEP_S = 0.1
"""Longer gaps between updates (a stalled console) are integrated as this long."""
SHANK_ANGLE_LIMIT_RAD = 1.4

CABLE_TAUT_FORCE_N = 4.5
"""Above this the cable is drawn straight: three times the load cell's noise
(`force_noise_N` = 1.5 N, drivers/params/bowden_actuator.py), so a slack cable does not
flicker taut in one frame out of ten as it would at 2 N."""
CABLE_SLACK_FORCE_N = 1.5
"""Below this a taut cable is drawn sagging; in between it stays as it was."""
CABLE_FULL_RED_N = 1000.0
CABLE_COLOUR_STEP_N = 25.0
"""The colour follows the force in steps, so a cable at constant load sends nothing."""
CABLE_SAG_M = 0.04
CABLE_PIECES = 6
CABLE_POINTS = CABLE_PIECES + 1
CABLE_PIECE_LENGTH_M = 0.1
"""Rigid pieces overlap to make the cable for any path up to 0.6 m (it spans 0.3-0.55)."""
CABLE_RADIUS_M = 0.005
CABLE_Y_M = -0.075
ARC_Y_M = -0.11

TORQUE_ARC_RAD_PER_NM = (math.pi / 2.0) / 100.0
"""100 Nm draws a quarter circle; the arc is capped at three quarters (300 Nm)."""
TORQUE_ARC_MAX_RAD = 1.5 * math.pi
TORQUE_HIDDEN_BELOW_NM = 1.0
TORQUE_ARC_POINTS = 7
ANKLE_ARC_RADIUS_M = 0.09
KNEE_ARC_RADIUS_M = 0.10
ARROW_HEAD_M = 0.035

BELT_LENGTH_M = 1.8
BELT_WIDTH_M = 0.5
STRIPE_COUNT = 12
STRIPE_SPACING_M = BELT_LENGTH_M / STRIPE_COUNT

SIDE_VIEW_LOOK_AT_M = (0.05, 0.0, 0.55)
SIDE_VIEW_WIDTH_M = 1.5
"""What the side view keeps in sight: the swinging foot and the cable lever (x from -0.7
to 0.8 m), hip to belt (z from -0.1 to 1.2 m)."""
SIDE_VIEW_HEIGHT_M = 1.3
SIDE_VIEW_FOV_RAD = math.radians(40.0)
SIDE_VIEW_ELEVATION_RAD = math.radians(6.0)
"""Looking slightly down, so the belt's top shows."""

_SKIN = (224, 182, 152)
_SHORTS = (62, 68, 82)
_PELVIS_OFFSET_M = (-0.01, 0.08, 0.05)
_ORTHOSIS = (38, 70, 140)
_ALUMINIUM = (170, 176, 186)
_CARBON = (55, 60, 70)
_SHOE = (40, 55, 95)
_ANKLE_OK = (170, 176, 186)
_ANKLE_AT_STOP = (220, 40, 30)
_CABLE_SLACK = (140, 140, 140)
_CABLE_MID = (255, 140, 0)
_CABLE_HIGH = (215, 0, 0)
_ANKLE_TORQUE = (20, 140, 230)
_KNEE_TORQUE = (150, 60, 210)
_DARK = (28, 28, 30)

Rgb = tuple[int, int, int]
Vec = npt.NDArray[np.float64]


def _rotate(angle_rad: float, x: float, z: float) -> tuple[float, float]:
    """Local sagittal (x, z) in a frame turned by angle_rad (x towards z)."""
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return x * c - z * s, x * s + z * c


def _about_lateral(angle_rad: float) -> Vec:
    """wxyz of a turn of x towards z, a rotation about -y (counter-clockwise on screen)."""
    return np.array([math.cos(angle_rad / 2.0), 0.0, -math.sin(angle_rad / 2.0), 0.0])


def leg_points(
    thigh_angle_rad: float, knee_angle_rad: float, ankle_angle_rad: float, geometry: RigGeometry
) -> dict[str, Vec]:
    """Sagittal points of the leg relative to the hip (y = 0), for the rig's geometry.

    Keys: hip, knee, ankle, heel and toe (the sole's ends), cable_thigh (the orthosis
    bracket r_knee behind the knee axis) and cable_heel (the lever tip r_ankle behind
    the ankle axis).
    """
    seg = geometry.segments
    shank = thigh_angle_rad - knee_angle_rad
    foot = shank + ankle_angle_rad

    def at(origin: tuple[float, float], angle: float, x: float, z: float) -> tuple[float, float]:
        dx, dz = _rotate(angle, x, z)
        return origin[0] + dx, origin[1] + dz

    hip = (0.0, 0.0)
    knee = at(hip, thigh_angle_rad, 0.0, -seg.thigh_length_m)
    ankle = at(knee, shank, 0.0, -seg.shank_length_m)
    points = {
        "hip": hip,
        "knee": knee,
        "ankle": ankle,
        "heel": at(ankle, foot, -seg.heel_behind_ankle_m, -seg.ankle_height_m),
        "toe": at(ankle, foot, seg.toe_ahead_of_ankle_m, -seg.ankle_height_m),
        "cable_thigh": at(hip, thigh_angle_rad, -geometry.knee_lever_arm_m, -seg.thigh_length_m),
        "cable_heel": at(ankle, foot, -geometry.ankle_lever_arm_m, 0.0),
    }
    return {name: np.array([x, 0.0, z]) for name, (x, z) in points.items()}


def drawn_ankle_rad(ankle_angle_rad: float, geometry: RigGeometry) -> float:
    """The ankle angle as drawn: a reading beyond an end stop is drawn at the stop."""
    return min(max(ankle_angle_rad, geometry.ankle_min_rad), geometry.ankle_max_rad)


def at_end_stop(ankle_angle_rad: float, geometry: RigGeometry) -> bool:
    """The reading is at an end stop (within 0.01 rad) or beyond: the joint is drawn red."""
    low, high = geometry.ankle_min_rad + 0.01, geometry.ankle_max_rad - 0.01
    return not low < ankle_angle_rad < high


def cable_color(force_N: float) -> Rgb:
    """Grey when slack, through orange at half of CABLE_FULL_RED_N to red at and above it."""
    f = min(max(force_N / CABLE_FULL_RED_N, 0.0), 1.0) if math.isfinite(force_N) else 0.0
    if f < 0.5:
        low, high, t = _CABLE_SLACK, _CABLE_MID, 2.0 * f
    else:
        low, high, t = _CABLE_MID, _CABLE_HIGH, 2.0 * f - 1.0
    r, g, b = (round(a + (c - a) * t) for a, c in zip(low, high, strict=True))
    return (r, g, b)


def cable_points(start: Vec, end: Vec, taut: bool) -> npt.NDArray[np.float32]:
    """CABLE_POINTS points from start to end: on the chord, or sagging backward and down."""
    s = np.linspace(0.0, 1.0, CABLE_POINTS)[:, None]
    points = start + s * (end - start)
    if not taut:
        chord = end - start
        normal = np.array([-chord[2], 0.0, chord[0]])
        length = float(np.linalg.norm(normal))
        normal = np.array([-1.0, 0.0, 0.0]) if length < 1e-9 else normal / length
        if normal[0] + 0.3 * normal[2] > 0.0:  # bow posterior (and down), away from the leg
            normal = -normal
        points = points + CABLE_SAG_M * 4.0 * s * (1.0 - s) * normal
    return points.astype(np.float32)


def cable_piece_poses(points: npt.NDArray[np.float32]) -> list[tuple[Vec, Vec]]:
    """(centre, wxyz) of the rigid pieces (local z along the piece) that draw a polyline.

    Piece i lies along the polyline's segment i; the first starts at the first point and
    the last ends at the last point, and every piece is CABLE_PIECE_LENGTH_M long, so
    neighbours overlap instead of leaving gaps.
    """
    poses = []
    half = CABLE_PIECE_LENGTH_M / 2.0
    count = len(points) - 1
    for i in range(count):
        start, end = points[i].astype(np.float64), points[i + 1].astype(np.float64)
        direction = end - start
        length = float(np.linalg.norm(direction))
        direction = np.array([0.0, 0.0, -1.0]) if length < 1e-9 else direction / length
        if i == 0:
            centre = start + half * direction
        elif i == count - 1:
            centre = end - half * direction
        else:
            centre = (start + end) / 2.0
        # a turn about -y by phi takes local z to (-sin phi, 0, cos phi)
        poses.append((centre, _about_lateral(math.atan2(-direction[0], direction[2]))))
    return poses


def torque_arc(
    torque_Nm: float, radius_m: float, start_rad: float
) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.float32]]:
    """An arc about the joint (local x-z) and its arrow head, shape (1, 2, 3).

    Positive torque (plantarflexion, knee flexion) turns the distal segment clockwise on
    the screen, so its arc runs clockwise from start_rad; its span is
    TORQUE_ARC_RAD_PER_NM per Nm, capped, in whole degrees.
    """
    direction = -1.0 if torque_Nm >= 0.0 else 1.0
    span = min(abs(torque_Nm) * TORQUE_ARC_RAD_PER_NM, TORQUE_ARC_MAX_RAD)
    span = math.radians(round(math.degrees(span)))  # a steady torque then sends nothing
    angles = start_rad + direction * span * np.linspace(0.0, 1.0, TORQUE_ARC_POINTS)
    zeros = np.zeros_like(angles)
    arc = np.stack([radius_m * np.cos(angles), zeros, radius_m * np.sin(angles)], axis=1)
    end = arc[-1]
    tangent = direction * np.array([-math.sin(angles[-1]), 0.0, math.cos(angles[-1])])
    head = np.stack([end, end + ARROW_HEAD_M * tangent])[None]
    return arc.astype(np.float32), head.astype(np.float32)


def stripe_positions(belt_travel_m: float) -> npt.NDArray[np.float32]:
    """The belt's stripes after the belt moved `belt_travel_m` backward (-x) under the
    walker, wrapping at its ends."""
    x0 = -BELT_LENGTH_M / 2.0
    offsets = (np.arange(STRIPE_COUNT) * STRIPE_SPACING_M - belt_travel_m) % BELT_LENGTH_M
    positions = np.zeros((STRIPE_COUNT, 3), dtype=np.float32)
    positions[:, 0] = x0 + offsets
    positions[:, 2] = 0.002
    return positions


def side_view_position(aspect: float) -> Vec:
    """Camera position from which a canvas of this width/height ratio shows the leg whole.

    The field of view is vertical, so a narrow canvas (the console's middle column) needs
    the camera further back than a wide one.
    """
    aspect = aspect if math.isfinite(aspect) and aspect > 0.0 else 1.6
    tan_v = math.tan(SIDE_VIEW_FOV_RAD / 2.0)
    # 10 % margin: the camera looks slightly down, which tilts the picture of the box
    half_v = 1.1 * SIDE_VIEW_HEIGHT_M / 2.0
    half_h = 1.1 * SIDE_VIEW_WIDTH_M / 2.0
    distance = max(half_v / tan_v, half_h / (tan_v * aspect))
    x, y, z = SIDE_VIEW_LOOK_AT_M
    elevation = SIDE_VIEW_ELEVATION_RAD
    return np.array([x, y - distance * math.cos(elevation), z + distance * math.sin(elevation)])
