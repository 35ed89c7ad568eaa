"""Geometry of the console's 3D test robot, as pure functions: no viser, no state.

Where the stages, the leg, the foot and the ground force's arrow are for given joint
readings. The robot's own dimensions (l_2, l_3, d_0, s_z, the carriage's travel, the foot)
are the `RobotGeometry` its server describes (contract/testrobot.py); the constants here
are the drawing's. Kept apart from the scene so it is tested without a browser or a server.
Dataflow position: the console, under console/robot_scene.py.

Frames. The paper's (Richter et al. 2014, sec. 3.1 and appendix A; docs/testrobot.md
"Coordinates and frames") has z0 down, its origin at the carriage's q1 = 0 and the belt
s_z below it; q2 = pi/2 hangs the thigh straight and the foot moves forward (+x0) as q2
decreases; q3 flexes the knee. The console's world is the leg's (console/leg_scene.py):
+x anterior, +z up, the camera at -y, the belt's top at z = 0. So a paper point (x0, z0)
is drawn at (x0, 0, s_z - z0): the hip at height s_z - q1, and by eq. (2)-(4) the knee
l_2 along (cos q2, -sin q2) from it and the shank's end l_3 along (cos(q2 + q3),
-sin(q2 + q3)) from the knee, where eq. (5) puts the load cell (l_f = c_3 + l_cx = l_3,
l_cy = 0 by Table 1 and the chosen values of docs/testrobot.md).

Depth. The rotary stage carries the hip axis d_0 along its axis; the drawing puts the
stages d_0 behind the leg's plane as the camera sees it, so they never hide the leg.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from contract.testrobot import RobotGeometry

Vec = npt.NDArray[np.float64]
Rgb = tuple[int, int, int]

COLUMN_Y_M = 0.40
"""The vertical stage's column, beside the treadmill (its frame ends at 0.31 m)."""
COLUMN_SIZE_M = (0.10, 0.08)
"""The column's section, x and y."""
COLUMN_BASE_Z_M = -0.10
"""The column stands on the floor, under the treadmill's deck."""
CARRIAGE_HEIGHT_M = 0.14
COLUMN_TOP_MARGIN_M = 0.02
"""The column ends this far above the carriage at its upper switch."""
SWITCH_X_M = 0.12
"""The limit switches sit on a bracket ahead of the column, clear of the thigh."""
SWITCH_RADIUS_M = 0.02

FOOT_HEEL_SHARE = 0.06 / 0.26
"""The share of the foot behind the load cell: the heel, as on the leg's shoe."""

GROUND_FORCE_M_PER_N = 0.4 / 1000.0
"""The ground force's arrow: 0.4 m per kN (the landed run's 450 N peak: 0.18 m)."""
GROUND_FORCE_MAX_M = 0.6
GROUND_FORCE_HIDDEN_BELOW_N = 1.0
GROUND_FORCE_STEP_N = 5.0
"""The arrow's length follows the force in steps, so a foot at rest sends nothing."""
ARROW_HEAD_M = 0.04
GROUND_FORCE_Y_M = -0.09
"""The arrow is drawn this far on the camera's side of the leg, so the shank does not
hide it."""

SWITCH_OPEN: Rgb = (70, 72, 78)
SWITCH_CLOSED: Rgb = (255, 190, 0)
"""A closed switch is lit amber."""
GROUND_FORCE_COLOUR: Rgb = (215, 0, 0)


def hip_height_m(carriage_m: float, g: RobotGeometry) -> float:
    """The hip axis above the belt: s_z - q1 (z0 points down, eq. 2)."""
    return g.standoff_m - carriage_m


def thigh_drawn_rad(thigh_angle_rad: float) -> float:
    """The thigh's turn from hanging straight, the foot forward positive: pi/2 - q2."""
    return math.pi / 2.0 - thigh_angle_rad


def knee_drawn_rad(knee_angle_rad: float) -> float:
    """The shank's turn in the thigh's frame: knee flexion q3 takes the foot backward."""
    return -knee_angle_rad


def about_lateral(angle_rad: float) -> Vec:
    """wxyz of a turn of x towards z, a rotation about -y (counter-clockwise on screen)."""
    return np.array([math.cos(angle_rad / 2.0), 0.0, -math.sin(angle_rad / 2.0), 0.0])


def robot_points(
    carriage_m: float, thigh_angle_rad: float, knee_angle_rad: float, g: RobotGeometry
) -> dict[str, Vec]:
    """World points of the leg's plane (y = 0): hip, knee, foot (the shank's end, where
    the load cell is), heel and toe (the sole's ends), for q1, q2, q3 of eq. (2)-(5)."""
    q23 = thigh_angle_rad + knee_angle_rad
    hip = np.array([0.0, 0.0, hip_height_m(carriage_m, g)])
    knee = hip + g.thigh_length_m * np.array(
        [math.cos(thigh_angle_rad), 0.0, -math.sin(thigh_angle_rad)]
    )
    along = np.array([math.cos(q23), 0.0, -math.sin(q23)])
    foot = knee + g.shank_length_m * along
    forward = np.array([-along[2], 0.0, along[0]])  # the sole, perpendicular to the shank
    length = g.foot_length_m
    return {
        "hip": hip,
        "knee": knee,
        "foot": foot,
        "heel": foot - FOOT_HEEL_SHARE * length * forward,
        "toe": foot + (1.0 - FOOT_HEEL_SHARE) * length * forward,
    }


def switch_heights_m(g: RobotGeometry) -> tuple[float, float]:
    """The hip's height at the upper and the lower limit switch (q1 at either end of the
    carriage's travel)."""
    upper_q1, lower_q1 = g.carriage_travel_m
    return hip_height_m(upper_q1, g), hip_height_m(lower_q1, g)


def column_span_m(g: RobotGeometry) -> tuple[float, float]:
    """Bottom and top of the column: from the floor to above the upper switch."""
    upper, _ = switch_heights_m(g)
    return COLUMN_BASE_Z_M, upper + CARRIAGE_HEIGHT_M / 2.0 + COLUMN_TOP_MARGIN_M


def ground_force_arrow(foot: Vec, ground_force_N: float) -> npt.NDArray[np.float32] | None:
    """The belt's push on the foot, F_GV (sec. 3.4), as an arrow up from the load cell
    (GROUND_FORCE_Y_M to the camera's side), shape (1, 2, 3); None when it is below
    GROUND_FORCE_HIDDEN_BELOW_N (swing)."""
    if not math.isfinite(ground_force_N) or ground_force_N < GROUND_FORCE_HIDDEN_BELOW_N:
        return None
    stepped = max(round(ground_force_N / GROUND_FORCE_STEP_N), 1) * GROUND_FORCE_STEP_N
    length = min(stepped * GROUND_FORCE_M_PER_N, GROUND_FORCE_MAX_M)
    start = foot.astype(np.float64) + np.array([0.0, GROUND_FORCE_Y_M, 0.0])
    end = start + np.array([0.0, 0.0, length])
    return np.stack([start, end])[None].astype(np.float32)


def switch_colour(closed: bool) -> Rgb:
    return SWITCH_CLOSED if closed else SWITCH_OPEN
