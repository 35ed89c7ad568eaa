"""The parts the console's 3D test robot is built of: the stages and each link's boxes,
cylinders and spheres for a robot's geometry.

Sizes and places in metres, in the frame of the body a part belongs to: the column in
the world, the carriage's parts about the hip axis (in the carriage's frame, which the
vertical stage moves), the thigh and the shank hanging from their proximal axis along
-z, the foot's frame at the shank's end (the load cell) with its sole at z = 0 (with
the prosthesis: at its ankle, the sole `ankle_height_m` below). The
robot's own dimensions come from its `RobotGeometry` (contract/testrobot.py); the rest is
the drawing's. Dataflow position: the console, under console/robot_scene.py.
"""

from __future__ import annotations

from console.leg_parts import ORIGIN, Part
from console.robot_geometry import (
    CARRIAGE_HEIGHT_M,
    COLUMN_SIZE_M,
    COLUMN_Y_M,
    FOOT_HEEL_SHARE,
    SWITCH_X_M,
    Rgb,
    column_span_m,
    switch_heights_m,
)
from contract.testrobot import RobotGeometry

_ALUMINIUM: Rgb = (170, 176, 186)
_STEEL: Rgb = (120, 124, 130)
_CARRIAGE: Rgb = (80, 86, 98)
_GEARBOX: Rgb = (55, 60, 70)
_MOTOR: Rgb = (35, 35, 40)
_THIGH: Rgb = (205, 120, 40)
_KNEE: Rgb = (60, 64, 72)
_SHANK: Rgb = (150, 155, 165)
_FOOT: Rgb = (230, 225, 210)
_SOLE: Rgb = (25, 25, 25)


def column_parts(g: RobotGeometry) -> tuple[Part, ...]:
    """The vertical stage's column and its ballscrew, in the world (static), and the
    bracket of the limit switches, from below the lower one to above the upper one."""
    bottom, top = column_span_m(g)
    height, middle = top - bottom, (top + bottom) / 2.0
    sx, sy = COLUMN_SIZE_M
    upper, lower = switch_heights_m(g)
    span = upper - lower + CARRIAGE_HEIGHT_M + 0.06
    return (
        ("column", "box", (sx, sy, height), _ALUMINIUM, (0.0, COLUMN_Y_M, middle), False),
        ("ballscrew", "cylinder", (0.012, height - 0.04), _STEEL,
         (0.0, COLUMN_Y_M - sy / 2.0 - 0.014, middle), False),
        ("base", "box", (0.3, 0.2, 0.02), _STEEL, (0.0, COLUMN_Y_M, bottom + 0.01), False),
        ("cap", "box", (sx + 0.02, sy + 0.02, 0.02), _STEEL, (0.0, COLUMN_Y_M, top), False),
        ("switch_bracket", "box", (0.06, 0.02, span), _STEEL,
         (SWITCH_X_M, COLUMN_Y_M - sy / 2.0 + 0.01, (upper + lower) / 2.0), False),
    )  # fmt: skip


def carriage_parts(g: RobotGeometry) -> tuple[Part, ...]:
    """The carriage on the column and the rotary stage it carries: its worm gearbox, the
    motor above it and the hip axle, d_0 long, out to the leg's plane."""
    d0, sy = g.hip_offset_m, COLUMN_SIZE_M[1]
    slider_y = COLUMN_Y_M - sy / 2.0 - 0.03
    arm = slider_y - d0
    return (
        ("slider", "box", (0.16, 0.05, CARRIAGE_HEIGHT_M), _CARRIAGE, (0.0, slider_y, 0.0),
         False),
        ("arm", "box", (0.08, arm, 0.06), _CARRIAGE, (0.0, d0 + arm / 2.0, 0.0), False),
        ("gearbox", "box", (0.12, 0.07, 0.12), _GEARBOX, (0.0, d0, 0.0), False),
        ("motor", "cylinder", (0.035, 0.12), _MOTOR, (0.0, d0, 0.12), False),
        ("axle", "cylinder", (0.018, d0), _ALUMINIUM, (0.0, d0 / 2.0, 0.0), True),
    )  # fmt: skip


def thigh_parts(g: RobotGeometry) -> tuple[Part, ...]:
    """Link 2: the hub on the hip axis and the thigh, l_2 to the knee axis."""
    l2 = g.thigh_length_m
    return (
        ("hub", "cylinder", (0.045, 0.05), _GEARBOX, ORIGIN, True),
        ("link", "box", (0.05, 0.04, l2), _THIGH, (0.0, 0.0, -l2 / 2.0), False),
    )


def shank_parts(g: RobotGeometry) -> tuple[Part, ...]:
    """Link 3: the passive knee (a Mauch knee, its damper behind the pylon) and the shank,
    l_3 to the load cell."""
    l3 = g.shank_length_m
    return (
        ("knee", "cylinder", (0.04, 0.07), _KNEE, ORIGIN, True),
        ("damper", "cylinder", (0.018, 0.19), _KNEE, (-0.03, 0.0, -0.12), False),
        ("pylon", "cylinder", (0.017, l3), _SHANK, (0.0, 0.0, -l3 / 2.0), False),
    )


def foot_parts(g: RobotGeometry) -> tuple[Part, ...]:
    """The foot, its sole through the load cell: rigid on the shank, or, with an ankle
    (`ankle_height_m` above 0), in the ankle's frame, the sole that far below it."""
    length = g.foot_length_m
    x = (0.5 - FOOT_HEEL_SHARE) * length
    z = -g.ankle_height_m
    return (
        ("foot", "box", (length, 0.09, 0.04), _FOOT, (x, 0.0, z + 0.026), False),
        ("sole", "box", (length + 0.004, 0.094, 0.012), _SOLE, (x, 0.0, z + 0.006), False),
    )
