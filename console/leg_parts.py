"""The parts the console's 3D leg is built of: meshes, and each segment's boxes,
cylinders and spheres for a rig's geometry.

Sizes and places in metres, in the frame of the segment a part belongs to (thigh and
shank hang from their proximal joint along -z; the foot's frame is the ankle axis). The
rig's own dimensions come from its `RigGeometry` (contract/description.py); the rest is
the drawing's. Dataflow position: the console, under console/leg_scene.py.
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np
import numpy.typing as npt
import viser

from console.leg_geometry import (
    _ALUMINIUM,
    _CARBON,
    _DARK,
    _ORTHOSIS,
    _SHOE,
    _SHORTS,
    _SKIN,
    BELT_LENGTH_M,
    BELT_WIDTH_M,
    CABLE_Y_M,
    Rgb,
)
from contract.description import RigGeometry


def box_mesh(
    size_x: float, size_y: float, size_z: float
) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.uint32]]:
    """Vertices and outward-wound faces of a box centred on the origin."""
    corners = np.array(
        [[x, y, z] for x in (-0.5, 0.5) for y in (-0.5, 0.5) for z in (-0.5, 0.5)],
        dtype=np.float32,
    ) * np.array([size_x, size_y, size_z], dtype=np.float32)
    faces = np.array(
        [
            [0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5],  # -x, +x
            [0, 4, 5], [0, 5, 1], [2, 3, 7], [2, 7, 6],  # -y, +y
            [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3],  # -z, +z
        ],
        dtype=np.uint32,
    )  # fmt: skip
    return corners, faces


def cylinder_mesh(
    radius: float, height: float, segments: int
) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.uint32]]:
    """Vertices and outward-wound faces of a closed cylinder along z, centred on the origin."""
    angles = np.arange(segments) * (2.0 * math.pi / segments)
    ring = np.stack([radius * np.cos(angles), radius * np.sin(angles)], axis=1)
    bottom = np.column_stack([ring, np.full(segments, -height / 2.0)])
    top = np.column_stack([ring, np.full(segments, height / 2.0)])
    centres = np.array([[0.0, 0.0, -height / 2.0], [0.0, 0.0, height / 2.0]])
    vertices = np.vstack([bottom, top, centres]).astype(np.float32)
    low, high = 2 * segments, 2 * segments + 1
    faces = []
    for i in range(segments):
        j = (i + 1) % segments
        faces += [[i, j, segments + j], [i, segments + j, segments + i]]  # the side
        faces += [[low, j, i], [high, segments + i, segments + j]]  # the two caps
    return vertices, np.array(faces, dtype=np.uint32)


LATERAL_AXIS = (math.cos(math.pi / 4.0), math.sin(math.pi / 4.0), 0.0, 0.0)
"""wxyz turning a cylinder's axis (local z) onto y, for hinges and axles."""


Shape = Literal["box", "cylinder", "sphere"]
Part = tuple[str, Shape, tuple[float, ...], Rgb, tuple[float, float, float], bool]
"""name, shape, size (box: x, y, z; cylinder: radius, height; sphere: radius), colour,
position in the parent frame, and whether a cylinder's axis is turned onto y."""

ORIGIN = (0.0, 0.0, 0.0)
ORTHOSIS_Y_M = CABLE_Y_M + 0.004
"""The orthosis' side bars and hinge, just inside the cable."""
TREADMILL_PARTS: tuple[Part, ...] = (
    ("frame", "box", (BELT_LENGTH_M + 0.16, BELT_WIDTH_M + 0.12, 0.08), (120, 124, 130),
     (0.0, 0.0, -0.065), False),
    ("belt", "box", (BELT_LENGTH_M, BELT_WIDTH_M, 0.02), (38, 38, 42), (0.0, 0.0, -0.01), False),
    ("roller_front", "cylinder", (0.03, BELT_WIDTH_M + 0.02), (90, 92, 96),
     (BELT_LENGTH_M / 2, 0.0, -0.02), True),
    ("roller_rear", "cylinder", (0.03, BELT_WIDTH_M + 0.02), (90, 92, 96),
     (-BELT_LENGTH_M / 2, 0.0, -0.02), True),
)  # fmt: skip


def thigh_parts(g: RigGeometry) -> tuple[Part, ...]:
    thigh, r_knee = g.segments.thigh_length_m, g.knee_lever_arm_m
    return (
        ("hip", "sphere", (0.069,), _SHORTS, ORIGIN, False),
        ("shorts", "cylinder", (0.069, 0.16), _SHORTS, (0.0, 0.0, -0.08), False),
        ("segment", "cylinder", (0.062, thigh - 0.04), _SKIN, (0.0, 0.0, -thigh / 2), False),
        ("cuff", "cylinder", (0.07, 0.1), _ORTHOSIS, (0.0, 0.0, -thigh + 0.18), False),
        ("bar", "box", (0.025, 0.01, 0.24), _ALUMINIUM,
         (0.0, ORTHOSIS_Y_M, -thigh + 0.12), False),
        ("bracket", "box", (r_knee + 0.01, 0.01, 0.02), _ALUMINIUM,
         (-r_knee / 2, ORTHOSIS_Y_M, -thigh + 0.005), False),
        ("cable_eyelet", "sphere", (0.012,), _DARK, (-r_knee, CABLE_Y_M, -thigh), False),
    )  # fmt: skip


def shank_parts(g: RigGeometry) -> tuple[Part, ...]:
    ankle = -g.segments.shank_length_m  # the prosthesis hangs from the ankle up
    return (
        ("knee", "sphere", (0.058,), _SKIN, ORIGIN, False),
        ("hinge", "cylinder", (0.03, 0.02), _ALUMINIUM, (0.0, ORTHOSIS_Y_M, 0.0), True),
        ("bar", "box", (0.025, 0.01, 0.14), _ALUMINIUM, (0.0, ORTHOSIS_Y_M, -0.07), False),
        ("cuff", "cylinder", (0.062, 0.06), _ORTHOSIS, (0.0, 0.0, -0.1), False),
        ("shell", "cylinder", (0.052, 0.2), _CARBON, (0.0, 0.0, -0.17), False),
        ("sea", "box", (0.06, 0.075, 0.15), (80, 86, 98), (0.035, 0.0, ankle + 0.12), False),
        ("motor", "cylinder", (0.026, 0.05), (45, 45, 50), (0.035, -0.05, ankle + 0.16), True),
        ("spring", "cylinder", (0.012, 0.12), (230, 180, 40), (-0.018, 0.0, ankle + 0.09),
         False),
        ("pylon", "cylinder", (0.017, 0.2), _ALUMINIUM, (0.0, 0.0, ankle + 0.1), False),
    )  # fmt: skip


def foot_parts(g: RigGeometry) -> tuple[Part, ...]:
    seg, r_ankle = g.segments, g.ankle_lever_arm_m
    length = seg.heel_behind_ankle_m + seg.toe_ahead_of_ankle_m
    x = (seg.toe_ahead_of_ankle_m - seg.heel_behind_ankle_m) / 2.0
    return (
        ("axle", "cylinder", (0.012, 2.0 * abs(CABLE_Y_M)), _ALUMINIUM, ORIGIN, True),
        ("adapter", "box", (0.06, 0.06, 0.03), _CARBON, (0.0, 0.0, -0.025), False),
        ("shoe", "box", (length, 0.1, 0.055), _SHOE, (x, 0.0, -seg.ankle_height_m + 0.04), False),
        ("sole", "box", (length + 0.005, 0.104, 0.014), (25, 25, 25),
         (x, 0.0, -seg.ankle_height_m + 0.007), False),
        ("lever", "box", (r_ankle, 0.012, 0.022), _ALUMINIUM, (-r_ankle / 2, CABLE_Y_M, 0.0),
         False),
        ("cable_eyelet", "sphere", (0.013,), _DARK, (-r_ankle, CABLE_Y_M, 0.0), False),
    )  # fmt: skip


def add_part(scene: viser.SceneApi, frame: str, part: Part) -> viser.SceneNodeHandle:
    name, shape, size, colour, position, lateral = part
    name = f"{frame}/{name}"
    if shape == "box":
        dimensions = (size[0], size[1], size[2])
        return scene.add_box(name, color=colour, dimensions=dimensions, position=position)
    if shape == "sphere":
        return scene.add_icosphere(name, radius=size[0], color=colour, position=position)
    wxyz = LATERAL_AXIS if lateral else (1.0, 0.0, 0.0, 0.0)
    return scene.add_cylinder(
        name, radius=size[0], height=size[1], color=colour, wxyz=wxyz, position=position
    )
